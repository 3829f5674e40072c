//! The pinhole camera: look-at, vertical field of view.

use glam::Vec3;

use crate::accel::Ray;
use crate::geometry::Bounds;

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
    /// The view that fits the bounding sphere of `bounds` (about the box centre, through
    /// the farthest vertex) in a `fov`-degree frustum with 5 % to spare, seen from
    /// `direction`: a sphere mesh covers about 70 % of a square image.
    pub fn fit(bounds: &Bounds, direction: Vec3, fov_degrees: f32) -> Camera {
        let r = bounds.radius.max(f32::MIN_POSITIVE);
        let distance = Self::fit_distance(r, fov_degrees);
        let c = bounds.centre();
        Camera {
            eye: c + direction.normalize() * distance,
            target: c,
            up: Vec3::Y,
            fov_degrees,
        }
    }

    /// How far from its centre a sphere of radius `r` must be seen to fit a
    /// `fov`-degree frustum with 5 % to spare (the TUI's orbit divides it by its zoom).
    pub fn fit_distance(r: f32, fov_degrees: f32) -> f32 {
        1.05 * r / (fov_degrees * 0.5).to_radians().sin()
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::primitives;

    /// The fraction of pixel-centre rays of a `size x size` image that hit the unit sphere.
    fn unit_sphere_coverage(camera: &Camera, size: u32) -> f64 {
        let gen = camera.rays(size, size);
        let mut hits = 0;
        for y in 0..size {
            for x in 0..size {
                let r = gen.ray(x as f32 + 0.5, y as f32 + 0.5);
                // |o + t d| = 1 has a real root when the ray passes within 1 of the centre.
                let b = r.o.dot(r.d);
                if b * b - (r.o.length_squared() - 1.0) >= 0.0 && b < 0.0 {
                    hits += 1;
                }
            }
        }
        hits as f64 / (size * size) as f64
    }

    #[test]
    fn default_view_is_filled_by_a_sphere() {
        let sphere = primitives::icosphere(3);
        let bounds = Bounds::of_points(&sphere.positions);
        assert!((bounds.radius - 1.0).abs() < 1e-5, "{}", bounds.radius);
        let cam = Camera::fit(&bounds, DEFAULT_VIEW_DIRECTION, DEFAULT_FOV_DEGREES);
        // Disc of angular radius asin(sin(20 deg) / 1.05) in a square of half-angle
        // 20 deg: (tan 19.0 / tan 20)^2 pi / 4 = 0.70.
        let f = unit_sphere_coverage(&cam, 128);
        assert!((0.66..=0.74).contains(&f), "coverage {f}");
        // A cube's bounding sphere is its half diagonal: the corners stay in view.
        let cube = Bounds::of_points(&[Vec3::splat(-1.0), Vec3::ONE]);
        assert!((cube.radius - 3f32.sqrt()).abs() < 1e-6);
    }
}
