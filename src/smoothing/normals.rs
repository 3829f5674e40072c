//! Vertex normals: the average of the normals of the faces around a vertex.

use glam::{Vec3, Vec4};

use crate::accel::bvh_pages::{whole_huge_pages, PageVec};
use crate::mesh::validate::traced_area_normal;
use crate::mesh::PolyMesh;
use crate::method::NormalWeight;

/// The unit (Newell) normal of each face of `mesh`, zero for the degenerate faces, which
/// are not traced: [`TriMesh::face_normals`](super::TriMesh::face_normals).
pub fn face_normals(mesh: &PolyMesh) -> Vec<Vec3> {
    (0..mesh.face_count())
        .map(|f| traced_area_normal(mesh, f).map_or(Vec3::ZERO, Vec3::normalize_or_zero))
        .collect()
}

/// Unit vertex normals of `mesh`. Where the face normals around a vertex cancel (both
/// sides of a double-sided sheet) or the vertex has no faces, the normal is zero: callers
/// fall back to the face normal there.
pub fn vertex_normals(mesh: &PolyMesh, weight: NormalWeight) -> Vec<Vec3> {
    vertex_normals_from(mesh, &face_normals(mesh), weight)
}

/// [`vertex_normals`] from the faces' unit normals `face_normals` (as [`face_normals`]
/// gives them), so preparing a mesh computes each face's normal once.
pub fn vertex_normals_from(
    mesh: &PolyMesh,
    face_normals: &[Vec3],
    weight: NormalWeight,
) -> Vec<Vec3> {
    match weight {
        NormalWeight::Mean => weighted_sum(mesh, face_normals, |_, _| |_| 1.0),
        // The face's area, once per face rather than at each of its corners.
        NormalWeight::Area => weighted_sum(mesh, face_normals, |f, _| {
            let area = mesh.face_area_normal(f).length() * 0.5;
            move |_| area
        }),
        NormalWeight::Angle => weighted_sum(mesh, face_normals, |_, face| {
            move |k| {
                let p = mesh.positions[face[k] as usize];
                let prev = mesh.positions[face[(k + face.len() - 1) % face.len()] as usize];
                let next = mesh.positions[face[(k + 1) % face.len()] as usize];
                (prev - p).angle_between(next - p)
            }
        }),
    }
}

/// The normalised sum of the unit face normals around each vertex, the corner `k` of face
/// `f` weighted by `weights(f, face)(k)`. Generic over the weights so that the paper's
/// plain mean (a weight of one) compiles to a loop of additions with no per-corner branch.
///
/// Each vertex's sum and total weight are accumulated in one four-lane vector (the weight
/// in the fourth lane; each lane adds as the separate sums did, so the bits are theirs):
/// a corner reads and writes one 16-byte slot where a sum array and a weight array took
/// two cache lines at scattered vertices. The accumulators are in huge pages (2.6 MB on
/// icosphere:7's 163,842 vertices, whose first touches in 4 KB pages were some 650 page
/// faults) and freed once the normals are made.
#[inline(always)]
fn weighted_sum<'m, C: Fn(usize) -> f32>(
    mesh: &'m PolyMesh,
    face_normals: &[Vec3],
    weights: impl Fn(usize, &'m [u32]) -> C,
) -> Vec<Vec3> {
    let vertices = mesh.positions.len();
    let mut acc = PageVec::new();
    acc.reserve(whole_huge_pages::<Vec4>(vertices));
    acc.resize(vertices, Vec4::ZERO);
    for (f, &unit) in face_normals.iter().enumerate() {
        if unit == Vec3::ZERO {
            continue;
        }
        let face = mesh.face(f);
        let weight = weights(f, face);
        for (k, &v) in face.iter().enumerate() {
            let w = weight(k);
            if w.is_finite() {
                acc[v as usize] += (unit * w).extend(w);
            }
        }
    }
    acc.iter()
        .map(|a| {
            let (s, m) = (a.truncate(), a.w);
            // A sum much shorter than the weights that made it means the normals cancel:
            // its direction is rounding noise.
            let len = s.length();
            if m > 0.0 && len > 1e-4 * m {
                s * len.recip()
            } else {
                Vec3::ZERO
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::primitives;

    #[test]
    fn sphere_vertex_normals_point_outward() {
        let m = primitives::icosphere(2);
        for w in [NormalWeight::Mean, NormalWeight::Area, NormalWeight::Angle] {
            let n = vertex_normals(&m, w);
            for (p, n) in m.positions.iter().zip(&n) {
                assert!((n.length() - 1.0).abs() < 1e-5);
                assert!(p.normalize().dot(*n) > 0.99);
            }
        }
    }

    #[test]
    fn double_sided_sheet_cancels_to_zero() {
        let pos = vec![Vec3::ZERO, Vec3::X, Vec3::Z];
        let m = PolyMesh::from_faces("sheet", pos, &[vec![0, 1, 2], vec![0, 2, 1]]);
        assert!(vertex_normals(&m, NormalWeight::Mean)
            .iter()
            .all(|n| *n == Vec3::ZERO));
    }
}
