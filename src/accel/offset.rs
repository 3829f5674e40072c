//! Spawning rays from surfaces without hitting the surface again: the hit point's rounding
//! error is bounded, and the new origin is pushed just past that bound along the geometric
//! normal (pbrt-v4's `OffsetRayOrigin`).

use glam::{Vec3, Vec3A};

use crate::geometry::gamma;

/// The hit point `b.x p0 + b.y p1 + b.z p2` and a bound on its absolute error per axis.
/// Interpolating the vertices is more accurate than `o + t d` far from the origin.
#[inline]
pub fn hit_point(p: &[Vec3; 3], b: Vec3) -> (Vec3, Vec3) {
    let (point, error) = hit_point_a(&[p[0].into(), p[1].into(), p[2].into()], b.into());
    (point.into(), error.into())
}

/// [`hit_point`] of corners in SIMD registers' layout (their fourth lanes anything
/// finite, never read into the first three): the same operations lane by lane, so the
/// same bits, with the corners as a hit reads them (one 16-byte load each).
#[inline(always)]
pub fn hit_point_a(p: &[Vec3A; 3], b: Vec3A) -> (Vec3A, Vec3A) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::tests::uniform;

    #[test]
    fn hit_point_lanes_have_the_scalar_bits() {
        // Random corners and barycentrics against the sums written out in scalar f32.
        let mut next = uniform(0x3c6e_f372_fe94_f82b);
        let mut v = || Vec3::new(next(), next(), next()) * 100.0;
        for _ in 0..10_000 {
            let (p, b) = ([v(), v(), v()], v().abs());
            let (a, c, d) = (p[0] * b.x, p[1] * b.y, p[2] * b.z);
            let want = (a + c + d, (a.abs() + c.abs() + d.abs()) * gamma(7));
            let got = hit_point(&p, b);
            let bits = |(x, y): (Vec3, Vec3)| [x, y].map(|v| v.to_array().map(f32::to_bits));
            assert_eq!(bits(got), bits(want));
            let lanes = [
                Vec3A::from_vec4(p[0].extend(1.0)),
                p[1].into(),
                Vec3A::from_vec4(p[2].extend(-5.0)),
            ];
            let (x, y) = hit_point_a(&lanes, b.into());
            assert_eq!(bits((x.into(), y.into())), bits(want));
        }
    }
}
