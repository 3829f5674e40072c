//! Spawning rays from surfaces without hitting the surface again: the hit point's rounding
//! error is bounded, and the new origin is pushed just past that bound along the geometric
//! normal (pbrt-v4's `OffsetRayOrigin`).

use glam::Vec3;

use crate::geometry::gamma;

/// The hit point `b.x p0 + b.y p1 + b.z p2` and a bound on its absolute error per axis.
/// Interpolating the vertices is more accurate than `o + t d` far from the origin.
#[inline]
pub fn hit_point(p: &[Vec3; 3], b: Vec3) -> (Vec3, Vec3) {
    let (a, c, d) = (p[0] * b.x, p[1] * b.y, p[2] * b.z);
    let point = a + c + d;
    let error = (a.abs() + c.abs() + d.abs()) * gamma(7);
    (point, error)
}

/// A ray origin on the side of the surface `w` points to, outside the error box `error`
/// about `p` measured along the geometric normal `ng`.
#[inline]
pub fn offset_ray_origin(p: Vec3, error: Vec3, ng: Vec3, w: Vec3) -> Vec3 {
    let d = ng.abs().dot(error);
    let mut offset = ng * d;
    if w.dot(ng) < 0.0 {
        offset = -offset;
    }
    let mut po = p + offset;
    // Round away from p so the offset survives the addition.
    for i in 0..3 {
        if offset[i] > 0.0 {
            po[i] = po[i].next_up();
        } else if offset[i] < 0.0 {
            po[i] = po[i].next_down();
        }
    }
    po
}
