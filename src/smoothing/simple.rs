//! Simple (midpoint) subdivision: the paper's "subdivision" beside Catmull-Clark.
//!
//! Method: split every face without moving any point, so planar faces keep their surface
//! and only get smaller (a non-planar quad's four children follow its centroid, not the
//! fan triangulation `flat` traces) (the paper's Table 2 shows 192 -> 768, a 1 -> 4
//! split). The paper does not say how it splits faces other than triangles; the choices
//! here:
//!
//! - a triangle becomes 4 triangles: one per corner and the middle one, through the three
//!   edge midpoints (no centroid, as the paper's 4x face counts require);
//! - a quad becomes 4 quads through the edge midpoints and the centroid;
//! - an n-gon (n >= 5) becomes n quads the same way, like Catmull-Clark's topology, so no
//!   face of more than four sides survives a level.
//!
//! Each edge midpoint is made once, by edge id, and shared by the faces on the edge, so a
//! closed mesh stays closed. The centroid is the plain mean of the face's vertices. Nothing
//! moves, so boundaries, fins, bow-ties and degenerate faces need no rule of their own:
//! their midpoints are simply midpoints. Isolated vertices are kept (with their index).
//!
//! Numbering: the parent's vertices keep their indices, edge midpoints follow in edge-id
//! order, then the centroids of the faces that are not triangles, in face order.

use glam::Vec3;

use super::crease::Creases;
use super::subdivision::{child, child_materials};
use crate::mesh::topology::EdgeMap;
use crate::mesh::PolyMesh;

/// One level of midpoint subdivision of `mesh`.
pub fn subdivide(mesh: &PolyMesh) -> PolyMesh {
    subdivide_creased(mesh, &Creases::default()).0
}

/// One level, and the halves of `creases` (nothing moves, so they only matter to a
/// `+phong` pass).
pub fn subdivide_creased(mesh: &PolyMesh, creases: &Creases) -> (PolyMesh, Creases) {
    let edges = EdgeMap::new(mesh);
    let v_count = mesh.positions.len();
    let e_base = v_count as u32;
    let f_base = e_base + edges.edge_count() as u32;

    // Points: originals, edge midpoints, centroids of non-triangles.
    let mut positions = Vec::with_capacity(v_count + edges.edge_count() + mesh.face_count());
    positions.extend_from_slice(&mesh.positions);
    positions.extend(
        edges
            .edges
            .iter()
            .map(|&[a, b]| 0.5 * (mesh.positions[a as usize] + mesh.positions[b as usize])),
    );
    for face in mesh.faces().filter(|f| f.len() != 3) {
        let sum: Vec3 = face.iter().map(|&v| mesh.positions[v as usize]).sum();
        positions.push(sum / face.len() as f32);
    }

    // Faces, wound like their parent: corner k's child runs v_k, mid(k, k+1), ..., mid(k-1, k).
    let mut face_starts = Vec::with_capacity(4 * mesh.face_count() + 1);
    let mut indices = Vec::with_capacity(4 * mesh.indices.len());
    face_starts.push(0);
    let mut centroid = f_base;
    for f in 0..mesh.face_count() {
        let face = mesh.face(f);
        let start = mesh.face_starts[f] as usize;
        let n = face.len();
        let mid = |k: usize| e_base + edges.corner_edges[start + k % n];
        if n == 3 {
            for (k, &v) in face.iter().enumerate() {
                indices.extend_from_slice(&[v, mid(k), mid(k + 2)]);
                face_starts.push(indices.len() as u32);
            }
            indices.extend_from_slice(&[mid(0), mid(1), mid(2)]);
            face_starts.push(indices.len() as u32);
        } else {
            for (k, &v) in face.iter().enumerate() {
                indices.extend_from_slice(&[v, mid(k), centroid, mid(k + n - 1)]);
                face_starts.push(indices.len() as u32);
            }
            centroid += 1;
        }
    }
    let face_materials = child_materials(mesh, |f| {
        let n = mesh.face(f).len();
        if n == 3 {
            4
        } else {
            n
        }
    });
    (
        child(mesh, positions, face_starts, indices, face_materials),
        creases.children(&edges, v_count),
    )
}
