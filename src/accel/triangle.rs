//! The watertight ray-triangle test of Woop, Benthin and Wald (JCGT 2013), as pbrt-v4's
//! `IntersectTriangle` computes it: translate to the ray origin, permute so the ray's
//! largest direction component is z, shear the ray onto +z, and evaluate 2D edge
//! functions. A ray through a shared edge or vertex hits at least one of the triangles
//! that share it, because neighbours evaluate the same edge function with the same
//! operands (exactly negated); exact zeros are recomputed in f64.

use glam::Vec3;

use super::Ray;
use crate::geometry::gamma;

/// Per-ray constants of the test, computed once per ray.
#[derive(Debug, Clone, Copy)]
pub struct RayPre {
    pub o: Vec3,
    /// Axis permutation: z is the largest component of |d|.
    pub kx: usize,
    pub ky: usize,
    pub kz: usize,
    /// Shear: `sx = -dx/dz`, `sy = -dy/dz`, `sz = 1/dz` in permuted coordinates.
    pub sx: f32,
    pub sy: f32,
    pub sz: f32,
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
        RayPre {
            o: ray.o,
            kx,
            ky,
            kz,
            sx: -d[kx] / d[kz],
            sy: -d[ky] / d[kz],
            sz: 1.0 / d[kz],
        }
    }
}

/// Intersect a precomputed ray with the triangle `p`; returns `(t, barycentrics)` for a hit
/// with `0 < t < t_max`, where `t > 0` is guaranteed conservatively despite rounding.
#[inline]
pub fn intersect(r: &RayPre, p: &[Vec3; 3], t_max: f32) -> Option<(f32, Vec3)> {
    // Translate to the ray origin and permute.
    let q = [
        (p[0] - r.o).to_array(),
        (p[1] - r.o).to_array(),
        (p[2] - r.o).to_array(),
    ];
    let (kx, ky, kz) = (r.kx, r.ky, r.kz);
    let z = [q[0][kz], q[1][kz], q[2][kz]];
    // Shear so the ray points down +z.
    let x = [
        q[0][kx] + r.sx * z[0],
        q[1][kx] + r.sx * z[1],
        q[2][kx] + r.sx * z[2],
    ];
    let y = [
        q[0][ky] + r.sy * z[0],
        q[1][ky] + r.sy * z[1],
        q[2][ky] + r.sy * z[2],
    ];
    // Edge functions.
    let mut e0 = x[1] * y[2] - y[1] * x[2];
    let mut e1 = x[2] * y[0] - y[2] * x[0];
    let mut e2 = x[0] * y[1] - y[0] * x[1];
    if e0 == 0.0 || e1 == 0.0 || e2 == 0.0 {
        // Exact zeros may be rounding: decide in f64.
        let (x, y) = (x.map(f64::from), y.map(f64::from));
        e0 = (x[1] * y[2] - y[1] * x[2]) as f32;
        e1 = (x[2] * y[0] - y[2] * x[0]) as f32;
        e2 = (x[0] * y[1] - y[0] * x[1]) as f32;
    }
    if (e0 < 0.0 || e1 < 0.0 || e2 < 0.0) && (e0 > 0.0 || e1 > 0.0 || e2 > 0.0) {
        return None;
    }
    let det = e0 + e1 + e2;
    if det == 0.0 {
        return None;
    }
    // Scaled hit distance, compared against the range before dividing.
    let z = [z[0] * r.sz, z[1] * r.sz, z[2] * r.sz];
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
    let max_z = z[0].abs().max(z[1].abs()).max(z[2].abs());
    let max_x = x[0].abs().max(x[1].abs()).max(x[2].abs());
    let max_y = y[0].abs().max(y[1].abs()).max(y[2].abs());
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
