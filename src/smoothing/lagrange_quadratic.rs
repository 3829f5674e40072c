//! The quadratic Lagrange triangle ("lagrange-quadratic"): the closed form of the paper's
//! idea on a triangle, added by lagrt (`PAPER.md` section 4).
//!
//! The 6-node quadratic Lagrange element (P2) over the barycentrics `w` of a hit
//! interpolates three vertex normals `N_i` and three mid-edge normals `M_ij`:
//!
//! `N = sum_i w_i (2 w_i - 1) N_i + sum_{i<j} 4 w_i w_j M_ij`, normalised.
//!
//! Choices, where the spec leaves them open:
//! - Vertex normals follow the paper's rule (plain mean of the unit polygon normals,
//!   [`NormalWeight::Mean`]), as phong uses them; a cancelled vertex normal (both sides
//!   of a sheet) is replaced by the face normal at hit time, as phong does.
//! - Edges are those of the traced triangles, so the diagonal of a fan-triangulated quad
//!   has its own mid-edge normal too (both halves share it, like any other edge).
//! - One mid-edge normal per undirected edge, shared by every triangle on it, so the field
//!   is continuous across edges wherever the vertex normals are. Rules ([`MidEdgeRule`]):
//!   `average` is the normalised mean of the two vertex normals; `pn` is the PN-triangle
//!   rule of Vlachos et al. 2001, `normalise(N_i + N_j - v_ij (P_j - P_i))` with
//!   `v_ij = 2 (P_j - P_i).(N_i + N_j) / |P_j - P_i|^2` (symmetric in i and j); `faces` is
//!   the normalised mean of the polygon normals of every triangle on the edge (one on a
//!   boundary, all of them on a non-manifold edge).
//! - Robustness: for `average` and `pn` a cancelled vertex normal is replaced by the edge's
//!   `faces` normal; a mid-edge normal that still cancels (or a rule that degenerates) falls
//!   back along `pn` -> `average` -> `faces`, and where even the face normals cancel each
//!   triangle on the edge uses its own face normal there. An interpolated normal that
//!   vanishes falls back to the face normal. Results are always unit and finite.
//! - Memory and speed: the mid-edge normals are computed once per edge and copied into
//!   each triangle (three normals, 36 bytes per triangle beyond phong's vertex normals), so
//!   a hit reads them in one place with no indirection or branch. O(1) per hit, no
//!   search.
//! - Shadow rays start from Hanika's terminator point over the vertex normals, as phong's.

use glam::Vec3;

use super::phong::{normalize_or, terminator_point, PhongField};
use super::{ShadingField, SurfacePoint, TriMesh};
use crate::mesh::topology::EdgeMap;
use crate::mesh::PolyMesh;
use crate::method::{MidEdgeRule, NormalWeight};

/// Vertex normals, one mid-edge normal per edge and each triangle's three edges.
#[derive(Debug, Clone)]
pub struct LagrangeQuadraticField {
    /// The vertex normals (and the phong corner-normal fallback).
    pub phong: PhongField,
    /// Per triangle, the unit mid-edge normals of its edges from corner 0 to 1, 1 to 2 and
    /// 2 to 0: the same value in every triangle on an edge, except where the face normals
    /// across it cancel and each triangle keeps its own.
    pub mid_edge_normals: Vec<[Vec3; 3]>,
}

impl LagrangeQuadraticField {
    /// The field of `tri` (the triangles of `poly`) with mid-edge normals by `rule`.
    pub fn new(poly: &PolyMesh, tri: &TriMesh, rule: MidEdgeRule) -> Self {
        let phong = PhongField::new(poly, NormalWeight::Mean);
        let edges = tri.edge_map();
        let edge_normals: Vec<Vec3> = (0..edges.edge_count())
            .map(|e| mid_edge_normal(tri, &phong.vertex_normals, &edges, e, rule))
            .collect();
        let mid_edge_normals = edges
            .corner_edges
            .chunks_exact(3)
            .enumerate()
            .map(|(t, c)| {
                let face = tri.face_normal(t as u32);
                [c[0], c[1], c[2]].map(|e| {
                    let m = edge_normals[e as usize];
                    if m == Vec3::ZERO {
                        face
                    } else {
                        m
                    }
                })
            })
            .collect();
        LagrangeQuadraticField {
            phong,
            mid_edge_normals,
        }
    }
}

/// The P2 interpolation of corner normals `n` and mid-edge normals `m` (`m[0]` on the edge
/// from corner 0 to 1, `m[1]` from 1 to 2, `m[2]` from 2 to 0) at barycentrics `w`, before
/// normalisation.
#[inline]
pub fn p2_interpolate(w: Vec3, n: [Vec3; 3], m: [Vec3; 3]) -> Vec3 {
    n[0] * (w.x * (2.0 * w.x - 1.0))
        + n[1] * (w.y * (2.0 * w.y - 1.0))
        + n[2] * (w.z * (2.0 * w.z - 1.0))
        + (m[0] * (w.x * w.y) + m[1] * (w.y * w.z) + m[2] * (w.z * w.x)) * 4.0
}

/// `v / |v|` when `v` is not negligible against `mass` (the summed lengths that made it);
/// zero where it cancels or is not finite.
fn unit_or_zero(v: Vec3, mass: f32) -> Vec3 {
    let len = v.length();
    if len.is_finite() && len > 1e-4 * mass && len > 0.0 {
        v / len
    } else {
        Vec3::ZERO
    }
}

/// The mid-edge normal of edge `e` by `rule`, with the fallbacks the module documents.
fn mid_edge_normal(
    tri: &TriMesh,
    vertex_normals: &[Vec3],
    edges: &EdgeMap,
    e: usize,
    rule: MidEdgeRule,
) -> Vec3 {
    // Mean of the polygon normals of the triangles on the edge.
    let uses = edges.uses(e);
    let faces = unit_or_zero(
        uses.iter().map(|u| tri.face_normal(u.face)).sum(),
        uses.len() as f32,
    );
    let [a, b] = edges.edges[e].map(|v| v as usize);
    let or_faces = |n: Vec3| if n == Vec3::ZERO { faces } else { n };
    let (ni, nj) = (or_faces(vertex_normals[a]), or_faces(vertex_normals[b]));
    let average = unit_or_zero(ni + nj, 2.0);
    let pick = |n: Vec3, fallback: Vec3| if n == Vec3::ZERO { fallback } else { n };
    match rule {
        MidEdgeRule::Faces => faces,
        MidEdgeRule::Average => pick(average, faces),
        MidEdgeRule::Pn => {
            let d = tri.positions[b] - tri.positions[a];
            let v = 2.0 * d.dot(ni + nj) / d.length_squared();
            let pn = unit_or_zero(ni + nj - v * d, 2.0 + (v * d).length());
            pick(pn, pick(average, faces))
        }
    }
}

impl ShadingField for LagrangeQuadraticField {
    #[inline]
    fn shading_normal(&self, mesh: &TriMesh, hit: &SurfacePoint) -> Vec3 {
        let n = self.phong.corner_normals(mesh, hit.tri);
        let m = self.mid_edge_normals[hit.tri as usize];
        normalize_or(p2_interpolate(hit.b, n, m), mesh.face_normal(hit.tri))
    }

    #[inline]
    fn shadow_point(&self, mesh: &TriMesh, hit: &SurfacePoint) -> Vec3 {
        terminator_point(
            mesh.corners(hit.tri),
            self.phong.corner_normals(mesh, hit.tri),
            hit.b,
            hit.p,
        )
    }

    fn heap_bytes(&self) -> usize {
        self.phong.heap_bytes()
            + self.mid_edge_normals.capacity() * std::mem::size_of::<[Vec3; 3]>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::primitives;
    use crate::smoothing::prepare;
    use crate::smoothing::Field;

    /// The six P2 basis functions at `w`: corners 0, 1, 2 then mid-edges 01, 12, 20.
    fn basis(w: Vec3) -> [f32; 6] {
        [
            w.x * (2.0 * w.x - 1.0),
            w.y * (2.0 * w.y - 1.0),
            w.z * (2.0 * w.z - 1.0),
            4.0 * w.x * w.y,
            4.0 * w.y * w.z,
            4.0 * w.z * w.x,
        ]
    }

    fn barycentrics() -> impl Iterator<Item = Vec3> {
        (0..=10).flat_map(|i| {
            (0..=10 - i).map(move |j| {
                let (u, v) = (i as f32 / 10.0, j as f32 / 10.0);
                Vec3::new(u, v, 1.0 - u - v)
            })
        })
    }

    #[test]
    fn basis_is_a_partition_of_unity() {
        for w in barycentrics() {
            let s: f32 = basis(w).iter().sum();
            assert!((s - 1.0).abs() < 1e-5, "{w}: {s}");
        }
    }

    #[test]
    fn basis_interpolates_at_its_six_nodes() {
        let nodes = [
            Vec3::X,
            Vec3::Y,
            Vec3::Z,
            Vec3::new(0.5, 0.5, 0.0),
            Vec3::new(0.0, 0.5, 0.5),
            Vec3::new(0.5, 0.0, 0.5),
        ];
        for (i, &w) in nodes.iter().enumerate() {
            for (j, &l) in basis(w).iter().enumerate() {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((l - want).abs() < 1e-6, "node {i}, basis {j}: {l}");
            }
        }
    }

    #[test]
    fn p2_reproduces_quadratic_data_exactly() {
        // A quadratic vector field over the barycentric plane, sampled at the six nodes.
        let f = |w: Vec3| {
            Vec3::new(
                1.0 + 2.0 * w.x - w.y * w.y + 3.0 * w.x * w.z,
                w.y * w.z - 0.5 * w.x,
                0.25 + w.z * w.z,
            )
        };
        let n = [f(Vec3::X), f(Vec3::Y), f(Vec3::Z)];
        let m = [
            f(Vec3::new(0.5, 0.5, 0.0)),
            f(Vec3::new(0.0, 0.5, 0.5)),
            f(Vec3::new(0.5, 0.0, 0.5)),
        ];
        for w in barycentrics() {
            assert!((p2_interpolate(w, n, m) - f(w)).length() < 1e-5, "{w}");
        }
    }

    #[test]
    fn average_rule_on_linear_data_is_linear_interpolation() {
        // Mid-edge values by the average rule before normalisation: the edge mean.
        let n = [
            Vec3::new(0.3, 1.0, -0.2),
            Vec3::new(-0.5, 0.8, 0.1),
            Vec3::new(0.2, 0.4, 0.9),
        ];
        let m = [
            (n[0] + n[1]) * 0.5,
            (n[1] + n[2]) * 0.5,
            (n[2] + n[0]) * 0.5,
        ];
        for w in barycentrics() {
            let linear = n[0] * w.x + n[1] * w.y + n[2] * w.z;
            assert!((p2_interpolate(w, n, m) - linear).length() < 1e-5, "{w}");
        }
    }

    #[test]
    fn mid_edge_normals_are_shared_and_unit() {
        let mesh = primitives::torus(12, 8);
        for rule in [MidEdgeRule::Average, MidEdgeRule::Pn, MidEdgeRule::Faces] {
            let p = prepare(&mesh, crate::method::Method::LagrangeQuadratic(rule)).unwrap();
            let Field::LagrangeQuadratic(f) = &p.field else {
                panic!("wrong field")
            };
            // Closed mesh: each edge has two triangles, which hold the same unit normal.
            let edges = p.mesh.edge_map();
            for e in 0..edges.edge_count() {
                let held: Vec<Vec3> = edges
                    .uses(e)
                    .iter()
                    .map(|u| f.mid_edge_normals[u.face as usize][u.corner as usize])
                    .collect();
                assert_eq!(held.len(), 2);
                assert_eq!(held[0], held[1], "edge {e}");
                assert!((held[0].length() - 1.0).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn pn_mid_edge_normal_of_a_circle_arc_is_the_arc_normal() {
        // Two points of the unit circle with their true normals: the PN rule reflects the
        // mean normal in the edge's perpendicular plane, which for an arc is the radial
        // direction at the arc's midpoint.
        let (a, b) = (0.3f32, 0.9f32);
        let pi = Vec3::new(a.cos(), a.sin(), 0.0);
        let pj = Vec3::new(b.cos(), b.sin(), 0.0);
        let mesh = PolyMesh::from_faces("arc", vec![pi, pj, Vec3::Z], &[vec![0, 1, 2]]);
        let tri = TriMesh::from_poly(&mesh);
        let edges = tri.edge_map();
        let e = (0..edges.edge_count())
            .find(|&e| edges.edges[e] == [0, 1])
            .unwrap();
        let n = mid_edge_normal(&tri, &[pi, pj, Vec3::Z], &edges, e, MidEdgeRule::Pn);
        let mid = 0.5 * (a + b);
        assert!(
            (n - Vec3::new(mid.cos(), mid.sin(), 0.0)).length() < 1e-5,
            "{n}"
        );
        // Equal normals on a tilted edge: the rule reflects the normal in the plane
        // perpendicular to the edge.
        let up = Vec3::Y;
        let n = mid_edge_normal(&tri, &[up, up, up], &edges, e, MidEdgeRule::Pn);
        let d = (pj - pi).normalize();
        assert!((n - (up - 2.0 * d.dot(up) * d)).length() < 1e-5, "{n}");
    }
}
