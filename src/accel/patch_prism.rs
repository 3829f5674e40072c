//! A patch's bounding prism: the cheap world-space cull before a patch is moved into the
//! ray's frame.
//!
//! Why: a ray reaches about one patch per query through the patch BVH, and on the bunny
//! six in ten of those patch tests end in the ray-frame cull
//! ([`super::patch::intersect_patch`]), after the net has been transformed and its box,
//! centroid line and edges tested: some 400 instructions to learn that the ray misses.
//! The prism answers most of them with four dot products a side, in world space, from
//! numbers fixed at build time.
//!
//! The prism is the slab between two planes normal to the corner triangle, capped by three
//! walls through its edges (each along the normal): along any unit `m` the patch is its
//! corner triangle's affine map plus `sum_{a<b} w_a w_b d_ab`
//! (`d_ab = 2 c_ab - c_a - c_b`), so `m . P` lies between the corners' least and greatest
//! `m . c_i`, widened by the most the quadratic part can bulge
//! (`w_a w_b <= 1/4`, `sum w_a w_b <= 1/3`, as [`super::patch`]'s edge cull). The prism
//! holds the patch; padded, it holds every point a patch test can accept:
//!
//! - a root found just outside the patch (within the solver's domain margin, at most 1e-3
//!   in the barycentrics, then clamped onto it) is within `4e-3` of the net's diagonal of
//!   the patch, and the point of a cell at the search's depth limit within its box's
//!   diagonal, `2.8e-3` of it: [`REACH`] covers either with room (the two never add);
//! - a root is accepted up to the solver's tolerance across the ray (`sqrt 2` times
//!   `2e-6` of the largest coordinate of the ray's origin and the net), and the prism's
//!   own numbers and the ray's test round at that scale: [`PER_SCALE`] covers both, about
//!   seven times over.
//!
//! A culled patch is one the full test would have found no root on, so the frames are
//! the same bit for bit (a proptest holds the prism to the patch test).

use glam::{Vec3, Vec3A, Vec4};

use super::patch::{Net, RayFrame};

/// Padding of the prism in units of the net's box diagonal (see the module comment).
const REACH: f32 = 0.015;
/// Padding of the prism per unit of the largest coordinate magnitude of the ray's origin
/// and the net (see the module comment).
const PER_SCALE: f32 = 2e-5;

/// The bounding prism of one patch: four planes in lanes (the slab's lower plane, then the
/// three walls), each `m . x >= offset` inside, and the slab's upper plane
/// `normal . x <= upper`, where `normal` is lane 0's `m`.
#[derive(Debug, Clone, Copy)]
pub struct Prism {
    mx: Vec4,
    my: Vec4,
    mz: Vec4,
    /// Each plane's offset, less the padding of the patch ([`REACH`] and its scale).
    offset: Vec4,
    /// The slab's upper bound along `normal`, plus the same padding.
    upper: f32,
    /// That padding of the patch, a distance.
    pad: f32,
    /// The net's largest coordinate magnitude, which scales the per-ray padding.
    scale: f32,
}

/// The least and greatest `m . P` over the patch `n`: the corners' range widened by the
/// most the quadratic part bulges along `m` (see the module comment).
fn extent(n: &Net, m: Vec3) -> (f32, f32) {
    let a = [n[0], n[1], n[2]].map(|c| m.dot(c));
    let k = [
        m.dot(n[3] * 2.0 - n[0] - n[1]),
        m.dot(n[4] * 2.0 - n[1] - n[2]),
        m.dot(n[5] * 2.0 - n[2] - n[0]),
    ];
    let below = ((k[0].min(0.0) + k[1].min(0.0) + k[2].min(0.0)) * 0.25)
        .max(k[0].min(k[1]).min(k[2]).min(0.0) / 3.0);
    let above = ((k[0].max(0.0) + k[1].max(0.0) + k[2].max(0.0)) * 0.25)
        .min(k[0].max(k[1]).max(k[2]).max(0.0) / 3.0);
    (
        a[0].min(a[1]).min(a[2]) + below,
        a[0].max(a[1]).max(a[2]) + above,
    )
}

impl Prism {
    /// The padded prism of the patch `n`. A net whose corner triangle has no normal gets a
    /// prism that culls nothing (every plane's normal zero, every ray inside).
    pub fn of(n: &Net) -> Prism {
        let normal = (n[1] - n[0]).cross(n[2] - n[0]).normalize_or_zero();
        let wall = |a: usize, b: usize, opposite: usize| {
            let m = normal.cross(n[b] - n[a]).normalize_or_zero();
            if m.dot(n[opposite] - n[a]) < 0.0 {
                -m
            } else {
                m
            }
        };
        let m = [normal, wall(0, 1, 2), wall(1, 2, 0), wall(2, 0, 1)];
        let (lo, hi) = extent(n, normal);
        let lows = [lo, extent(n, m[1]).0, extent(n, m[2]).0, extent(n, m[3]).0];
        let (mut min, mut max) = (n[0], n[0]);
        for p in &n[1..] {
            min = min.min(*p);
            max = max.max(*p);
        }
        let scale = min.abs().max(max.abs()).max_element();
        let pad = REACH * (max - min).length() + PER_SCALE * scale;
        Prism {
            mx: Vec4::from_array(m.map(|m| m.x)),
            my: Vec4::from_array(m.map(|m| m.y)),
            mz: Vec4::from_array(m.map(|m| m.z)),
            offset: Vec4::from_array(lows) - Vec4::splat(pad),
            upper: hi + pad,
            pad,
            scale,
        }
    }

    /// True when the ray of `frame` provably has no point within the padding of the patch
    /// at a parameter a patch test could accept (`0 < t < t_max`, widened by the
    /// padding along the ray): its interval inside the prism is empty or out of range.
    #[inline(always)]
    pub fn misses(&self, frame: &RayFrame, t_max: f32) -> bool {
        let pad = PER_SCALE * (self.scale + frame.o_max);
        let dot = |x: Vec3A| self.mx * x.x + self.my * x.y + self.mz * x.z;
        let (at_origin, v) = (dot(frame.o_a), dot(frame.d));
        // Per plane, the ray is inside where `s + t v >= 0`.
        let s = at_origin - self.offset + Vec4::splat(pad);
        let t = -s / v;
        let entering = v.cmpgt(Vec4::ZERO);
        let leaving = v.cmplt(Vec4::ZERO);
        // Parallel to a plane and outside it: no point of the ray is inside.
        if (!(entering | leaving) & s.cmplt(Vec4::ZERO)).any() {
            return true;
        }
        let mut t0 = Vec4::select(entering, t, Vec4::NEG_INFINITY).max_element();
        let mut t1 = Vec4::select(leaving, t, Vec4::INFINITY).min_element();
        // The upper plane, `-normal . x >= -upper`: lane 0's dot products negated.
        let (s_up, v_up) = (self.upper + pad - at_origin.x, -v.x);
        if v_up > 0.0 {
            t0 = t0.max(-s_up / v_up);
        } else if v_up < 0.0 {
            t1 = t1.min(-s_up / v_up);
        } else if s_up < 0.0 {
            return true;
        }
        // An accepted root's `t` is that of a patch point within the padding of the ray.
        let slack = (self.pad + pad) * frame.ez_length;
        t0 > t1 || t1 + slack <= 0.0 || t0 - slack >= t_max
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::accel::patch::intersect_patch;
    use crate::accel::patch::tests::{leaving, random_net, ray_at};
    use crate::accel::{Counters, Ray};

    /// `net` and `ray` scaled by `size` and moved by `shift` along (1, 2, 3): the same
    /// configuration at another place and scale, where the padding's scale terms count.
    fn moved(net: &Net, ray: &Ray, size: f32, shift: f32) -> (Net, Ray) {
        let at = |p: Vec3| p * size + Vec3::new(1.0, 2.0, 3.0) * shift;
        let ray = Ray {
            o: at(ray.o),
            d: ray.d * size,
        };
        (net.map(at), ray)
    }

    /// Whether the prism passes `ray` wherever the patch test finds a hit before `t_max`.
    fn keeps(net: &Net, ray: &Ray, t_max: f32) -> Result<(), String> {
        let frame = RayFrame::new(ray);
        let hit = intersect_patch(&frame, net, t_max, false, &mut Counters::default());
        match hit {
            Some((t, b)) if Prism::of(net).misses(&frame, t_max) => Err(format!(
                "culled a hit at t {t}, barycentrics {b} of {net:?} by {ray:?}"
            )),
            _ => Ok(()),
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(3000))]

        /// Rays at random points of random curved patches, on them, off them and past
        /// their edges, from far and near, at any scale and place: the prism never culls a
        /// ray the patch test finds a hit of, whatever the closest hit so far.
        #[test]
        fn the_prism_keeps_every_hit_of_a_ray_from_afar(
            c in proptest::collection::vec(-1f32..1.0, 18),
            eye in proptest::collection::vec(-1f32..1.0, 3),
            b in proptest::collection::vec(-0.05f32..1.05, 2),
            bend in 0f32..2.0,
            miss in -0.02f32..0.02,
            size in 0.001f32..1.0,
            shift in 0f32..100.0,
            reach in 0.2f32..2.0,
        ) {
            let net = random_net(&c, bend);
            let (ray, _) = ray_at(&net, &eye, &b, miss);
            let (net, ray) = moved(&net, &ray, size, shift);
            keeps(&net, &ray, f32::INFINITY).map_err(proptest::test_runner::TestCaseError::fail)?;
            keeps(&net, &ray, reach).map_err(proptest::test_runner::TestCaseError::fail)?;
        }

        /// Rays leaving a patch from a point of it (shadow and mirror rays, offset as the
        /// renderer offsets them): the prism keeps each one the patch test finds a hit of.
        #[test]
        fn the_prism_keeps_every_hit_of_a_ray_leaving_the_patch(
            c in proptest::collection::vec(-1f32..1.0, 18),
            dir in proptest::collection::vec(-1f32..1.0, 3),
            b in proptest::collection::vec(0f32..1.0, 2),
            bend in 0f32..2.0,
            size in 0.001f32..1.0,
            shift in 0f32..100.0,
        ) {
            let net = random_net(&c, bend);
            let (_, w) = ray_at(&net, &[0.0; 3], &b, 0.0);
            let (net, _) = moved(&net, &Ray::default(), size, shift);
            let d = Vec3::new(dir[0], dir[1], dir[2]).normalize_or(Vec3::Z);
            keeps(&net, &leaving(&net, w, d), f32::INFINITY)
                .map_err(proptest::test_runner::TestCaseError::fail)?;
        }
    }

    /// The prism is tight enough to pay: of rays aimed up to 0.45 off random gently curved
    /// patches of about unit size (edge points within 0.075 of the chords' midpoints)
    /// that the patch test finds no hit of, it culls most (692 of 1,066 when written).
    #[test]
    fn the_prism_culls_most_rays_that_miss_the_patch() {
        // A fixed xorshift sequence in -1..1, so the figure is the same every run.
        let mut state = 0x2545_f491_u32;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            (state >> 8) as f32 / (1 << 23) as f32 - 1.0
        };
        let (mut culled, mut misses) = (0, 0);
        for _ in 0..2000 {
            let c: Vec<f32> = (0..24).map(|_| next()).collect();
            let net = random_net(&c[..18], 0.05);
            let b = [(c[21] + 1.0) * 0.5, (c[22] + 1.0) * 0.5];
            let (ray, _) = ray_at(&net, &c[18..21], &b, c[23] * 0.3);
            let frame = RayFrame::new(&ray);
            let hit = intersect_patch(&frame, &net, f32::INFINITY, false, &mut Counters::default());
            if hit.is_none() {
                misses += 1;
                culled += Prism::of(&net).misses(&frame, f32::INFINITY) as u32;
            }
        }
        eprintln!("culled {culled} of {misses} misses");
        assert!(misses > 200, "{misses} misses");
        assert!(
            culled * 10 >= misses * 6,
            "culled {culled} of {misses} misses"
        );
    }

    /// A net whose corner triangle has no normal gets a prism that culls nothing.
    #[test]
    fn a_degenerate_corner_triangle_culls_nothing() {
        let p = Vec3::new(1.0, 2.0, 3.0);
        let net = [p, p, p, p + Vec3::X, p, p];
        let frame = RayFrame::new(&Ray {
            o: Vec3::new(50.0, -4.0, 7.0),
            d: Vec3::new(0.0, 1.0, 0.0),
        });
        assert!(!Prism::of(&net).misses(&frame, f32::INFINITY));
    }
}
