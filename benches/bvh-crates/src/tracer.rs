//! The structures under test, each behind one trait so the timing loop is the same for all.
//!
//! Every tracer answers closest hit (the ray parameter `t`, in units of the ray's direction
//! as given) and, where the crate offers it, any hit. The lagrt-convention [`Counters`] are
//! filled by the tracers that can count (lagrt's own, and obvhs driven by lagrt's leaf test);
//! the others leave them at zero.

use glam::{UVec2, Vec3, Vec3A};
use lagrt::accel::triangle::{intersect_soa, is_degenerate, RayPre, TriSoa};
use lagrt::accel::{Counters, Intersect, Ray};
use obvhs::cwbvh::builder::build_cwbvh_from_tris;
use obvhs::cwbvh::CwBvh;
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;

/// One acceleration structure, built, ready to trace.
pub trait Tracer {
    /// The closest hit with `0 < t`, as its ray parameter.
    fn closest(&self, ray: &Ray, counters: &mut Counters) -> Option<f32>;
    /// Whether anything is hit with `0 < t < t_max`; `None` when the crate has no any-hit query.
    fn occluded(&self, ray: &Ray, t_max: f32, counters: &mut Counters) -> Option<bool>;
}

/// lagrt's own BVH (watertight leaf test, any hit, counters).
impl Tracer for lagrt::accel::Bvh {
    #[inline]
    fn closest(&self, ray: &Ray, counters: &mut Counters) -> Option<f32> {
        self.intersect(ray, f32::INFINITY, counters).map(|h| h.t)
    }
    #[inline]
    fn occluded(&self, ray: &Ray, t_max: f32, counters: &mut Counters) -> Option<bool> {
        Some(Intersect::occluded(self, ray, t_max, counters))
    }
}

/// lagrt's BVH from the second tree (`--features speed`), on the same rays.
#[cfg(feature = "speed")]
pub struct SpeedBvh(pub lagrt_speed::accel::Bvh);

#[cfg(feature = "speed")]
impl SpeedBvh {
    pub fn build(tris: &[[Vec3; 3]]) -> SpeedBvh {
        SpeedBvh(lagrt_speed::accel::Bvh::build(tris))
    }
}

#[cfg(feature = "speed")]
impl Tracer for SpeedBvh {
    #[inline]
    fn closest(&self, ray: &Ray, counters: &mut Counters) -> Option<f32> {
        use lagrt_speed::accel::Intersect as _;
        let mut c = lagrt_speed::accel::Counters::default();
        let ray = lagrt_speed::accel::Ray { o: ray.o, d: ray.d };
        let hit = self.0.intersect(&ray, f32::INFINITY, &mut c).map(|h| h.t);
        counters.triangle_tests += c.triangle_tests;
        counters.box_tests += c.box_tests;
        hit
    }
    #[inline]
    fn occluded(&self, ray: &Ray, t_max: f32, counters: &mut Counters) -> Option<bool> {
        use lagrt_speed::accel::Intersect as _;
        let mut c = lagrt_speed::accel::Counters::default();
        let ray = lagrt_speed::accel::Ray { o: ray.o, d: ray.d };
        let hit = self.0.occluded(&ray, t_max, &mut c);
        counters.triangle_tests += c.triangle_tests;
        counters.box_tests += c.box_tests;
        Some(hit)
    }
}

/// The obvhs build settings: its "medium" preset (PLOC, reinsertion, up to 3 triangles per
/// CWBVH leaf), which its authors describe as about Embree's build time.
fn obvhs_params() -> BvhBuildParams {
    BvhBuildParams::medium_build()
}

fn obvhs_ray(ray: &Ray, t_max: f32) -> obvhs::ray::Ray {
    obvhs::ray::Ray::new(Vec3A::from(ray.o), Vec3A::from(ray.d), 0.0, t_max)
}

/// obvhs's CWBVH (PLOC builder) with its own Möller-Trumbore triangle test, triangles
/// reordered into BVH order as its examples do.
pub struct ObvhsOwn {
    bvh: CwBvh,
    tris: Vec<Triangle>,
}

impl ObvhsOwn {
    pub fn build(tris: &[Triangle]) -> ObvhsOwn {
        let bvh = build_cwbvh_from_tris(tris, obvhs_params(), &mut Default::default());
        let tris = bvh
            .primitive_indices
            .iter()
            .map(|&i| tris[i as usize])
            .collect();
        ObvhsOwn { bvh, tris }
    }
}

impl Tracer for ObvhsOwn {
    #[inline]
    fn closest(&self, ray: &Ray, _: &mut Counters) -> Option<f32> {
        let mut hit = obvhs::ray::RayHit::none();
        self.bvh
            .ray_traverse(obvhs_ray(ray, f32::INFINITY), &mut hit, |r, id| {
                self.tris[id].intersect(r)
            })
            .then_some(hit.t)
    }
    #[inline]
    fn occluded(&self, ray: &Ray, t_max: f32, _: &mut Counters) -> Option<bool> {
        // `intersect` accepts t == tmax; lagrt's any hit is strict, so shrink by one ulp.
        let r = obvhs_ray(ray, f32::from_bits(t_max.to_bits() - 1));
        Some(
            !self
                .bvh
                .ray_traverse_miss(r, |r, id| self.tris[id].intersect(r)),
        )
    }
}

/// obvhs's CWBVH traversal (its exported `traverse!` macro) driving lagrt's watertight
/// leaf test and counting lagrt's statistics: what adopting obvhs as the traversal would be.
/// Degenerate triangles are left out before the build, as lagrt's own BVH does.
pub struct ObvhsWatertight {
    bvh: CwBvh,
    soa: Vec<TriSoa>,
}

impl ObvhsWatertight {
    pub fn build(tris: &[[Vec3; 3]]) -> ObvhsWatertight {
        let kept: Vec<[Vec3; 3]> = tris.iter().copied().filter(|p| !is_degenerate(p)).collect();
        let prims: Vec<Triangle> = kept.iter().map(obvhs_triangle).collect();
        let bvh = build_cwbvh_from_tris(&prims, obvhs_params(), &mut Default::default());
        let soa = bvh
            .primitive_indices
            .iter()
            .map(|&i| TriSoa::new(&kept[i as usize]))
            .collect();
        ObvhsWatertight { bvh, soa }
    }
}

impl Tracer for ObvhsWatertight {
    #[inline]
    fn closest(&self, ray: &Ray, counters: &mut Counters) -> Option<f32> {
        let pre = RayPre::new(ray);
        let mut r = obvhs_ray(ray, f32::INFINITY);
        let mut best = None;
        let mut state = self.bvh.new_traversal(r.direction);
        let mut node;
        obvhs::traverse!(
            self.bvh,
            node,
            state,
            {
                counters.box_tests += 1;
                node.intersect_ray(&r, state.oct_inv4)
            },
            {
                counters.triangle_tests += 1;
                let soa = &self.soa[state.primitive_id as usize];
                if let Some((t, _b)) = intersect_soa(&pre, soa, r.tmax) {
                    best = Some(t);
                    r.tmax = t;
                }
            }
        );
        best
    }
    #[inline]
    fn occluded(&self, ray: &Ray, t_max: f32, counters: &mut Counters) -> Option<bool> {
        let pre = RayPre::new(ray);
        let r = obvhs_ray(ray, t_max);
        let mut state = self.bvh.new_traversal(r.direction);
        let mut node;
        let mut hit = false;
        'traversal: {
            obvhs::traverse!(
                self.bvh,
                node,
                state,
                {
                    counters.box_tests += 1;
                    node.intersect_ray(&r, state.oct_inv4)
                },
                {
                    counters.triangle_tests += 1;
                    let soa = &self.soa[state.primitive_id as usize];
                    if intersect_soa(&pre, soa, t_max).is_some() {
                        hit = true;
                        break 'traversal;
                    }
                }
            );
        }
        Some(hit)
    }
}

pub fn obvhs_triangle(p: &[Vec3; 3]) -> Triangle {
    Triangle {
        v0: p[0].into(),
        v1: p[1].into(),
        v2: p[2].into(),
    }
}
