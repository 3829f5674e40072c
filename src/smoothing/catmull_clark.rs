//! Catmull-Clark subdivision on general polygon meshes.
//!
//! Method: E. Catmull and J. Clark, "Recursively generated B-spline surfaces on arbitrary
//! topological meshes", Computer-Aided Design 10(6), 1978, with the boundary and crease
//! rules of the cubic B-spline curve (as in Hoppe et al., "Piecewise smooth surface
//! reconstruction", SIGGRAPH 1994, and DeRose et al., "Subdivision surfaces in character
//! animation", SIGGRAPH 1998). One level turns an n-sided face into n quads.
//!
//! - Face point: the mean of the face's vertices.
//! - Edge point, edge of exactly two faces: the mean of its two endpoints and the two face
//!   points. Sharp edges (a boundary, one face; a non-manifold fin, three or more faces;
//!   a crease of smooth-by-angle, see [`super::crease`]) take their midpoint, so a fin does
//!   not pull its faces together.
//! - Vertex point, smooth vertex of valence n (edges around it):
//!   `(Q + 2R + (n - 3) S) / n`, Q the mean of the adjacent face points, R the mean of the
//!   ORIGINAL midpoints of the adjacent edges (not the new edge points: averaging those
//!   would count the face points twice), S the old position. A vertex with one sharp edge
//!   (a dart) also takes this rule.
//! - Vertex point on a boundary or crease (exactly two sharp edges, one fan of faces):
//!   `3/4 S + 1/8 (a + b)`, a and b its neighbours along the two sharp edges.
//! - Fixed: a boundary vertex of one face only (a corner, so a quad patch keeps its
//!   corners), a vertex where three or more sharp edges meet, a vertex whose faces form
//!   several fans (bow-ties, fin ends; no single ring describes the surface there) and an
//!   isolated vertex (kept, with its index, so vertex counts follow the formula).
//!
//! Degenerate faces (repeated indices, zero area) and duplicate faces go through the same
//! rules; every weight divides by a count that is at least one where it is used, so no
//! input makes a non-finite point from finite ones.
//!
//! Numbering: vertex points keep their vertices' indices, edge points follow in edge-id
//! order, then face points in face order. The child of corner k of a face is the quad
//! `v_k, edge(k, k+1), face, edge(k-1, k)`, wound like its parent.

use glam::Vec3;

use super::crease::Creases;
use super::subdivision::{child, child_materials, crease_point, vertex_rules, VertexRule};
use crate::mesh::topology::EdgeMap;
use crate::mesh::PolyMesh;

/// One level of Catmull-Clark subdivision of `mesh`.
pub fn subdivide(mesh: &PolyMesh) -> PolyMesh {
    subdivide_creased(mesh, &Creases::default()).0
}

/// One level with `creases` sharp, and the creases of the result.
pub fn subdivide_creased(mesh: &PolyMesh, creases: &Creases) -> (PolyMesh, Creases) {
    let edges = EdgeMap::new(mesh);
    let sharp = creases.sharp_edges(&edges);
    let rules = vertex_rules(mesh, &edges, &sharp, true);
    let p = &mesh.positions;
    let (v_count, e_count, f_count) = (p.len(), edges.edge_count(), mesh.face_count());

    // Face points, and the sum of face points around each vertex (for Q).
    let face_points: Vec<Vec3> = mesh
        .faces()
        .map(|face| face.iter().map(|&v| p[v as usize]).sum::<Vec3>() / face.len() as f32)
        .collect();
    let mut q_sum = vec![Vec3::ZERO; v_count];
    let mut q_count = vec![0u32; v_count];
    for (f, face) in mesh.faces().enumerate() {
        for &v in face {
            q_sum[v as usize] += face_points[f];
            q_count[v as usize] += 1;
        }
    }

    // Edge points, and the sum of original edge midpoints around each vertex (for R).
    let mut r_sum = vec![Vec3::ZERO; v_count];
    let mut r_count = vec![0u32; v_count];
    let mut positions = Vec::with_capacity(v_count + e_count + f_count);
    positions.resize(v_count, Vec3::ZERO);
    for (e, &[a, b]) in edges.edges.iter().enumerate() {
        let mid = 0.5 * (p[a as usize] + p[b as usize]);
        for v in [a, b] {
            r_sum[v as usize] += mid;
            r_count[v as usize] += 1;
        }
        positions.push(match edges.uses(e) {
            [u, w] if !sharp[e] => {
                0.5 * mid + 0.25 * (face_points[u.face as usize] + face_points[w.face as usize])
            }
            _ => mid,
        });
    }
    positions.extend_from_slice(&face_points);

    // Vertex points.
    for v in 0..v_count {
        positions[v] = match rules[v] {
            VertexRule::Smooth => {
                let n = r_count[v] as f32;
                let q = q_sum[v] / q_count[v] as f32;
                let r = r_sum[v] / n;
                (q + 2.0 * r + (n - 3.0) * p[v]) / n
            }
            VertexRule::Crease(along) => crease_point(p, v, along),
            VertexRule::Fixed => p[v],
        };
    }

    // Faces: one quad per parent corner.
    let e_base = v_count as u32;
    let f_base = e_base + e_count as u32;
    let mut face_starts = Vec::with_capacity(mesh.indices.len() + 1);
    let mut indices = Vec::with_capacity(4 * mesh.indices.len());
    face_starts.push(0);
    for f in 0..f_count {
        let face = mesh.face(f);
        let start = mesh.face_starts[f] as usize;
        let n = face.len();
        let edge = |k: usize| e_base + edges.corner_edges[start + k % n];
        for (k, &v) in face.iter().enumerate() {
            indices.extend_from_slice(&[v, edge(k), f_base + f as u32, edge(k + n - 1)]);
            face_starts.push(indices.len() as u32);
        }
    }
    let face_materials = child_materials(mesh, |f| mesh.face(f).len());
    let child_creases = creases.children(&edges, v_count);
    (
        child(mesh, positions, face_starts, indices, face_materials),
        child_creases,
    )
}
