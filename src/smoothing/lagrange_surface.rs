//! The quadratic Lagrange surface ("lagrange-surface[:ALPHA[:quadratic]]"): each triangle
//! becomes the curved 6-node quadratic Lagrange triangle through its three corners and
//! three mid-edge nodes, and the renderer traces that surface itself (`accel::patch`), so
//! silhouettes, shadows and reflections are curved, not only the shading.
//!
//! The rule (Phong Tessellation, Boubekeur and Alexa, SIGGRAPH Asia 2008): with `pi_i(q) =
//! q - ((q - P_i) . N_i) N_i` the projection onto vertex `i`'s tangent plane, the mid-edge
//! node of edge `ij` is its midpoint `m` moved toward the mean of its two projections,
//!
//! `M_ij = (1 - alpha) m + alpha (pi_i(m) + pi_j(m)) / 2`, `m = (P_i + P_j) / 2`,
//!
//! with shape factor `alpha` (default 3/4, the paper's; 0 gives the flat triangle). On a
//! sphere with exact normals and an edge of half-angle `theta`, the node sits at radius
//! `cos theta (1 + alpha sin^2 theta) = 1 + (alpha - 1/2) theta^2 + O(theta^4)`: the flat
//! midpoint sags by `theta^2 / 2`, 3/4 overshoots by half that, and 1/2 is exact to second
//! order (the most accurate choice for measured geometry; 3/4 is the paper's visual one). The
//! Lagrange triangle through these six nodes is exactly Boubekeur and Alexa's patch (both
//! are quadratic and agree at the six nodes). For bounding and tracing it is held as the
//! quadratic Bezier triangle with the same corners and edge control points
//! `c_ij = 2 M_ij - (P_i + P_j) / 2` ([`accel::patch::Net`]), whose control net contains
//! the patch.
//!
//! Choices, where the sources leave them open:
//! - Vertex normals are the paper's (plain mean of the unit polygon normals,
//!   [`NormalWeight::Mean`]), the ones every Lagrange mode uses. Where they cancel (both
//!   sides of a sheet) the vertex normal is zero and its projection is the identity: that
//!   end does not bend the edge.
//! - Edges are those of the traced triangles (a fan-triangulated quad's diagonal bends
//!   like any other edge). One node per undirected edge, computed once from the two
//!   endpoints and their normals and copied into every triangle on it, so neighbours
//!   share their edge curve bit for bit: the surface is watertight (C0) across edges.
//! - Boundary edges (one triangle) and non-manifold edges (three or more) stay straight
//!   (`alpha` 0 on that edge): a rim or fin has no neighbour to agree with, and bending it
//!   by normals averaged over unrelated sheets would tear the sheets apart at the fin.
//! - Degenerate triangles are not traced (they are not in the [`TriMesh`]).
//! - Shading: by default the patch's own normal, `dP/du x dP/dv`, which is also the
//!   geometric normal for ray offsets; where it vanishes (a pinched corner) the face normal
//!   stands in. `:quadratic` shades with the `lagrange-quadratic` (PN rule) normal field
//!   over the same barycentrics instead. Either way shadow rays start at the hit on the
//!   curved surface: the shadow-terminator fix (Hanika 2021) is not applied, since the
//!   geometry it approximates is now the traced one.

use glam::Vec3;

use super::lagrange_quadratic::LagrangeQuadraticField;
use super::phong::{normalize_or, PhongField};
use super::{ShadingField, SurfacePoint, TriMesh};
use crate::accel::patch::{self, Net};
use crate::mesh::PolyMesh;
use crate::method::{MidEdgeRule, NormalWeight, PatchShading};

/// The default shape factor of Phong Tessellation.
pub const DEFAULT_ALPHA: f32 = 0.75;

/// The patches of a mesh and how they are shaded.
#[derive(Debug, Clone)]
pub struct LagrangeSurfaceField {
    /// One Bezier control net per traced triangle, in the triangle's corner order.
    pub patches: Vec<Net>,
    /// The `lagrange-quadratic` field when shading with it, else the patch normal.
    pub quadratic: Option<LagrangeQuadraticField>,
}

/// The Phong Tessellation mid-edge node of the edge from `pi` to `pj` with unit (or zero)
/// vertex normals `ni`, `nj`. Symmetric in its two ends.
pub fn mid_edge_node(pi: Vec3, ni: Vec3, pj: Vec3, nj: Vec3, alpha: f32) -> Vec3 {
    let m = (pi + pj) * 0.5;
    let project = |p: Vec3, n: Vec3| m - (m - p).dot(n) * n;
    (1.0 - alpha) * m + alpha * (project(pi, ni) + project(pj, nj)) * 0.5
}

/// The Bezier edge control point of the quadratic through `pi`, `node` and `pj`, where
/// `node` is the curve's value at the edge's midpoint.
pub fn bezier_edge_point(pi: Vec3, node: Vec3, pj: Vec3) -> Vec3 {
    node * 2.0 - (pi + pj) * 0.5
}

impl LagrangeSurfaceField {
    /// The patches of `tri` (the triangles of `poly`) with shape factor `alpha`.
    pub fn new(poly: &PolyMesh, tri: &TriMesh, alpha: f32, shading: PatchShading) -> Self {
        let quadratic = match shading {
            PatchShading::Geometric => None,
            PatchShading::Quadratic => {
                Some(LagrangeQuadraticField::new(poly, tri, MidEdgeRule::Pn))
            }
        };
        let phong;
        let normals = match &quadratic {
            Some(q) => &q.phong().vertex_normals,
            None => {
                phong = PhongField::new(poly, NormalWeight::Mean);
                &phong.vertex_normals
            }
        };
        let edges = tri.edge_map();
        let edge_points: Vec<Vec3> = (0..edges.edge_count())
            .map(|e| {
                let [a, b] = edges.edges[e].map(|v| v as usize);
                let (pa, pb) = (tri.positions[a], tri.positions[b]);
                let bend = if edges.uses(e).len() == 2 { alpha } else { 0.0 };
                let node = mid_edge_node(pa, normals[a], pb, normals[b], bend);
                bezier_edge_point(pa, node, pb)
            })
            .collect();
        let patches = edges
            .corner_edges
            .chunks_exact(3)
            .enumerate()
            .map(|(t, e)| {
                let [p0, p1, p2] = tri.corners(t as u32);
                let [e01, e12, e20] = [e[0], e[1], e[2]].map(|e| edge_points[e as usize]);
                [p0, p1, p2, e01, e12, e20]
            })
            .collect();
        LagrangeSurfaceField { patches, quadratic }
    }

    /// The patch's unit normal at barycentrics `b`, as wound; the face normal where the
    /// derivatives are parallel.
    #[inline]
    pub fn patch_normal(&self, mesh: &TriMesh, tri: u32, b: Vec3) -> Vec3 {
        let (du, dv) = patch::partials(&self.patches[tri as usize], b);
        normalize_or(du.cross(dv), mesh.face_normal(tri))
    }

    /// The geometric and the shading normal of a hit, the patch normal computed once when
    /// it is both (the default shading).
    #[inline]
    pub fn normals(&self, mesh: &TriMesh, hit: &SurfacePoint) -> (Vec3, Vec3) {
        let ng = self.patch_normal(mesh, hit.tri, hit.b);
        let ns = match &self.quadratic {
            Some(q) => q.shading_normal(mesh, hit),
            None => ng,
        };
        (ng, ns)
    }

    /// The point of patch `tri` at barycentrics `b`.
    #[inline]
    pub fn point(&self, tri: u32, b: Vec3) -> Vec3 {
        patch::eval(&self.patches[tri as usize], b)
    }
}

impl ShadingField for LagrangeSurfaceField {
    #[inline]
    fn shading_normal(&self, mesh: &TriMesh, hit: &SurfacePoint) -> Vec3 {
        match &self.quadratic {
            Some(q) => q.shading_normal(mesh, hit),
            None => self.patch_normal(mesh, hit.tri, hit.b),
        }
    }

    /// The point of the curved patch at the hit's barycentrics.
    #[inline]
    fn shadow_point(&self, _mesh: &TriMesh, hit: &SurfacePoint, _back_facing: bool) -> Vec3 {
        self.point(hit.tri, hit.b)
    }
}

/// The patches tessellated `levels` times (each level halves every edge, as a subdivision
/// level does: `4^levels` triangles per patch), as a polygon mesh in the input's frame.
/// Points on a shared edge are evaluated once, from the edge's curve in the direction of
/// increasing vertex index, so the output is as closed as the input.
pub fn tessellate(
    poly: &PolyMesh,
    tri: &TriMesh,
    field: &LagrangeSurfaceField,
    levels: u32,
) -> PolyMesh {
    let n = 1u32 << levels;
    let edges = tri.edge_map();
    let mut positions = tri.positions.clone();
    // Interior points of each edge, from its smaller-index end.
    let mut edge_first = Vec::with_capacity(edges.edge_count());
    for e in 0..edges.edge_count() {
        edge_first.push(positions.len() as u32);
        let u = edges.uses(e)[0];
        let net = &field.patches[u.face as usize];
        let k = u.corner as usize;
        let (a, b) = if u.reversed {
            (net[(k + 1) % 3], net[k])
        } else {
            (net[k], net[(k + 1) % 3])
        };
        let c = net[3 + k];
        for s in 1..n {
            let s = s as f32 / n as f32;
            positions.push(a * ((1.0 - s) * (1.0 - s)) + c * (2.0 * s * (1.0 - s)) + b * (s * s));
        }
    }
    let mut faces = Vec::new();
    let mut face_materials = Vec::new();
    // Vertex index of grid point (i, j), barycentrics (1 - (i + j) / n, i / n, j / n).
    let side = n as usize + 1;
    let mut grid = vec![0u32; side * side];
    for t in 0..tri.tris.len() {
        let corners = tri.tris[t];
        let ce = &edges.corner_edges[3 * t..3 * t + 3];
        // Edge `k` (corner k to k + 1) at `s` steps from corner k.
        let along = |k: usize, s: u32| {
            let e = ce[k] as usize;
            let s = if edges.edges[e][0] == corners[k] {
                s
            } else {
                n - s
            };
            edge_first[e] + s - 1
        };
        for i in 0..=n {
            for j in 0..=n - i {
                let k = n - i - j;
                grid[i as usize * side + j as usize] = match (i, j, k) {
                    (0, 0, _) => corners[0],
                    (_, 0, 0) => corners[1],
                    (0, _, 0) => corners[2],
                    (_, 0, _) => along(0, i),
                    (_, _, 0) => along(1, j),
                    (0, _, _) => along(2, k),
                    _ => {
                        let b = Vec3::new(k as f32, i as f32, j as f32) / n as f32;
                        positions.push(field.point(t as u32, b));
                        positions.len() as u32 - 1
                    }
                };
            }
        }
        let at = |i: u32, j: u32| grid[i as usize * side + j as usize];
        for i in 0..n {
            for j in 0..n - i {
                faces.push(vec![at(i, j), at(i + 1, j), at(i, j + 1)]);
                if i + j + 1 < n {
                    faces.push(vec![at(i + 1, j), at(i + 1, j + 1), at(i, j + 1)]);
                }
            }
        }
        if let Some(&m) = poly.face_materials.get(tri.tri_face[t] as usize) {
            face_materials.resize(faces.len(), m);
        }
    }
    let mut out =
        PolyMesh::from_faces(format!("{}-lagrange-surface", poly.name), positions, &faces);
    out.origin = poly.origin;
    out.materials = poly.materials.clone();
    if !poly.face_materials.is_empty() {
        out.face_materials = face_materials;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::accel::patch;
    use crate::mesh::primitives;
    use crate::method::{Method, PatchShading};
    use crate::smoothing::{prepare, Field};

    fn field(mesh: &PolyMesh, alpha_milli: u16) -> (TriMesh, LagrangeSurfaceField) {
        let p = prepare(
            mesh,
            Method::LagrangeSurface {
                alpha_milli,
                shading: PatchShading::Geometric,
            },
        )
        .unwrap();
        let Field::LagrangeSurface(f) = p.field else {
            panic!("wrong field")
        };
        (p.mesh, f)
    }

    fn barycentrics() -> impl Iterator<Item = Vec3> {
        (0..=6).flat_map(|i| {
            (0..=6 - i).map(move |j| {
                let (u, v) = (i as f32 / 6.0, j as f32 / 6.0);
                Vec3::new(1.0 - u - v, u, v)
            })
        })
    }

    #[test]
    fn patches_interpolate_corners_and_mid_edge_nodes() {
        let mesh = primitives::uv_sphere(8, 6, Vec3::ONE);
        let (tri, f) = field(&mesh, 750);
        let n = PhongField::new(&mesh, NormalWeight::Mean).vertex_normals;
        for t in 0..tri.tris.len() {
            let idx = tri.tris[t].map(|i| i as usize);
            let net = &f.patches[t];
            for k in 0..3 {
                let (a, b) = (idx[k], idx[(k + 1) % 3]);
                let mut w = Vec3::ZERO;
                w[k] = 1.0;
                assert_eq!(patch::eval(net, w), tri.positions[a]);
                w[k] = 0.5;
                w[(k + 1) % 3] = 0.5;
                let node = mid_edge_node(tri.positions[a], n[a], tri.positions[b], n[b], 0.75);
                assert!((patch::eval(net, w) - node).length() < 1e-6);
            }
        }
    }

    #[test]
    fn alpha_zero_is_the_flat_triangle() {
        let mesh = primitives::torus(8, 6);
        let (tri, f) = field(&mesh, 0);
        for t in 0..tri.tris.len() as u32 {
            let [a, b, c] = tri.corners(t);
            for w in barycentrics() {
                let flat = a * w.x + b * w.y + c * w.z;
                assert!((f.point(t, w) - flat).length() < 1e-6);
                assert!(f.patch_normal(&tri, t, w).dot(tri.face_normal(t)) > 0.9999);
            }
        }
    }

    #[test]
    fn sphere_patches_are_closer_to_the_sphere_than_the_facets() {
        let mesh = primitives::uv_sphere(16, 12, Vec3::ONE);
        let (flat_tri, flat) = field(&mesh, 0);
        let (tri, f) = field(&mesh, 750);
        let err = |tri: &TriMesh, f: &LagrangeSurfaceField| {
            let mut worst = 0f32;
            for t in 0..tri.tris.len() as u32 {
                for w in barycentrics() {
                    worst = worst.max((f.point(t, w).length() - 1.0).abs());
                }
            }
            worst
        };
        let (e_flat, e_curved) = (err(&flat_tri, &flat), err(&tri, &f));
        assert!(e_curved < e_flat / 2.0, "curved {e_curved} flat {e_flat}");
        // alpha 1/2 is exact to second order on a sphere (module comment).
        let (half_tri, half) = field(&mesh, 500);
        let e_half = err(&half_tri, &half);
        assert!(e_half < e_flat / 5.0, "alpha 0.5 {e_half} flat {e_flat}");
        // And the patch normal is close to the radial direction.
        for t in 0..tri.tris.len() as u32 {
            for w in barycentrics() {
                let p = f.point(t, w);
                assert!(
                    f.patch_normal(&tri, t, w).dot(p.normalize()) > 0.99,
                    "{t} {w}"
                );
            }
        }
    }

    #[test]
    fn shared_edges_have_bit_identical_control_points_and_rims_stay_straight() {
        // A closed mesh: every edge's two patches hold the same control point.
        let mesh = primitives::torus(10, 6);
        let (tri, f) = field(&mesh, 750);
        let edges = tri.edge_map();
        for e in 0..edges.edge_count() {
            let held: Vec<Vec3> = edges
                .uses(e)
                .iter()
                .map(|u| f.patches[u.face as usize][3 + u.corner as usize])
                .collect();
            assert_eq!(held.len(), 2);
            assert_eq!(held[0], held[1]);
        }
        // An open fan: its rim edges stay straight, the inner ones bend.
        let mut p = vec![Vec3::new(0.0, 0.3, 0.0)];
        for i in 0..6 {
            let a = std::f32::consts::TAU * i as f32 / 6.0;
            p.push(Vec3::new(a.cos(), 0.0, -a.sin()));
        }
        let faces: Vec<Vec<u32>> = (0..6).map(|i| vec![0, 1 + i, 1 + (i + 1) % 6]).collect();
        let fan = PolyMesh::from_faces("fan", p, &faces);
        let (tri, f) = field(&fan, 750);
        for t in 0..tri.tris.len() {
            let [a, b, c] = tri.corners(t as u32);
            // Edge 1-2 of each fan triangle is on the rim.
            assert!((f.patches[t][4] - (b + c) * 0.5).length() < 1e-6);
            assert!((f.patches[t][3] - (a + b) * 0.5).length() > 1e-3);
        }
    }

    #[test]
    fn tessellation_is_closed_and_on_the_patches() {
        let mesh = primitives::uv_sphere(8, 6, Vec3::ONE);
        let (tri, f) = field(&mesh, 750);
        let out = tessellate(&mesh, &tri, &f, 2);
        assert_eq!(out.face_count(), tri.tris.len() * 16);
        let e = crate::mesh::topology::EdgeMap::new(&out);
        let open = (0..e.edge_count())
            .filter(|&i| e.uses(i).len() != 2)
            .count();
        assert_eq!(open, 0, "the tessellation of a closed mesh is closed");
        // Every output vertex is a point of some patch: near the unit sphere, outside by at
        // most alpha's overshoot (about theta^2 / 4 for edges of half-angle theta, 0.04
        // here), never inside by the facets' sag.
        for p in &out.positions {
            assert!(p.length() > 0.99 && p.length() < 1.05, "{p}");
        }
    }
}
