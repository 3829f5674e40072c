//! The Whitted integrator: the paper's equations 1-4 with hard shadows and mirror
//! reflection. It is generic over the surface and over the effect set (const parameters),
//! so a scene without shadows, highlights or mirrors compiles to a loop without them.

use glam::Vec3;

use super::scene::{Light, Material, Scene, MAX_DEPTH};
use super::surface::{faced, Surface, SurfaceHit};
use crate::accel::offset::offset_ray_origin;
use crate::accel::packet::PACKET_RAYS;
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
    /// Shadow rays start at the surface's terminator points (Hanika's fix): the fix is on
    /// and the scene traces shadow rays, so its hits carry those points.
    pub shadow_terminator: bool,
}

impl<S: Surface> Integrator<'_, S> {
    /// The closest hit of the mesh or the ground plane, with its material; the
    /// terminator point made with it if `SHADOWS` (its shadow rays will need it).
    #[inline]
    pub fn closest<const SHADOWS: bool>(
        &self,
        ray: &Ray,
        n: &mut RayCounts,
    ) -> Option<(SurfaceHit, Material)> {
        let terminator = SHADOWS && self.shadow_terminator;
        let hit = self
            .surface
            .intersect(ray, f32::INFINITY, terminator, &mut n.accel);
        self.with_ground(ray, hit)
    }

    /// [`Integrator::closest`] of each of `rays` (at most
    /// [`crate::accel::packet::PACKET_RAYS`], a tile of primary rays) into `hits`, the
    /// surface traced as one packet where it can.
    pub fn closest_packet(
        &self,
        rays: &[Ray],
        hits: &mut [Option<(SurfaceHit, Material)>],
        n: &mut RayCounts,
    ) {
        let mut found = [None; crate::accel::packet::PACKET_RAYS];
        let found = &mut found[..rays.len()];
        self.surface.intersect_packet(
            rays,
            f32::INFINITY,
            self.shadow_terminator,
            found,
            &mut n.accel,
        );
        for ((ray, hit), h) in rays.iter().zip(hits).zip(found) {
            *hit = self.with_ground(ray, *h);
        }
    }

    /// The closest of the surface's hit `hit` along `ray` and the ground plane, with its
    /// material.
    #[inline]
    fn with_ground(&self, ray: &Ray, hit: Option<SurfaceHit>) -> Option<(SurfaceHit, Material)> {
        if let Some(g) = &self.scene.ground {
            let t = (g.height - ray.o.y) / ray.d.y;
            if t > 0.0 && t.is_finite() && hit.is_none_or(|h| t < h.t) {
                let mut p = ray.o + ray.d * t;
                p.y = g.height;
                let ground = SurfaceHit {
                    t,
                    p,
                    p_error: p.abs() * crate::geometry::gamma(3),
                    ng: faced(Vec3::Y, ray),
                    ns: Vec3::Y,
                    tri: 0,
                    b: Vec3::ZERO,
                    face: GROUND_FACE,
                    material: 0,
                    shadow_from: p,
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
        let hit = self.closest::<SHADOWS>(ray, n);
        self.trace_hit::<SHADOWS, SPECULAR, REFLECT>(ray, hit, depth, n)
    }

    /// [`Integrator::trace`] from `hit`, the closest hit along `ray` (as
    /// [`Integrator::closest`] finds it).
    #[inline]
    pub fn trace_hit<const SHADOWS: bool, const SPECULAR: bool, const REFLECT: bool>(
        &self,
        ray: &Ray,
        hit: Option<(SurfaceHit, Material)>,
        depth: u32,
        n: &mut RayCounts,
    ) -> (Vec3, u32) {
        match hit {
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
        let f = Facing::of(ray, hit);
        // Equation 1: ambient.
        let mut colour = self.scene.ambient * m.ka;
        for light in &self.scene.lights {
            let Some(to) = Towards::light(hit, &f, light) else {
                continue;
            };
            if SHADOWS && light.casts_shadows {
                let (shadow, t_max) = self.shadow_ray(hit, &f, light);
                n.shadow += 1;
                let occluded = match on_surface(hit) {
                    Some(from) => self
                        .surface
                        .occluded_from(from, &shadow, t_max, &mut n.accel),
                    None => self.surface.occluded(&shadow, t_max, &mut n.accel),
                };
                if occluded {
                    continue;
                }
            }
            self.add_direct::<SPECULAR>(&mut colour, m, &f, light, &to);
        }
        if REFLECT {
            self.add_reflection::<SHADOWS, SPECULAR, REFLECT>(
                &mut colour,
                ray,
                hit,
                m,
                &f,
                depth,
                n,
            );
        }
        colour
    }

    /// [`Integrator::trace_hit`] at depth 0 of each of `rays` (at most [`PACKET_RAYS`], a
    /// tile of primary rays) and its closest hit `hits[i]`, into `out`: the same colours
    /// and polygons bit for bit, with the shadow rays of the tile toward each light traced
    /// as one packet.
    pub fn shade_packet<const SHADOWS: bool, const SPECULAR: bool, const REFLECT: bool>(
        &self,
        rays: &[Ray],
        hits: &[Option<(SurfaceHit, Material)>],
        out: &mut [(Vec3, u32)],
        n: &mut RayCounts,
    ) {
        assert!(rays.len() <= PACKET_RAYS && hits.len() == rays.len() && out.len() == rays.len());
        // The lit pixels' facing; the others are final at once.
        let mut facing = [None; PACKET_RAYS];
        for ((ray, hit), (o, f)) in rays.iter().zip(hits).zip(out.iter_mut().zip(&mut facing)) {
            *o = match hit {
                None => (self.scene.background, NO_FACE),
                Some((h, m)) if m.unlit => (m.kd, h.face),
                Some((h, m)) => {
                    *f = Some(Facing::of(ray, h));
                    // Equation 1: ambient.
                    (self.scene.ambient * m.ka, h.face)
                }
            };
        }
        for light in &self.scene.lights {
            let mut to = [None; PACKET_RAYS];
            // The shadow rays toward this light, and the pixel of each.
            let mut batch = ShadowBatch::default();
            for (i, (hit, f)) in hits.iter().zip(&facing).enumerate() {
                let (Some((h, _)), Some(f)) = (hit, f) else {
                    continue;
                };
                to[i] = Towards::light(h, f, light);
                if SHADOWS && light.casts_shadows && to[i].is_some() {
                    let (ray, t_max) = self.shadow_ray(h, f, light);
                    batch.push(i, on_surface(h), ray, t_max);
                }
            }
            let blocked = batch.trace(self.surface, n);
            for (i, ((to, hit), (o, f))) in to
                .iter()
                .zip(hits)
                .zip(out.iter_mut().zip(&facing))
                .enumerate()
            {
                if let (Some(to), Some((_, m)), Some(f)) = (to, hit, f) {
                    if blocked & (1 << i) == 0 {
                        self.add_direct::<SPECULAR>(&mut o.0, m, f, light, to);
                    }
                }
            }
        }
        if REFLECT {
            for ((ray, hit), (o, f)) in rays.iter().zip(hits).zip(out.iter_mut().zip(&facing)) {
                if let (Some((h, m)), Some(f)) = (hit, f) {
                    self.add_reflection::<SHADOWS, SPECULAR, REFLECT>(&mut o.0, ray, h, m, f, 0, n);
                }
            }
        }
    }

    /// The shadow ray from `hit` toward `light` and its `t_max`.
    #[inline(always)]
    fn shadow_ray(&self, hit: &SurfaceHit, f: &Facing, light: &Light) -> (Ray, f32) {
        let shadow_from = hit.shadow_from;
        let o = offset_ray_origin(shadow_from, hit.p_error, f.ng, light.position - shadow_from);
        let to = light.position - o;
        let dist = to.length();
        let shadow = Ray { o, d: to / dist };
        (shadow, dist * (1.0 - SHADOW_EPSILON))
    }

    /// Equations 2 and 3: `light`'s Lambert term and Phong highlight at a hit it reaches.
    #[inline]
    fn add_direct<const SPECULAR: bool>(
        &self,
        colour: &mut Vec3,
        m: &Material,
        f: &Facing,
        light: &Light,
        to: &Towards,
    ) {
        let radiance = light.radiance * self.scene.falloff.factor(to.d);
        // Equation 2: Lambert.
        *colour += radiance * m.kd * to.n_dot_l;
        // Equation 3: Phong highlight, R = -S + 2 (S.N) N.
        if SPECULAR && m.has_specular() {
            let r = -to.l + 2.0 * to.n_dot_l * f.ns;
            let r_dot_v = r.dot(f.v).max(0.0);
            *colour += radiance * m.ks * r_dot_v.powf(m.n);
        }
    }

    /// Equation 4: the mirror ray's colour, weighted by the reflectivity.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn add_reflection<const SHADOWS: bool, const SPECULAR: bool, const REFLECT: bool>(
        &self,
        colour: &mut Vec3,
        ray: &Ray,
        hit: &SurfaceHit,
        m: &Material,
        f: &Facing,
        depth: u32,
        n: &mut RayCounts,
    ) {
        // The depth is capped here too: a scene built in code skips the file's check, and
        // each bounce is a stack frame.
        if m.reflectivity > 0.0 && depth < self.scene.max_depth.min(MAX_DEPTH) {
            let d = (ray.d - 2.0 * ray.d.dot(f.ns) * f.ns).normalize();
            let mirror = Ray {
                o: offset_ray_origin(hit.p, hit.p_error, f.ng, d),
                d,
            };
            n.reflection += 1;
            let terminator = SHADOWS && self.shadow_terminator;
            let found = match on_surface(hit) {
                Some(from) => self.surface.intersect_from(
                    from,
                    &mirror,
                    f32::INFINITY,
                    terminator,
                    &mut n.accel,
                ),
                None => self
                    .surface
                    .intersect(&mirror, f32::INFINITY, terminator, &mut n.accel),
            };
            let seen_hit = self.with_ground(&mirror, found);
            let (seen, _) =
                self.trace_hit::<SHADOWS, SPECULAR, REFLECT>(&mirror, seen_hit, depth + 1, n);
            *colour += m.reflectivity * seen;
        }
    }
}

/// The hit as the surface's own, for the rays it spawns (the ground is not).
#[inline]
fn on_surface(hit: &SurfaceHit) -> Option<&SurfaceHit> {
    (hit.face != GROUND_FACE).then_some(hit)
}

/// A hit's view direction and normals faced to the viewer: open and inconsistently wound
/// meshes show their back sides lit like their front sides.
#[derive(Debug, Clone, Copy)]
pub(super) struct Facing {
    v: Vec3,
    pub(super) ng: Vec3,
    pub(super) ns: Vec3,
}

impl Facing {
    #[inline]
    pub(super) fn of(ray: &Ray, hit: &SurfaceHit) -> Facing {
        let v = -ray.d;
        // Faced to `ray` with the hit already (`SurfaceHit::ng`).
        let ng = hit.ng;
        let ns = if hit.ns.dot(ng) < 0.0 {
            -hit.ns
        } else {
            hit.ns
        };
        Facing { v, ng, ns }
    }
}

/// A light as a hit sees it, where the light is in front of the shading normal: its
/// distance `d`, unit direction `l` and `n_dot_l`.
#[derive(Debug, Clone, Copy)]
struct Towards {
    d: f32,
    l: Vec3,
    n_dot_l: f32,
}

impl Towards {
    /// `None` where `light` is behind (or at a grazing or undefined angle to) the shading
    /// normal: it adds nothing, and no shadow ray is needed.
    #[inline]
    fn light(hit: &SurfaceHit, f: &Facing, light: &Light) -> Option<Towards> {
        let to_light = light.position - hit.p;
        let d = to_light.length();
        let l = to_light / d;
        let n_dot_l = f.ns.dot(l);
        (n_dot_l > 0.0 && n_dot_l.is_finite()).then_some(Towards { d, l, n_dot_l })
    }
}

/// The shadow rays of a tile toward one light, each with the pixel it lights.
#[derive(Default)]
struct ShadowBatch<'h> {
    pixel: [u8; PACKET_RAYS],
    from: [Option<&'h SurfaceHit>; PACKET_RAYS],
    rays: [Ray; PACKET_RAYS],
    t_max: [f32; PACKET_RAYS],
    len: usize,
}

impl<'h> ShadowBatch<'h> {
    #[inline]
    fn push(&mut self, pixel: usize, from: Option<&'h SurfaceHit>, ray: Ray, t_max: f32) {
        let k = self.len;
        (self.pixel[k], self.from[k], self.rays[k], self.t_max[k]) =
            (pixel as u8, from, ray, t_max);
        self.len += 1;
    }

    /// Trace the batch as one packet: the mask of the pixels whose light is blocked.
    #[inline]
    fn trace(&self, surface: &impl Surface, n: &mut RayCounts) -> u32 {
        let k = self.len;
        if k == 0 {
            return 0;
        }
        n.shadow += k as u64;
        let mut occluded = [false; PACKET_RAYS];
        surface.occluded_packet(
            &self.from[..k],
            &self.rays[..k],
            &self.t_max[..k],
            &mut occluded[..k],
            &mut n.accel,
        );
        (0..k)
            .filter(|&j| occluded[j])
            .fold(0, |mask, j| mask | 1 << self.pixel[j])
    }
}

#[cfg(test)]
mod tests {
    use glam::DVec3;

    use super::*;
    use crate::accel::Counters;
    use crate::flow::{self, RunConfig};
    use crate::geometry::Bounds;
    use crate::mesh::{self, PolyMesh};
    use crate::method::Method;
    use crate::render::scene::{Falloff, SceneFile};
    use crate::render::{Frame, Pass};
    use crate::smoothing::phong::PhongField;
    use crate::smoothing::{ShadingField, SurfacePoint, TriMesh};

    /// Mirror planes `z = 0` (facing +z) and, with `two`, `z = 2` (facing -z): a ray
    /// between them bounces until the depth limit.
    struct Mirrors {
        two: bool,
    }

    impl Surface for Mirrors {
        fn intersect(
            &self,
            ray: &Ray,
            t_max: f32,
            _: bool,
            _: &mut Counters,
        ) -> Option<SurfaceHit> {
            let planes: &[(f32, f32)] = if self.two {
                &[(0.0, 1.0), (2.0, -1.0)]
            } else {
                &[(0.0, 1.0)]
            };
            planes
                .iter()
                .map(|&(z, nz)| ((z - ray.o.z) / ray.d.z, nz))
                .filter(|&(t, _)| t > 1e-4 && t < t_max)
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .map(|(t, nz)| SurfaceHit {
                    t,
                    p: ray.o + ray.d * t,
                    shadow_from: ray.o + ray.d * t,
                    p_error: Vec3::splat(1e-6),
                    ng: faced(Vec3::new(0.0, 0.0, nz), ray),
                    ns: Vec3::new(0.0, 0.0, nz),
                    tri: 0,
                    b: Vec3::ZERO,
                    face: 0,
                    material: 0,
                })
        }
        fn occluded(&self, ray: &Ray, t_max: f32, c: &mut Counters) -> bool {
            self.intersect(ray, t_max, false, c).is_some()
        }
    }

    fn scene(text: &str) -> Scene {
        let b = Bounds::of_points(&[Vec3::splat(-1.0), Vec3::ONE]);
        SceneFile::parse(text)
            .unwrap()
            .resolve(&b, DVec3::ZERO, &[])
            .unwrap()
    }

    fn trace(surface: &impl Surface, scene: &Scene, ray: Ray) -> (Vec3, RayCounts) {
        let it = Integrator {
            surface,
            scene,
            shadow_terminator: true,
        };
        let mut n = RayCounts::default();
        let (c, _) = it.trace::<true, true, true>(&ray, 0, &mut n);
        (c, n)
    }

    /// Equation 2 with each falloff, by hand: a light at distance 5 from the hit, at
    /// `cos = 0.8` to the normal, radiance 2, `kd = 0.5` white, ambient `0.1 * 0.2`.
    #[test]
    fn falloff_modes_match_the_equation_by_hand() {
        let ray = Ray {
            o: Vec3::new(0.0, 0.0, 5.0),
            d: Vec3::NEG_Z,
        };
        for (mode, factor) in [
            ("linear", 1.0 / 5.0),
            ("none", 1.0),
            ("inverse-square", 1.0 / 25.0),
        ] {
            let s = scene(&format!(
                "falloff = \"{mode}\"\nambient = [0.2, 0.2, 0.2]\n\
                 [material]\ncolor = [1.0, 1.0, 1.0]\nka = 0.1\nkd = 0.5\nks = 0\n\
                 [[lights]]\nposition = [3.0, 0.0, 4.0]\nintensity = 2.0\n"
            ));
            let (c, n) = trace(&Mirrors { two: false }, &s, ray);
            let want = 0.1 * 0.2 + 2.0 * 0.5 * 0.8 * factor;
            assert!(
                (c - Vec3::splat(want)).abs().max_element() < 1e-6,
                "{mode}: {c} vs {want}"
            );
            assert_eq!(n.shadow, 1, "{mode}");
        }
        assert_eq!(Falloff::InverseSquare.factor(4.0), 1.0 / 16.0);
    }

    /// Between two mirrors with ambient light only, the ray sees `ia ka` at every bounce,
    /// weighted by `r^k`, for bounces `0..=max_depth`.
    #[test]
    fn reflection_depth_matches_the_sum_by_hand() {
        let ray = Ray {
            o: Vec3::new(0.0, 0.0, 1.0),
            d: Vec3::new(0.6, 0.0, -0.8),
        };
        for depth in [0u32, 1, 2, 5] {
            let s = scene(&format!(
                "max_depth = {depth}\nambient = [1.0, 1.0, 1.0]\nlights = []\n\
                 [material]\ncolor = [1.0, 1.0, 1.0]\nka = 0.25\nkd = 0\nks = 0\n\
                 reflectivity = 0.5\n"
            ));
            let (c, n) = trace(&Mirrors { two: true }, &s, ray);
            let want: f32 = (0..=depth).map(|k| 0.25 * 0.5f32.powi(k as i32)).sum();
            assert!((c.x - want).abs() < 1e-6, "depth {depth}: {c} vs {want}");
            assert_eq!(n.reflection, depth as u64);
        }
    }

    /// A scene file cannot ask for a recursion deeper than the cap, and a scene built in
    /// code that does is traced to the cap: neither overflows the stack.
    #[test]
    fn reflection_depth_is_bounded() {
        let e = SceneFile::parse("max_depth = 100000\n[material]\nreflectivity = 1.0")
            .unwrap_err()
            .0;
        assert!(e.contains("max_depth") && e.contains("64"), "{e}");
        let mut s = scene("lights = []\n[material]\nreflectivity = 1.0\n");
        s.max_depth = 100_000;
        let (c, n) = trace(
            &Mirrors { two: true },
            &s,
            Ray {
                o: Vec3::new(0.0, 0.0, 1.0),
                d: Vec3::NEG_Z,
            },
        );
        assert_eq!(n.reflection, MAX_DEPTH as u64);
        assert!(c.is_finite());
    }

    /// The upper half of `icosphere:1`: an open cap, wound outward.
    fn open_cap() -> PolyMesh {
        let sphere = mesh::load("builtin:icosphere:1").unwrap();
        let faces: Vec<Vec<u32>> = sphere
            .faces()
            .filter(|f| {
                f.iter()
                    .map(|&i| sphere.positions[i as usize].y)
                    .sum::<f32>()
                    > 0.0
            })
            .map(|f| f.to_vec())
            .collect();
        PolyMesh::from_faces("cap", sphere.positions.clone(), &faces)
    }

    fn render(m: &PolyMesh, method: Method, scene: &str) -> Frame {
        let cfg = RunConfig {
            method: Some(method),
            scene: SceneFile::parse(scene).unwrap(),
            size: Some((48, 48)),
            threads: 1,
            pass: Pass::Shaded,
            ..Default::default()
        };
        flow::run(m, &cfg, None, None).unwrap().frame
    }

    fn differing(a: &Frame, b: &Frame) -> usize {
        a.rgb.iter().zip(&b.rgb).filter(|(x, y)| x != y).count()
    }

    /// Seen and lit from inside, nothing can shadow the cap (the segment from an inner
    /// light to the sphere stays inside it): shadows must change no pixel. The terminator
    /// point from the normals as wound lies outside the cap, behind it from the viewer.
    #[test]
    fn back_facing_hits_do_not_shadow_themselves() {
        let m = open_cap();
        let view = "[camera]\neye = [0.0, -0.3, 0.0]\ntarget = [0.0, 1.0, 0.1]\nfov = 120\n\
                    [[lights]]\nposition = [0.2, -0.1, 0.1]\n";
        let on = render(&m, Method::Phong(Default::default()), view);
        let off = render(
            &m,
            Method::Phong(Default::default()),
            &format!("[effects]\nshadows = false\n{view}"),
        );
        let object = on.face.iter().filter(|&&f| f != NO_FACE).count();
        assert!(object > 1000, "{object} object pixels");
        assert_eq!(differing(&on, &off), 0);
    }

    fn phong_of(name: &str) -> (TriMesh, PhongField) {
        let m = mesh::load(name).unwrap();
        (
            TriMesh::from_poly(&m),
            PhongField::new(&m, Default::default()),
        )
    }

    /// At a corner the terminator point is the corner. Inside a curved triangle it lies
    /// above the flat triangle and moves towards (or past) every corner's tangent plane.
    /// It need not clear all three planes: Hanika's point blends the three projections
    /// barycentrically, and at the centroids of `icosphere:1` it stays about 0.002 below
    /// each plane, which this test also pins down.
    #[test]
    fn terminator_point_is_the_corner_at_corners_and_moves_towards_every_tangent_plane() {
        let (tm, field) = phong_of("builtin:icosphere:1");
        let (mut lifted, mut below_a_plane) = (0, 0);
        for tri in 0..tm.tris.len() as u32 {
            let c = tm.corners(tri);
            let normals = field.corner_normals(&tm, tri);
            for k in 0..3 {
                let mut b = Vec3::ZERO;
                b[k] = 1.0;
                let hit = SurfacePoint { tri, b, p: c[k] };
                assert_eq!(field.shadow_point(&tm, &hit, false), c[k]);
            }
            for b in [
                Vec3::splat(1.0 / 3.0),
                Vec3::new(0.6, 0.3, 0.1),
                Vec3::new(0.1, 0.1, 0.8),
                Vec3::new(0.5, 0.5, 0.0),
            ] {
                let p = c[0] * b.x + c[1] * b.y + c[2] * b.z;
                let q = field.shadow_point(&tm, &SurfacePoint { tri, b, p }, false);
                for k in 0..3 {
                    let (before, after) = ((p - c[k]).dot(normals[k]), (q - c[k]).dot(normals[k]));
                    assert!(
                        after > before,
                        "tri {tri} b {b}: plane {k} {before} -> {after}"
                    );
                    below_a_plane += usize::from(after < -1e-4);
                }
                let lift = (q - p).dot(tm.face_normal(tri));
                assert!(lift > 0.0, "tri {tri} b {b}: {lift}");
                lifted += usize::from(lift > 1e-3);
            }
        }
        assert_eq!(lifted, 4 * tm.tris.len());
        assert!(
            below_a_plane > 0,
            "the blend clears every plane: tighten the doc"
        );
    }

    /// A light grazing `icosphere:1`: phong shading lights points the flat facets put in
    /// their own shadow. The terminator fix removes most of those; flat shading has no
    /// curved surface, so the fix changes none of its bits.
    #[test]
    fn the_terminator_fix_reduces_self_shadowing_and_leaves_flat_alone() {
        let m = mesh::load("builtin:icosphere:1").unwrap();
        let light = "[camera]\neye = [0.0, 0.0, 3.0]\n[[lights]]\nposition = [40.0, 0.0, 3.0]\n";
        let fix = |on: bool, shadows: bool| {
            format!("[effects]\nshadow_terminator = {on}\nshadows = {shadows}\n{light}")
        };
        let phong = Method::Phong(Default::default());
        let unshadowed = render(&m, phong, &fix(true, false));
        let with_fix = differing(&render(&m, phong, &fix(true, true)), &unshadowed);
        let without = differing(&render(&m, phong, &fix(false, true)), &unshadowed);
        assert!(
            without > 20,
            "{without} self-shadowed pixels without the fix"
        );
        assert!(
            with_fix * 2 < without,
            "{with_fix} with the fix, {without} without"
        );
        let flat = |on| render(&m, Method::Flat, &fix(on, true));
        assert_eq!(flat(true), flat(false));
    }
}
