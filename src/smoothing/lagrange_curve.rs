//! The paper's method ("lagrange-curve"): per-face quadratic Lagrange curves through the
//! vertex normals, sampled, and the nearest sample's normal shades a hit (`PAPER.md`
//! section 3).
//!
//! Degree-2 Lagrange interpolation through nodes `t_0, t_1, t_2` (paper eq. 5-7):
//! `f(t) = sum_i L_i(t) f_i`, `L_i(t) = prod_{j != i} (t - t_j) / (t_i - t_j)`. Each curve
//! has position `C(t) = sum L_i(t) P_i` and normal `N(t) = normalise(sum L_i(t) N_i)`.
//!
//! Choices the paper leaves open, as this file makes them:
//! - **Faces**: one curve per traced triangle. A quad or n-gon is fan-triangulated first
//!   and each fan triangle gets its own curve; the triangles of one polygon are each
//!   other's edge-neighbours across the fan diagonals, so a quad searches both halves.
//! - **Vertex normals**: the paper's rule, the plain mean of the unit polygon normals
//!   around a vertex ([`NormalWeight::Mean`]); a vertex whose face normals cancel uses the
//!   triangle's face normal, as phong does.
//! - **Curve order**: through the triangle's corners in their stored order `P0, P1, P2`
//!   (counter-clockwise seen from outside), `P1` the middle node. Since the weights sum to
//!   one, the curve is a parabola in the triangle's plane through its three corners.
//! - **Nodes**: uniform `0, 1, 2` (the paper's), or chord-length `0, 2 d01 / (d01 + d12),
//!   2` with `d01 = |P1 - P0|`, `d12 = |P2 - P1|`. When the chord nodes come closer than
//!   [`MIN_NODE_GAP`] (coincident or nearly coincident vertices), the curve uses uniform
//!   nodes instead of dividing by (nearly) zero.
//! - **Samples**: K parameters evenly spaced over `[t_0, t_2]`, both ends included, so
//!   the first and last samples sit on `P0` and `P2` with their vertex normals. A sample
//!   normal that cancels falls back to the face normal. Stored per triangle as K points
//!   and K normals (24 K bytes per triangle): the method's memory cost.
//! - **Lookup**: the hit is projected onto its triangle's plane and compared, by Euclidean
//!   distance in 3D, with every sample of its own curve and of the curves of its
//!   edge-neighbours (every other triangle sharing one of its edges; all of them at a
//!   non-manifold edge; duplicates listed once). The nearest sample's normal shades the
//!   hit; ties go to the first found, the own curve first. The neighbour set is fixed to
//!   the edge-neighbours `PAPER.md` names (the method string has no option for it). The
//!   search set is precomputed as flat (CSR) arrays, so a hit costs O(neighbours x K)
//!   distance tests and allocates nothing. The field is piecewise constant: cells around
//!   samples, with visible seams.
//! - **Shadow terminator**: shadow rays start from Hanika's terminator point over the
//!   vertex normals, as phong's (the curves imply no surface of their own).

use glam::Vec3;

use super::phong::{normalize_or, PhongField};
use super::{ShadingField, SurfacePoint, TriMesh};
use crate::mesh::PolyMesh;
use crate::method::{NodePlacement, NormalWeight};

/// The smallest gap between chord-length nodes, on the parameter range `[0, 2]`, below
/// which a curve falls back to uniform nodes.
pub const MIN_NODE_GAP: f32 = 1e-3;

/// Sampled Lagrange curves per triangle and the precomputed search sets.
#[derive(Debug, Clone)]
pub struct LagrangeCurveField {
    /// The vertex normals (and the corner-normal fallback, and the terminator).
    pub phong: PhongField,
    /// Samples per curve (K).
    pub samples: usize,
    /// Sample points, `samples` per triangle, triangle after triangle.
    pub points: Vec<Vec3>,
    /// Unit sample normals, laid out like `points`.
    pub normals: Vec<Vec3>,
    /// `search_starts[t]..search_starts[t + 1]` indexes `search_tris` for triangle `t`.
    pub search_starts: Vec<u32>,
    /// Per triangle, the triangles whose curves a hit on it searches: itself first, then
    /// its edge-neighbours.
    pub search_tris: Vec<u32>,
}

/// The three degree-2 Lagrange basis functions of `nodes` at `t`.
#[inline]
pub fn lagrange_basis(nodes: [f32; 3], t: f32) -> [f32; 3] {
    let [x0, x1, x2] = nodes;
    [
        (t - x1) * (t - x2) / ((x0 - x1) * (x0 - x2)),
        (t - x0) * (t - x2) / ((x1 - x0) * (x1 - x2)),
        (t - x0) * (t - x1) / ((x2 - x0) * (x2 - x1)),
    ]
}

/// The nodes of the curve through `corners` under `placement`, on `[0, 2]`; uniform when
/// chord-length nodes would (nearly) coincide.
pub fn curve_nodes(corners: [Vec3; 3], placement: NodePlacement) -> [f32; 3] {
    const UNIFORM: [f32; 3] = [0.0, 1.0, 2.0];
    match placement {
        NodePlacement::Uniform => UNIFORM,
        NodePlacement::Chord => {
            let d01 = corners[0].distance(corners[1]);
            let d12 = corners[1].distance(corners[2]);
            let t1 = 2.0 * d01 / (d01 + d12);
            if t1.is_finite() && (MIN_NODE_GAP..=2.0 - MIN_NODE_GAP).contains(&t1) {
                [0.0, t1, 2.0]
            } else {
                UNIFORM
            }
        }
    }
}

impl LagrangeCurveField {
    /// Sample the curves of every triangle of `tri` (the triangles of `poly`) `samples`
    /// times with nodes by `placement`, and precompute each triangle's search set.
    pub fn new(poly: &PolyMesh, tri: &TriMesh, samples: u32, placement: NodePlacement) -> Self {
        let phong = PhongField::of(poly, tri, NormalWeight::Mean);
        let k = samples.max(1) as usize;
        let n_tris = tri.tris.len();
        let mut points = Vec::with_capacity(n_tris * k);
        let mut normals = Vec::with_capacity(n_tris * k);
        for t in 0..n_tris as u32 {
            let p = tri.corners(t);
            let n = phong.corner_normals(tri, t);
            let face = tri.face_normal(t);
            let nodes = curve_nodes(p, placement);
            for s in 0..k {
                let param = nodes[0] + (nodes[2] - nodes[0]) * s as f32 / (k - 1).max(1) as f32;
                let l = lagrange_basis(nodes, param);
                points.push(p[0] * l[0] + p[1] * l[1] + p[2] * l[2]);
                normals.push(normalize_or(n[0] * l[0] + n[1] * l[1] + n[2] * l[2], face));
            }
        }
        // Search sets: the triangle, then the other triangles on its three edges.
        let edges = tri.edge_map();
        let mut search_starts = Vec::with_capacity(n_tris + 1);
        let mut search_tris = Vec::with_capacity(n_tris * 4);
        let mut around = Vec::new();
        for t in 0..n_tris {
            search_starts.push(search_tris.len() as u32);
            search_tris.push(t as u32);
            around.clear();
            for &e in &edges.corner_edges[3 * t..3 * t + 3] {
                around.extend(
                    edges
                        .uses(e as usize)
                        .iter()
                        .map(|u| u.face)
                        .filter(|&f| f as usize != t),
                );
            }
            around.sort_unstable();
            around.dedup();
            search_tris.extend_from_slice(&around);
        }
        search_starts.push(search_tris.len() as u32);
        search_tris.shrink_to_fit();
        LagrangeCurveField {
            phong,
            samples: k,
            points,
            normals,
            search_starts,
            search_tris,
        }
    }

    /// The index (into `points` and `normals`) of the sample nearest to `hit` projected
    /// onto its triangle's plane, among the curves of the triangle's search set.
    #[inline]
    pub fn nearest_sample(&self, mesh: &TriMesh, hit: &SurfacePoint) -> usize {
        // Project the hit onto its triangle's plane.
        let [c0, c1, c2] = mesh.corners(hit.tri);
        let n = (c1 - c0).cross(c2 - c0);
        let q = hit.p - n * ((hit.p - c0).dot(n) / n.length_squared());
        let q = if q.is_finite() { q } else { hit.p };
        // Scan every sample of every curve in the search set.
        let k = self.samples;
        let mut best = (f32::INFINITY, hit.tri as usize * k);
        for &t in self.search_set(hit.tri) {
            let base = t as usize * k;
            for (s, p) in self.points[base..base + k].iter().enumerate() {
                let d = p.distance_squared(q);
                if d < best.0 {
                    best = (d, base + s);
                }
            }
        }
        best.1
    }

    /// The triangles whose curves a hit on `tri` searches.
    #[inline]
    pub fn search_set(&self, tri: u32) -> &[u32] {
        let t = tri as usize;
        &self.search_tris[self.search_starts[t] as usize..self.search_starts[t + 1] as usize]
    }
}

impl ShadingField for LagrangeCurveField {
    #[inline]
    fn shading_normal(&self, mesh: &TriMesh, hit: &SurfacePoint) -> Vec3 {
        self.normals[self.nearest_sample(mesh, hit)]
    }

    #[inline]
    fn shadow_point(&self, mesh: &TriMesh, hit: &SurfacePoint, back_facing: bool) -> Vec3 {
        // The curved surface the vertex normals imply is phong's.
        self.phong.shadow_point(mesh, hit, back_facing)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::primitives;

    const CHORD_CORNERS: [Vec3; 3] = [
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(0.3, 0.0, 0.0),
        Vec3::new(0.3, 1.2, 0.0),
    ];

    fn node_sets() -> [[f32; 3]; 2] {
        let chord = curve_nodes(CHORD_CORNERS, NodePlacement::Chord);
        assert!((chord[1] - 0.4).abs() < 1e-6, "{chord:?}");
        [curve_nodes(CHORD_CORNERS, NodePlacement::Uniform), chord]
    }

    fn params() -> impl Iterator<Item = f32> {
        (0..=40).map(|i| -0.5 + 3.0 * i as f32 / 40.0)
    }

    #[test]
    fn basis_is_a_partition_of_unity() {
        for nodes in node_sets() {
            for t in params() {
                let s: f32 = lagrange_basis(nodes, t).iter().sum();
                assert!((s - 1.0).abs() < 1e-5, "{nodes:?} at {t}: {s}");
            }
        }
    }

    #[test]
    fn basis_interpolates_at_its_nodes() {
        for nodes in node_sets() {
            for (i, &x) in nodes.iter().enumerate() {
                for (j, &l) in lagrange_basis(nodes, x).iter().enumerate() {
                    let want = if i == j { 1.0 } else { 0.0 };
                    assert!((l - want).abs() < 1e-6, "{nodes:?}: L{j}({x}) = {l}");
                }
            }
        }
    }

    #[test]
    fn basis_reproduces_quadratics_exactly() {
        let f = |t: f32| 0.7 - 1.5 * t + 2.25 * t * t;
        for nodes in node_sets() {
            let values = nodes.map(f);
            for t in params() {
                let l = lagrange_basis(nodes, t);
                let g = l[0] * values[0] + l[1] * values[1] + l[2] * values[2];
                assert!((g - f(t)).abs() < 1e-4 * f(t).abs().max(1.0), "{t}");
            }
        }
    }

    #[test]
    fn coincident_chord_nodes_fall_back_to_uniform() {
        let (a, b) = (Vec3::ZERO, Vec3::X);
        for corners in [[a, a, b], [a, b, b], [a, a, a], [a, a + Vec3::Y * 1e-9, b]] {
            let nodes = curve_nodes(corners, NodePlacement::Chord);
            assert_eq!(nodes, [0.0, 1.0, 2.0], "{corners:?}");
            assert!(lagrange_basis(nodes, 0.37).iter().all(|l| l.is_finite()));
        }
    }

    #[test]
    fn curves_pass_through_their_corners_with_the_vertex_normals() {
        let mesh = primitives::icosphere(1);
        let tri = TriMesh::from_poly(&mesh);
        for placement in [NodePlacement::Uniform, NodePlacement::Chord] {
            let f = LagrangeCurveField::new(&mesh, &tri, 16, placement);
            for t in 0..tri.tris.len() as u32 {
                let p = tri.corners(t);
                let n = f.phong.corner_normals(&tri, t);
                let base = t as usize * 16;
                assert!(f.points[base].distance(p[0]) < 1e-6);
                assert!(f.points[base + 15].distance(p[2]) < 1e-5);
                assert!(f.normals[base].distance(n[0]) < 1e-5);
                assert!(f.normals[base + 15].distance(n[2]) < 1e-5);
            }
        }
    }

    #[test]
    fn search_sets_are_the_triangle_and_its_three_neighbours_on_a_closed_mesh() {
        let mesh = primitives::torus(8, 6);
        let tri = TriMesh::from_poly(&mesh);
        let f = LagrangeCurveField::new(&mesh, &tri, 4, NodePlacement::Uniform);
        for t in 0..tri.tris.len() as u32 {
            let set = f.search_set(t);
            assert_eq!(set.len(), 4);
            assert_eq!(set[0], t);
            for &u in &set[1..] {
                let shared = tri.tris[t as usize]
                    .iter()
                    .filter(|v| tri.tris[u as usize].contains(v))
                    .count();
                assert_eq!(shared, 2, "{t} and {u} share an edge");
            }
        }
    }

    #[test]
    fn lookup_is_the_nearest_sample_and_vertices_get_their_normals() {
        let mesh = primitives::uv_sphere(8, 6, Vec3::ONE);
        let tri = TriMesh::from_poly(&mesh);
        let f = LagrangeCurveField::new(&mesh, &tri, 16, NodePlacement::Uniform);
        for t in 0..tri.tris.len() as u32 {
            let c = tri.corners(t);
            for b in [Vec3::X, Vec3::new(0.2, 0.3, 0.5), Vec3::new(0.6, 0.1, 0.3)] {
                let p = c[0] * b.x + c[1] * b.y + c[2] * b.z;
                let hit = SurfacePoint { tri: t, b, p };
                let chosen = f.nearest_sample(&tri, &hit);
                let brute = f
                    .search_set(t)
                    .iter()
                    .flat_map(|&u| (0..16).map(move |s| u as usize * 16 + s))
                    .map(|i| f.points[i].distance(p))
                    .fold(f32::INFINITY, f32::min);
                assert!((f.points[chosen].distance(p) - brute).abs() < 1e-6);
                assert_eq!(f.shading_normal(&tri, &hit), f.normals[chosen]);
                if b == Vec3::X {
                    let n0 = f.phong.corner_normals(&tri, t)[0];
                    assert!(
                        f.normals[chosen].distance(n0) < 1e-5,
                        "vertex normal at a corner"
                    );
                }
            }
        }
    }
}
