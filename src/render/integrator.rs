//! The Whitted integrator: the paper's equations 1-4 with hard shadows and mirror
//! reflection. It is generic over the surface and over the effect set (const parameters),
//! so a scene without shadows, highlights or mirrors compiles to a loop without them.

use glam::Vec3;

use super::scene::{Material, Scene};
use super::surface::{Surface, SurfaceHit};
use crate::accel::offset::offset_ray_origin;
use crate::accel::{Counters, Ray};

/// Polygon id reported for hits on the ground plane.
pub const GROUND_FACE: u32 = u32::MAX - 1;
/// Polygon id reported where a ray hits nothing.
pub const NO_FACE: u32 = u32::MAX;

/// Shadow rays stop this fraction short of the light (pbrt's `ShadowEpsilon`).
const SHADOW_EPSILON: f32 = 1e-4;

/// Per-thread ray counts.
#[derive(Debug, Clone, Copy, Default)]
pub struct RayCounts {
    pub primary: u64,
    pub shadow: u64,
    pub reflection: u64,
    pub accel: Counters,
}

/// Traces rays through one scene.
pub struct Integrator<'a, S> {
    pub surface: &'a S,
    pub scene: &'a Scene,
    pub shadow_terminator: bool,
}

impl<S: Surface> Integrator<'_, S> {
    /// The closest hit of the mesh or the ground plane, with its material.
    #[inline]
    pub fn closest(&self, ray: &Ray, n: &mut RayCounts) -> Option<(SurfaceHit, Material)> {
        let hit = self.surface.intersect(ray, f32::INFINITY, &mut n.accel);
        if let Some(g) = &self.scene.ground {
            let t = (g.height - ray.o.y) / ray.d.y;
            if t > 0.0 && t.is_finite() && hit.is_none_or(|h| t < h.t) {
                let mut p = ray.o + ray.d * t;
                p.y = g.height;
                let ground = SurfaceHit {
                    t,
                    p,
                    p_error: p.abs() * crate::geometry::gamma(3),
                    ng: Vec3::Y,
                    ns: Vec3::Y,
                    tri: 0,
                    b: Vec3::ZERO,
                    face: GROUND_FACE,
                    material: 0,
                };
                return Some((ground, g.material));
            }
        }
        hit.map(|h| {
            let m = self.scene.materials[(h.material as usize).min(self.scene.materials.len() - 1)];
            (h, m)
        })
    }

    /// The colour seen along `ray` and the polygon it hits first: equations 1-4, shadows if `SHADOWS`, the highlight if
    /// `SPECULAR`, mirror rays if `REFLECT`.
    pub fn trace<const SHADOWS: bool, const SPECULAR: bool, const REFLECT: bool>(
        &self,
        ray: &Ray,
        depth: u32,
        n: &mut RayCounts,
    ) -> (Vec3, u32) {
        match self.closest(ray, n) {
            Some((hit, m)) => (
                self.shade::<SHADOWS, SPECULAR, REFLECT>(ray, &hit, &m, depth, n),
                hit.face,
            ),
            None => (self.scene.background, NO_FACE),
        }
    }

    /// The colour of `hit`, the closest hit along `ray`, with material `m`: what
    /// [`Integrator::trace`] returns after its intersection, for passes that keep the hit.
    pub fn shade<const SHADOWS: bool, const SPECULAR: bool, const REFLECT: bool>(
        &self,
        ray: &Ray,
        hit: &SurfaceHit,
        m: &Material,
        depth: u32,
        n: &mut RayCounts,
    ) -> Vec3 {
        if m.unlit {
            return m.kd;
        }
        let v = -ray.d;
        // Face both normals to the viewer: open and inconsistently wound meshes show their
        // back sides lit like their front sides.
        let ng = if hit.ng.dot(v) < 0.0 { -hit.ng } else { hit.ng };
        let ns = if hit.ns.dot(ng) < 0.0 {
            -hit.ns
        } else {
            hit.ns
        };
        // Equation 1: ambient.
        let mut colour = self.scene.ambient * m.ka;
        // Where shadow rays start, computed at the first light that needs a shadow ray.
        let mut shadow_from = None;
        for light in &self.scene.lights {
            let to_light = light.position - hit.p;
            let d = to_light.length();
            let l = to_light / d;
            let n_dot_l = ns.dot(l);
            if n_dot_l <= 0.0 || !n_dot_l.is_finite() {
                continue;
            }
            if SHADOWS && light.casts_shadows {
                let shadow_from = *shadow_from.get_or_insert_with(|| {
                    if self.shadow_terminator && hit.face != GROUND_FACE {
                        self.surface.shadow_point(hit)
                    } else {
                        hit.p
                    }
                });
                let o =
                    offset_ray_origin(shadow_from, hit.p_error, ng, light.position - shadow_from);
                let to = light.position - o;
                let dist = to.length();
                n.shadow += 1;
                let shadow = Ray { o, d: to / dist };
                if self
                    .surface
                    .occluded(&shadow, dist * (1.0 - SHADOW_EPSILON), &mut n.accel)
                {
                    continue;
                }
            }
            let radiance = light.radiance * self.scene.falloff.factor(d);
            // Equation 2: Lambert.
            colour += radiance * m.kd * n_dot_l;
            // Equation 3: Phong highlight, R = -S + 2 (S.N) N.
            if SPECULAR && m.has_specular() {
                let r = -l + 2.0 * n_dot_l * ns;
                let r_dot_v = r.dot(v).max(0.0);
                colour += radiance * m.ks * r_dot_v.powf(m.n);
            }
        }
        // Equation 4: the mirror ray.
        if REFLECT && m.reflectivity > 0.0 && depth < self.scene.max_depth {
            let d = (ray.d - 2.0 * ray.d.dot(ns) * ns).normalize();
            let o = offset_ray_origin(hit.p, hit.p_error, ng, d);
            n.reflection += 1;
            let (seen, _) = self.trace::<SHADOWS, SPECULAR, REFLECT>(&Ray { o, d }, depth + 1, n);
            colour += m.reflectivity * seen;
        }
        colour
    }
}
