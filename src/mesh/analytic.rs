//! The analytic surfaces built-in primitives approximate, in the mesh's local frame.
//!
//! They are the ground truth of the accuracy experiments: the true normal at the closest
//! surface point of a mesh point, and the true hit of a camera ray. Computed in f64 so the
//! reference is far more accurate than anything it judges.

use glam::DVec3;

/// A closed analytic surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Analytic {
    /// Sphere of `radius` about `centre`.
    Sphere { centre: DVec3, radius: f64 },
    /// Torus about the y axis through `centre`: ring radius `major`, tube radius `minor`.
    Torus {
        centre: DVec3,
        major: f64,
        minor: f64,
    },
    /// Axis-aligned ellipsoid with semi-axes `radii` about `centre`.
    Ellipsoid { centre: DVec3, radii: DVec3 },
}

impl Analytic {
    /// This surface translated by `offset` (used when a mesh is recentred).
    pub fn translated(self, offset: DVec3) -> Analytic {
        match self {
            Analytic::Sphere { centre, radius } => Analytic::Sphere {
                centre: centre + offset,
                radius,
            },
            Analytic::Torus {
                centre,
                major,
                minor,
            } => Analytic::Torus {
                centre: centre + offset,
                major,
                minor,
            },
            Analytic::Ellipsoid { centre, radii } => Analytic::Ellipsoid {
                centre: centre + offset,
                radii,
            },
        }
    }

    /// The closest surface point to `p` and the outward unit normal there.
    pub fn closest_point(&self, p: DVec3) -> (DVec3, DVec3) {
        match *self {
            Analytic::Sphere { centre, radius } => {
                let n = (p - centre).try_normalize().unwrap_or(DVec3::Y);
                (centre + n * radius, n)
            }
            Analytic::Torus {
                centre,
                major,
                minor,
            } => {
                let q = p - centre;
                let radial = DVec3::new(q.x, 0.0, q.z)
                    .try_normalize()
                    .unwrap_or(DVec3::X);
                let ring = radial * major;
                let n = (q - ring).try_normalize().unwrap_or(radial);
                (centre + ring + n * minor, n)
            }
            Analytic::Ellipsoid { centre, radii } => {
                let (x, n) = ellipsoid_closest(p - centre, radii);
                (centre + x, n)
            }
        }
    }

    /// The first hit of the ray `o + t d` with `t > t_min`: distance and outward normal.
    pub fn intersect(&self, o: DVec3, d: DVec3, t_min: f64) -> Option<(f64, DVec3)> {
        match *self {
            Analytic::Sphere { centre, radius } => {
                let t = ray_unit_sphere((o - centre) / radius, d / radius, t_min)?;
                Some((t, ((o + d * t) - centre).normalize()))
            }
            Analytic::Ellipsoid { centre, radii } => {
                let t = ray_unit_sphere((o - centre) / radii, d / radii, t_min)?;
                let x = o + d * t - centre;
                Some((t, (x / (radii * radii)).normalize()))
            }
            Analytic::Torus {
                centre,
                major,
                minor,
            } => {
                let t = ray_torus(o - centre, d, major, minor, t_min)?;
                let x = o + d * t;
                Some((t, self.closest_point(x).1))
            }
        }
    }
}

/// Smallest root `t > t_min` of `|o + t d| = 1`, by the numerically stable quadratic
/// formula.
fn ray_unit_sphere(o: DVec3, d: DVec3, t_min: f64) -> Option<f64> {
    let a = d.length_squared();
    let b = o.dot(d);
    let c = o.length_squared() - 1.0;
    // Discriminant as |o|^2 - |o.d|^2/|d|^2 form (pbrt-v4), stable for distant origins.
    let f = o - d * (b / a);
    let disc = a * (1.0 - f.length_squared());
    if disc < 0.0 {
        return None;
    }
    let q = -(b + b.signum() * disc.sqrt());
    let (mut t0, mut t1) = (q / a, c / q);
    if t0 > t1 {
        std::mem::swap(&mut t0, &mut t1);
    }
    [t0, t1].into_iter().find(|&t| t > t_min && t.is_finite())
}

/// First hit of a ray with a torus about the y axis, by sphere tracing its exact signed
/// distance and polishing with bisection. Robust at grazing angles, where quartic solvers
/// lose digits.
fn ray_torus(o: DVec3, d: DVec3, major: f64, minor: f64, t_min: f64) -> Option<f64> {
    let len = d.length();
    let dir = d / len;
    let sdf = |p: DVec3| DVec3::new(p.x.hypot(p.z) - major, p.y, 0.0).length() - minor;
    // Start where the ray enters the bounding sphere of the torus.
    let bound = major + minor;
    let b = o.dot(dir);
    let c = o.length_squared() - bound * bound;
    let disc = b * b - c;
    if disc < 0.0 {
        return None;
    }
    let (enter, exit) = (-b - disc.sqrt(), -b + disc.sqrt());
    let mut t = enter.max(t_min * len);
    let eps = 1e-12 * bound.max(1.0);
    let start_inside = sdf(o + dir * t) < 0.0;
    let sign = if start_inside { -1.0 } else { 1.0 };
    for _ in 0..4096 {
        if t > exit {
            return None;
        }
        let dist = sign * sdf(o + dir * t);
        if dist < eps {
            // Bisect over the last step to pin the root.
            let (mut lo, mut hi) = ((t - 2.0 * eps.max(dist.abs())).max(t_min * len), t + eps);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if sign * sdf(o + dir * mid) > 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let t_hit = 0.5 * (lo + hi) / len;
            return (t_hit > t_min).then_some(t_hit);
        }
        t += dist.max(eps);
    }
    None
}

/// Closest point on the ellipsoid `sum (x_i / r_i)^2 = 1` to `p` and the unit normal there,
/// by Eberly's method: bisection on the Lagrange multiplier in f64.
fn ellipsoid_closest(p: DVec3, r: DVec3) -> (DVec3, DVec3) {
    // Work in the positive octant; signs are restored at the end.
    let s = DVec3::new(p.x.signum(), p.y.signum(), p.z.signum());
    let y = p.abs();
    let r2 = r * r;
    // f(t) = sum (r_i y_i / (t + r_i^2))^2 - 1 is decreasing for t > -min r_i^2.
    let f = |t: f64| {
        let q = r * y / (DVec3::splat(t) + r2);
        q.length_squared() - 1.0
    };
    let mut lo = -r2.min_element() + 1e-300;
    let mut hi = (r * y).length() + 1.0;
    while f(hi) > 0.0 {
        hi *= 2.0;
    }
    if f(lo) < 0.0 {
        lo = -r2.min_element();
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if f(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let t = 0.5 * (lo + hi);
    let mut x = r2 * y / (DVec3::splat(t) + r2);
    if !x.is_finite() || y.length_squared() == 0.0 {
        // The centre: the closest point is at the end of the shortest axis.
        let axis = if r.x <= r.y && r.x <= r.z {
            DVec3::X * r.x
        } else if r.y <= r.z {
            DVec3::Y * r.y
        } else {
            DVec3::Z * r.z
        };
        x = axis;
    }
    let s = DVec3::new(
        if s.x == 0.0 { 1.0 } else { s.x },
        if s.y == 0.0 { 1.0 } else { s.y },
        if s.z == 0.0 { 1.0 } else { s.z },
    );
    let x = x * s;
    (x, (x / r2).normalize())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torus_hit_matches_the_surface() {
        let t = Analytic::Torus {
            centre: DVec3::ZERO,
            major: 1.0,
            minor: 0.3,
        };
        let (d, n) = t
            .intersect(DVec3::new(0.0, 0.0, 5.0), DVec3::new(0.0, 0.0, -1.0), 0.0)
            .unwrap();
        assert!((d - 3.7).abs() < 1e-9, "{d}");
        assert!((n - DVec3::Z).length() < 1e-9);
        // A ray down the hole misses.
        assert!(t
            .intersect(DVec3::new(0.0, 5.0, 0.0), DVec3::new(0.0, -1.0, 0.0), 0.0)
            .is_none());
    }

    #[test]
    fn ellipsoid_closest_point_is_on_the_surface() {
        let r = DVec3::new(1.0, 0.5, 0.75);
        for p in [
            DVec3::new(2.0, 0.3, -0.1),
            DVec3::new(0.1, 0.1, 0.1),
            DVec3::new(0.0, 0.0, 0.0),
        ] {
            let (x, n) = ellipsoid_closest(p, r);
            let v = (x / r).length_squared();
            assert!((v - 1.0).abs() < 1e-9, "{p} -> {x}: {v}");
            assert!((n.length() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn sphere_hit_from_far_away_is_precise() {
        let s = Analytic::Sphere {
            centre: DVec3::ZERO,
            radius: 1.0,
        };
        let (t, _) = s
            .intersect(DVec3::new(0.0, 0.0, 1e7), DVec3::new(0.0, 0.0, -1.0), 0.0)
            .unwrap();
        assert!((t - (1e7 - 1.0)).abs() < 1e-6);
    }
}
