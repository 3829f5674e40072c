//! Loop subdivision for triangle meshes (a method lagrt adds beside the paper's two).
//!
//! Method: C. Loop, "Smooth subdivision surfaces based on triangles", M.S. thesis,
//! University of Utah, 1987, with the masks OpenSubdiv uses (`sdc/loopScheme.h`, the same
//! as MeshLab's): Loop's original vertex weights by default, J. Warren's simplified ones
//! ("Subdivision methods for geometric design", 1995) as `loop:N:warren`, and the
//! boundary and crease rules of the cubic B-spline curve (as in Hoppe et al., "Piecewise
//! smooth surface reconstruction", SIGGRAPH 1994). One level turns each triangle into
//! four.
//!
//! - Polygons are fan-triangulated from their first vertex first, since Loop's masks are
//!   defined on triangles only; the fan's diagonals then smooth like any other edge.
//! - Edge point, edge of exactly two triangles: `3/8 (a + b) + 1/8 (c + d)`, a and b its
//!   endpoints, c and d the opposite corners. Sharp edges (a boundary, one triangle; a
//!   non-manifold fin, three or more; a crease of smooth-by-angle, see [`super::crease`])
//!   take their midpoint.
//! - Vertex point, smooth vertex of valence n: `(1 - n w) S + w * sum(neighbours)`, with
//!   Loop's `w = (5/8 - beta^2) / n`, `beta = 3/8 + cos(2 pi / n) / 4` (exactly 1/16 at
//!   n = 6, as OpenSubdiv specialises it), or Warren's `w = 3 / (8 n)` for n > 3 and
//!   `3/16` for n = 3. Valences below 3 occur only on degenerate input (a two-triangle
//!   pillow) and take the same formulas, still affine combinations. A vertex with one
//!   sharp edge (a dart) also takes this rule.
//! - Vertex point on a boundary or crease (exactly two sharp edges, one fan of faces):
//!   `3/4 S + 1/8 (a + b)`, the B-spline curve mask, a and b its neighbours along the two
//!   sharp edges. Unlike Catmull-Clark here, a boundary vertex of a single triangle is not
//!   pinned: fan triangulation decides how many triangles a polygon's corner has, and the
//!   curve rule should not depend on that.
//! - Fixed: a vertex where three or more sharp edges meet, a vertex whose triangles form
//!   several fans (bow-ties, fin ends) and an isolated vertex (kept, with its index).
//!
//! Degenerate and duplicate triangles go through the same rules; every weight divides by
//! a count that is at least one where it is used.
//!
//! Numbering: vertex points keep their vertices' indices, edge points follow in edge-id
//! order. The children of triangle (v0, v1, v2) with edges e0 = v0v1, e1 = v1v2, e2 = v2v0
//! are (v0, e0, e2), (v1, e1, e0), (v2, e2, e1) and (e0, e1, e2), wound like their parent.

use std::borrow::Cow;

use glam::Vec3;

use super::crease::Creases;
use super::subdivision::{child, child_materials, crease_point, vertex_rules, VertexRule};
use crate::mesh::topology::EdgeMap;
use crate::mesh::PolyMesh;

/// The smooth-vertex weights of Loop subdivision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopWeights {
    /// Loop's original weights, as OpenSubdiv and MeshLab use them.
    Loop,
    /// Warren's simplified weights.
    Warren,
}

impl LoopWeights {
    /// The weight of each of the `n` ring neighbours of a smooth vertex (the vertex keeps
    /// `1 - n w`).
    pub fn ring_weight(self, n: u32) -> f32 {
        match (self, n) {
            // Only an isolated vertex has no ring, and it stays fixed; no division by 0.
            (_, 0) => 0.0,
            (LoopWeights::Loop, 6) => 1.0 / 16.0,
            (LoopWeights::Loop, _) => {
                let n = f64::from(n);
                let beta = 0.375 + 0.25 * (std::f64::consts::TAU / n).cos();
                ((0.625 - beta * beta) / n) as f32
            }
            (LoopWeights::Warren, 3) => 3.0 / 16.0,
            (LoopWeights::Warren, _) => 3.0 / (8.0 * n as f32),
        }
    }
}

/// One level of Loop subdivision of `mesh` (fan-triangulated first where it has polygons),
/// with Loop's original weights.
pub fn subdivide(mesh: &PolyMesh) -> PolyMesh {
    subdivide_creased(mesh, &Creases::default(), LoopWeights::Loop).0
}

/// One level with `weights` and `creases` sharp, and the creases of the result.
pub fn subdivide_creased(
    mesh: &PolyMesh,
    creases: &Creases,
    weights: LoopWeights,
) -> (PolyMesh, Creases) {
    let tri = triangulated(mesh);
    let mesh = tri.as_ref();
    let edges = EdgeMap::new(mesh);
    let sharp = creases.sharp_edges(&edges);
    let rules = vertex_rules(mesh, &edges, &sharp, false);
    let p = &mesh.positions;
    let v_count = p.len();
    let corner = |face: u32, k: u32| mesh.indices[(3 * face + k % 3) as usize] as usize;

    // Edge points, and each vertex's ring of neighbours.
    let mut ring = vec![Vec3::ZERO; v_count];
    let mut valence = vec![0u32; v_count];
    let mut positions = Vec::with_capacity(v_count + edges.edge_count());
    positions.resize(v_count, Vec3::ZERO);
    for (e, &[a, b]) in edges.edges.iter().enumerate() {
        let (pa, pb) = (p[a as usize], p[b as usize]);
        ring[a as usize] += pb;
        ring[b as usize] += pa;
        valence[a as usize] += 1;
        valence[b as usize] += 1;
        positions.push(match edges.uses(e) {
            [u, w] if !sharp[e] => {
                let (c, d) = (corner(u.face, u.corner + 2), corner(w.face, w.corner + 2));
                0.375 * (pa + pb) + 0.125 * (p[c] + p[d])
            }
            _ => 0.5 * (pa + pb),
        });
    }

    // Vertex points.
    for v in 0..v_count {
        positions[v] = match rules[v] {
            VertexRule::Smooth => {
                let w = weights.ring_weight(valence[v]);
                (1.0 - valence[v] as f32 * w) * p[v] + w * ring[v]
            }
            VertexRule::Crease(along) => crease_point(p, v, along),
            VertexRule::Fixed => p[v],
        };
    }

    // Faces: four triangles per parent triangle.
    let e_base = v_count as u32;
    let t_count = mesh.face_count();
    let mut indices = Vec::with_capacity(12 * t_count);
    for t in 0..t_count {
        let e = |k: usize| e_base + edges.corner_edges[3 * t + k % 3];
        for (k, &v) in mesh.face(t).iter().enumerate() {
            indices.extend_from_slice(&[v, e(k), e(k + 2)]);
        }
        indices.extend_from_slice(&[e(0), e(1), e(2)]);
    }
    let face_starts = (0..=4 * t_count as u32).map(|f| 3 * f).collect();
    let face_materials = child_materials(mesh, |_| 4);
    (
        child(mesh, positions, face_starts, indices, face_materials),
        creases.children(&edges, v_count),
    )
}

/// `mesh` with every polygon fan-triangulated from its first vertex (borrowed when it is
/// all triangles already), materials carried to the fan's triangles.
fn triangulated(mesh: &PolyMesh) -> Cow<'_, PolyMesh> {
    if mesh.faces().all(|f| f.len() == 3) {
        return Cow::Borrowed(mesh);
    }
    let mut indices = Vec::with_capacity(3 * mesh.triangle_count());
    for face in mesh.faces() {
        for k in 1..face.len().saturating_sub(1) {
            indices.extend_from_slice(&[face[0], face[k], face[k + 1]]);
        }
    }
    let face_starts = (0..=(indices.len() / 3) as u32).map(|f| 3 * f).collect();
    let face_materials = child_materials(mesh, |f| mesh.face(f).len().saturating_sub(2));
    Cow::Owned(child(
        mesh,
        mesh.positions.clone(),
        face_starts,
        indices,
        face_materials,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A closed bipyramid: a slightly irregular ring of `n` vertices, apex `n` on top
    /// (valence n) and apex `n + 1` below.
    fn bipyramid(n: u32) -> PolyMesh {
        let mut pos: Vec<Vec3> = (0..n)
            .map(|i| {
                let phi = std::f32::consts::TAU * i as f32 / n as f32;
                let r = 1.0 + 0.1 * (i % 3) as f32;
                Vec3::new(r * phi.cos(), 0.05 * i as f32, -r * phi.sin())
            })
            .collect();
        pos.extend([Vec3::new(0.1, 1.0, 0.2), Vec3::new(0.0, -1.0, 0.0)]);
        let mut faces = Vec::new();
        for i in 0..n {
            let j = (i + 1) % n;
            faces.push(vec![i, j, n]);
            faces.push(vec![j, i, n + 1]);
        }
        PolyMesh::from_faces("bipyramid", pos, &faces)
    }

    #[test]
    fn valence_5_and_7_vertices_follow_loops_formula() {
        for n in [5u32, 7] {
            let m = bipyramid(n);
            let ring: Vec3 = m.positions[..n as usize].iter().sum();
            let apex = m.positions[n as usize];
            let nf = n as f64;
            // Loop 1987 / OpenSubdiv: beta = 3/8 + cos(2 pi / n) / 4, w = (5/8 - beta^2) / n.
            let beta = 3.0 / 8.0 + (2.0 * std::f64::consts::PI / nf).cos() / 4.0;
            let w = ((5.0 / 8.0 - beta * beta) / nf) as f32;
            let expect = (1.0 - n as f32 * w) * apex + w * ring;
            let got = subdivide(&m).positions[n as usize];
            assert!((got - expect).length() < 1e-6, "n = {n}: {got} vs {expect}");
            // Warren: w = 3 / (8 n), which differs from Loop's away from valence 6.
            let w = 3.0 / (8.0 * n as f32);
            let warren = (1.0 - n as f32 * w) * apex + w * ring;
            let got = subdivide_creased(&m, &Creases::default(), LoopWeights::Warren).0;
            assert!(
                (got.positions[n as usize] - warren).length() < 1e-6,
                "n = {n}"
            );
            assert!((warren - expect).length() > 1e-3, "n = {n}");
        }
        // Valence 6 is the regular case: 1/16 per neighbour, 5/8 for the vertex.
        assert_eq!(LoopWeights::Loop.ring_weight(6), 1.0 / 16.0);
        assert!(
            (LoopWeights::Loop.ring_weight(6) - LoopWeights::Warren.ring_weight(6)).abs() < 1e-9
        );
    }
}
