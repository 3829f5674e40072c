//! Flat shading ("simple ray tracing" in the paper): one normal per polygon.

use glam::Vec3;

use super::{ShadingField, SurfacePoint, TriMesh};

/// The polygon's own normal everywhere on it. Uses Newell's normal of the whole polygon,
/// so a non-planar quad shades as one face, as the paper's renderer does.
#[derive(Debug, Clone, Copy, Default)]
pub struct FlatField;

impl ShadingField for FlatField {
    #[inline]
    fn shading_normal(&self, mesh: &TriMesh, hit: &SurfacePoint) -> Vec3 {
        mesh.face_normal(hit.tri)
    }
}
