//! The pinhole camera: look-at, vertical field of view.

use glam::Vec3;

use crate::accel::Ray;
use crate::geometry::Aabb;

/// Where the default view looks from, relative to the mesh centre (the bench's view).
pub const DEFAULT_VIEW_DIRECTION: Vec3 = Vec3::new(0.35, 0.45, 1.0);
/// The default vertical field of view, degrees.
pub const DEFAULT_FOV_DEGREES: f32 = 40.0;

/// A pinhole camera in the mesh's local frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    pub eye: Vec3,
    pub target: Vec3,
    pub up: Vec3,
    /// Vertical field of view, degrees.
    pub fov_degrees: f32,
}

impl Camera {
    /// The view that fits `bounds` (its bounding sphere) in a `fov`-degree frustum, seen
    /// from `direction`.
    pub fn fit(bounds: &Aabb, direction: Vec3, fov_degrees: f32) -> Camera {
        let r = bounds.bounding_radius().max(f32::MIN_POSITIVE);
        let half = (fov_degrees * 0.5).to_radians();
        let distance = 1.05 * r / half.sin();
        let c = bounds.centre();
        Camera {
            eye: c + direction.normalize() * distance,
            target: c,
            up: Vec3::Y,
            fov_degrees,
        }
    }

    /// The camera's basis for a `width x height` image.
    pub fn rays(&self, width: u32, height: u32) -> RayGen {
        let forward = (self.target - self.eye).normalize();
        let mut right = forward.cross(self.up);
        if right.length_squared() < 1e-12 {
            // Looking along `up`: any perpendicular will do.
            right = forward.any_orthonormal_vector();
        }
        let right = right.normalize();
        let up = right.cross(forward);
        let tan = (self.fov_degrees * 0.5).to_radians().tan();
        let aspect = width as f32 / height.max(1) as f32;
        RayGen {
            eye: self.eye,
            forward,
            right: right * tan * aspect,
            up: up * tan,
            inv_w: 1.0 / width as f32,
            inv_h: 1.0 / height as f32,
        }
    }
}

/// Generates primary rays through pixel positions.
#[derive(Debug, Clone, Copy)]
pub struct RayGen {
    eye: Vec3,
    forward: Vec3,
    right: Vec3,
    up: Vec3,
    inv_w: f32,
    inv_h: f32,
}

impl RayGen {
    /// The unit-direction ray through image position `(x, y)` in pixels, y down.
    #[inline]
    pub fn ray(&self, x: f32, y: f32) -> Ray {
        let sx = 2.0 * x * self.inv_w - 1.0;
        let sy = 1.0 - 2.0 * y * self.inv_h;
        Ray {
            o: self.eye,
            d: (self.forward + self.right * sx + self.up * sy).normalize(),
        }
    }
}
