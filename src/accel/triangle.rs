//! The watertight ray-triangle test of Woop, Benthin and Wald (JCGT 2013), as pbrt-v4's
//! `IntersectTriangle` computes it: translate to the ray origin, permute so the ray's
//! largest direction component is z, shear the ray onto +z, and evaluate 2D edge
//! functions. A ray through a shared edge or vertex hits at least one of the triangles
//! that share it, because neighbours evaluate the same edge function with the same
//! operands (exactly negated); exact zeros are recomputed in f64.

use glam::{Vec3, Vec3A, Vec3Swizzles};

use super::Ray;
use crate::geometry::gamma;

/// A triangle's corners transposed for SIMD: `x` holds the three corners' x coordinates
/// (lanes 0, 1, 2), and so on.
#[derive(Debug, Clone, Copy)]
pub struct TriSoa {
    pub x: Vec3A,
    pub y: Vec3A,
    pub z: Vec3A,
}

impl TriSoa {
    /// Transpose corners `p`.
    #[inline]
    pub fn new(p: &[Vec3; 3]) -> TriSoa {
        TriSoa {
            x: Vec3A::new(p[0].x, p[1].x, p[2].x),
            y: Vec3A::new(p[0].y, p[1].y, p[2].y),
            z: Vec3A::new(p[0].z, p[1].z, p[2].z),
        }
    }
}

/// Per-ray constants of the test, computed once per ray.
///
/// The permutation and shear are folded into three coefficient rows: the sheared
/// coordinate `x' = q[kx] + sx q[kz]` is computed as `(qx cx0 + qy cx1) + qz cx2` with
/// `cx = e_kx + sx e_kz`. Products with 0 and 1 and sums with 0 are exact, so this is
/// bit-identical to pbrt's permute-then-shear, evaluated for three corners at once.
#[derive(Debug, Clone, Copy)]
pub struct RayPre {
    pub o: Vec3A,
    pub ox: Vec3A,
    pub oy: Vec3A,
    pub oz: Vec3A,
    /// Coefficient rows of x', y' and z' (z' = sz q[kz]).
    pub cx: [Vec3A; 3],
    pub cy: [Vec3A; 3],
    pub cz: [Vec3A; 3],
}

impl RayPre {
    /// Precompute the permutation and shear of `ray`.
    #[inline]
    pub fn new(ray: &Ray) -> RayPre {
        let a = ray.d.abs();
        let kz = if a.x > a.y {
            if a.x > a.z {
                0
            } else {
                2
            }
        } else if a.y > a.z {
            1
        } else {
            2
        };
        let kx = (kz + 1) % 3;
        let ky = (kx + 1) % 3;
        let d = ray.d.to_array();
        let (sx, sy, sz) = (-d[kx] / d[kz], -d[ky] / d[kz], 1.0 / d[kz]);
        let row = |k: usize, v: f32, shear: f32| {
            let mut r = [0.0f32; 3];
            r[k] = v;
            r[kz] += shear;
            r.map(Vec3A::splat)
        };
        RayPre {
            o: Vec3A::from(ray.o),
            ox: Vec3A::splat(ray.o.x),
            oy: Vec3A::splat(ray.o.y),
            oz: Vec3A::splat(ray.o.z),
            cx: row(kx, 1.0, sx),
            cy: row(ky, 1.0, sy),
            cz: row(kz, sz, 0.0),
        }
    }
}

/// True when the triangle has no area in f32 (repeated or collinear corners): pbrt's
/// test, which such a triangle could otherwise pass by rounding in the sheared frame.
#[inline]
pub fn is_degenerate(p: &[Vec3; 3]) -> bool {
    (p[2] - p[0]).cross(p[1] - p[0]) == Vec3::ZERO
}

/// Intersect a precomputed ray with the triangle `p`; returns `(t, barycentrics)` for a hit
/// with `0 < t < t_max`, where `t > 0` is guaranteed conservatively despite rounding.
/// Degenerate triangles are never hit.
#[inline]
pub fn intersect(r: &RayPre, p: &[Vec3; 3], t_max: f32) -> Option<(f32, Vec3)> {
    if is_degenerate(p) {
        return None;
    }
    intersect_soa(r, &TriSoa::new(p), t_max)
}

/// [`intersect`] on a transposed triangle, which must not be degenerate (the BVH and
/// brute force leave degenerate triangles out when they are built).
#[inline]
pub fn intersect_soa(r: &RayPre, p: &TriSoa, t_max: f32) -> Option<(f32, Vec3)> {
    // Translate to the ray origin (lanes: the three corners).
    let (qx, qy, qz) = (p.x - r.ox, p.y - r.oy, p.z - r.oz);
    // Permute and shear so the ray points down +z.
    let x = qx * r.cx[0] + qy * r.cx[1] + qz * r.cx[2];
    let y = qx * r.cy[0] + qy * r.cy[1] + qz * r.cy[2];
    // Edge functions: e_i = x_{i+1} y_{i+2} - y_{i+1} x_{i+2}.
    let e = x.yzx() * y.zxy() - y.yzx() * x.zxy();
    let zero = e.cmpeq(Vec3A::ZERO).bitmask();
    if zero == 0 && e.cmplt(Vec3A::ZERO).bitmask() != 0 && e.cmpgt(Vec3A::ZERO).bitmask() != 0 {
        // Edges of both signs and no zero to reconsider: the common miss, decided early.
        return None;
    }
    let mut e = e.to_array();
    if zero != 0 {
        // Exact zeros may be rounding: decide in f64.
        let (x, y) = (x.to_array().map(f64::from), y.to_array().map(f64::from));
        e[0] = (x[1] * y[2] - y[1] * x[2]) as f32;
        e[1] = (x[2] * y[0] - y[2] * x[0]) as f32;
        e[2] = (x[0] * y[1] - y[0] * x[1]) as f32;
    }
    let [e0, e1, e2] = e;
    if (e0 < 0.0 || e1 < 0.0 || e2 < 0.0) && (e0 > 0.0 || e1 > 0.0 || e2 > 0.0) {
        return None;
    }
    let det = e0 + e1 + e2;
    if det == 0.0 {
        return None;
    }
    // Scaled hit distance, compared against the range before dividing.
    let z = (qx * r.cz[0] + qy * r.cz[1] + qz * r.cz[2]).to_array();
    let t_scaled = e0 * z[0] + e1 * z[1] + e2 * z[2];
    if det < 0.0 && (t_scaled >= 0.0 || t_scaled < t_max * det) {
        return None;
    }
    if det > 0.0 && (t_scaled <= 0.0 || t_scaled > t_max * det) {
        return None;
    }
    let inv_det = 1.0 / det;
    let t = t_scaled * inv_det;
    // Reject hits whose t could be <= 0 once rounding error is accounted for.
    let max_z = Vec3A::from_array(z).abs().max_element();
    let max_x = x.abs().max_element();
    let max_y = y.abs().max_element();
    let delta_z = gamma(3) * max_z;
    let delta_x = gamma(5) * (max_x + max_z);
    let delta_y = gamma(5) * (max_y + max_z);
    let delta_e = 2.0 * (gamma(2) * max_x * max_y + delta_y * max_x + delta_x * max_y);
    let max_e = e0.abs().max(e1.abs()).max(e2.abs());
    let delta_t =
        3.0 * (gamma(3) * max_e * max_z + delta_e * max_z + delta_z * max_e) * inv_det.abs();
    if t <= delta_t {
        return None;
    }
    Some((t, Vec3::new(e0 * inv_det, e1 * inv_det, e2 * inv_det)))
}
