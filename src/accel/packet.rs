//! Coherent rays traced together: a packet of up to [`PACKET_RAYS`] rays whose direction
//! components share their signs walks the BVH once. Two kinds are traced: a 4x4 tile of
//! primary rays, which share an origin, for closest hits; and the shadow rays of such a
//! tile toward one light, which start at the tile's hit points and converge on the light,
//! for any hit. Each node is tested against the packet's interval of inverse directions
//! (Wald, Boulos and Shirley's interval culling, 2007) and, where the origins differ, the
//! box of its origins: a child is skipped only when every ray of the packet misses it. A
//! leaf's box is then tested against each ray of the packet by the single-ray slab test,
//! and only the rays that enter it test its triangles: near the silhouette, and wherever
//! a tile spans several leaves, most rays of a packet miss most of the leaves it visits.
//! The node test admits every box that one of the packet's rays admits, down to the last
//! rounding, and the leaves test each ray by its own slab test and range, so each ray
//! finds its single-ray closest hit (ties at equal `t` go to the lower triangle index on
//! both paths), as far as that hit lies in boxes entered by the range widened by the slab
//! test's rounding bound ([`super::bvh::WIDEN`]; see [`Intersect::intersect`] for where
//! it may not); an occluded ray leaves the packet, which stops when none is left. Packets
//! whose direction signs differ fall back to single rays.

use std::mem::MaybeUninit;

use glam::{Mat4, Vec3, Vec3A, Vec4};

use super::bvh::{
    simd_kernels, slab, Bvh, ChildRef, Kernel, EMPTY, LEAF_BIT, PACKET, STACK, WIDEN, WIDTH,
};
use super::lanes::{splat3, Lanes};
#[cfg(target_arch = "x86_64")]
use super::lanes::{Lanes16, Lanes8};
use super::triangle::{self, Leaf, Permutation, RayLanes, RayPre};
use super::{Counters, Hit, Intersect, Ray};

/// Most rays in a packet: a 4x4 tile.
pub const PACKET_RAYS: usize = 16;

/// What bounds the rays of a packet: the box of their origins and, per axis, the least and
/// greatest inverse direction component (whose signs they share); each ray's direction
/// and inverse direction by axis (spare slots repeat the last ray), which the leaves' per-ray
/// tests load into lanes; and the triangle test's permutation, where the rays share it.
struct Frame {
    o_lo: Vec3A,
    o_hi: Vec3A,
    /// True when every ray starts at one point, bit for bit (the signs of zeros too).
    shares_origin: bool,
    inv_lo: Vec3A,
    inv_hi: Vec3A,
    d: [[f32; PACKET_RAYS]; 3],
    inv: [[f32; PACKET_RAYS]; 3],
    k: Option<Permutation>,
}

impl Frame {
    /// The frame of `rays` (at most [`PACKET_RAYS`]), or `None` when they differ in a
    /// direction component's sign, or one has a non-finite origin or inverse direction (a
    /// zero component, or one so small its inverse overflows): single rays handle those,
    /// and a NaN would drop out of the minima and maxima here.
    fn of(rays: &[Ray]) -> Option<Frame> {
        let first = rays.first()?;
        let rays = &rays[..rays.len().min(PACKET_RAYS)];
        let mut f = Frame {
            o_lo: Vec3A::from(first.o),
            o_hi: Vec3A::from(first.o),
            shares_origin: false,
            inv_lo: Vec3A::splat(f32::INFINITY),
            inv_hi: Vec3A::splat(f32::NEG_INFINITY),
            d: [[0.0; PACKET_RAYS]; 3],
            inv: [[0.0; PACKET_RAYS]; 3],
            k: None,
        };
        let (mut d, mut inv) = ([Vec3A::ZERO; PACKET_RAYS], [Vec3A::ZERO; PACKET_RAYS]);
        // `x * 0` is zero for a finite `x` and NaN for an infinity or a NaN, so one test
        // of the sum over the packet finds a ray that is not finite. The signs of the
        // directions and of the origins (whose zeros `==` does not tell apart), and the
        // axes of the directions' largest magnitudes, are compared once too: each as the
        // union and the intersection of the rays' masks.
        let mut finite = Vec3A::ZERO;
        let (mut neg_any, mut neg_all) = (0, 0b111);
        let (mut o_neg_any, mut o_neg_all) = (0, 0b111);
        let mut largest_any = 0;
        for ((r, d), inv) in rays.iter().zip(&mut d).zip(&mut inv) {
            let o = Vec3A::from(r.o);
            *d = Vec3A::from(r.d);
            *inv = Vec3A::ONE / *d;
            finite = finite + o * 0.0 + *inv * 0.0;
            let neg = d.cmplt(Vec3A::ZERO).bitmask();
            (neg_any, neg_all) = (neg_any | neg, neg_all & neg);
            let o_neg = o.is_negative_bitmask();
            (o_neg_any, o_neg_all) = (o_neg_any | o_neg, o_neg_all & o_neg);
            largest_any |= Permutation::largest_bit(*d);
            f.inv_lo = f.inv_lo.min(*inv);
            f.inv_hi = f.inv_hi.max(*inv);
            f.o_lo = f.o_lo.min(o);
            f.o_hi = f.o_hi.max(o);
        }
        if finite != Vec3A::ZERO || neg_any != neg_all {
            return None;
        }
        f.shares_origin = f.o_lo == f.o_hi && o_neg_any == o_neg_all;
        f.k = Permutation::of_largest_bits(largest_any);
        let n = rays.len();
        let (last_d, last_inv) = (d[n - 1], inv[n - 1]);
        d[n..].fill(last_d);
        inv[n..].fill(last_inv);
        (f.d, f.inv) = (by_axis(&d), by_axis(&inv));
        Some(f)
    }
}

impl Bvh {
    /// The closest hit with `0 < t <= t_max` of each of `rays` (at most [`PACKET_RAYS`])
    /// into `hits`, traced as one packet where they share an origin and direction signs:
    /// [`Intersect::intersect_packet`] of the BVH.
    pub(super) fn trace_packet(
        &self,
        rays: &[Ray],
        t_max: f32,
        hits: &mut [Option<Hit>],
        counters: &mut Counters,
    ) {
        assert!(rays.len() <= PACKET_RAYS && hits.len() == rays.len());
        // One ray alone is faster by itself.
        let Some(frame) = Frame::of(rays).filter(|f| rays.len() > 1 && f.shares_origin) else {
            for (ray, hit) in rays.iter().zip(hits) {
                *hit = self.intersect(ray, t_max, counters);
            }
            return;
        };
        self.packet::<false, false>(rays, &frame, [t_max; PACKET_RAYS], hits, counters);
    }

    /// Whether each of `rays` (at most [`PACKET_RAYS`]) hits anything with `0 < t <=
    /// t_max[i]`, into `occluded`, traced as one packet where their direction signs agree:
    /// [`Intersect::occluded_packet`] of the BVH.
    pub(super) fn occlude_packet(
        &self,
        rays: &[Ray],
        t_max: &[f32],
        occluded: &mut [bool],
        counters: &mut Counters,
    ) {
        let n = rays.len();
        assert!(n <= PACKET_RAYS && t_max.len() == n && occluded.len() == n);
        let Some(frame) = Frame::of(rays).filter(|_| n > 1) else {
            for ((ray, &t), o) in rays.iter().zip(t_max).zip(occluded) {
                *o = self.occluded(ray, t, counters);
            }
            return;
        };
        let mut t = [0.0; PACKET_RAYS];
        t[..n].copy_from_slice(t_max);
        let mut hits = [None; PACKET_RAYS];
        let hits = &mut hits[..n];
        self.packet::<true, true>(rays, &frame, t, hits, counters);
        for (o, h) in occluded.iter_mut().zip(hits) {
            *o = h.is_some();
        }
    }

    /// [`Self::packet_body`] on the kernel the BVH runs.
    #[inline]
    fn packet<const ANY: bool, const SPREAD: bool>(
        &self,
        rays: &[Ray],
        frame: &Frame,
        t_max: [f32; PACKET_RAYS],
        hits: &mut [Option<Hit>],
        counters: &mut Counters,
    ) {
        match self.kernel {
            // SAFETY: `set_kernel` and `Kernel::best` admit AVX2 only where the CPU has it.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => unsafe {
                self.packet_avx2::<ANY, SPREAD>(rays, frame, t_max, hits, counters)
            },
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => unsafe {
                self.packet_avx512::<ANY, SPREAD>(rays, frame, t_max, hits, counters)
            },
            _ => self.packet_body::<ANY, SPREAD, Vec4, Vec4>(rays, frame, t_max, hits, counters),
        }
    }

    simd_kernels!(packet_avx2, packet_avx512: [const ANY: bool, const SPREAD: bool]
        packet_body::<ANY, SPREAD, Lanes8, Lanes8> | <ANY, SPREAD, Lanes16, Lanes8>(
        rays: &[Ray],
        frame: &Frame,
        t_max: [f32; PACKET_RAYS],
        hits: &mut [Option<Hit>],
        counters: &mut Counters
    ));

    /// The packet traversal: each ray's closest hit with `0 < t <= t_max[i]` into `hits`,
    /// or with `ANY`, a hit (any) of each ray that has one. `SPREAD` when the origins
    /// differ (`frame`'s box of origins is then part of the node test), false when they
    /// are one point. `L` is the kernel's widest lanes: [`Vec4`] (baseline), [`Lanes8`]
    /// (AVX2) or [`Lanes16`] (AVX-512); `N` the lanes of the node test, whose eight slots
    /// take two `Vec4`s or one `Lanes8`.
    ///
    /// Each node is tested once for the whole packet against its interval of inverse
    /// directions. A leaf child that passes is then tested against each ray still active
    /// in the packet, `L::LANES` rays to a test (pbrt's conservative slab test, each lane
    /// the single-ray test bit for bit), and only the rays that enter its box test its
    /// triangles: each triangle against `L::LANES` rays at once, as Embree's packets test
    /// them ([`triangle::intersect_lanes`]), where the packet's rays share their
    /// permutation and enough of a group's rays enter the leaf to make that no more tests
    /// than one test of four triangles per ray; otherwise each ray tests the leaf alone,
    /// as a single ray does ([`triangle::intersect_leaf`]). Each ray's
    /// answer for each triangle is its single-ray one. A subtree carries the mask of the
    /// packet's rays that may still hit in it. Counts one box test per child slot per node
    /// visit (the interval test), one per ray per leaf box tested, and one triangle test
    /// per ray and triangle.
    #[inline(always)]
    fn packet_body<const ANY: bool, const SPREAD: bool, L: Lanes, N: Lanes>(
        &self,
        rays: &[Ray],
        frame: &Frame,
        t_max: [f32; PACKET_RAYS],
        hits: &mut [Option<Hit>],
        counters: &mut Counters,
    ) {
        hits.fill(None);
        if self.root == EMPTY {
            return;
        }
        let n = rays.len();
        // `L::LANES` rays to a lane group. No closure or `array::map` over lanes below:
        // neither is compiled for the kernel's instructions, so the lanes' operations in
        // them would be calls.
        let width = L::LANES as usize;
        let groups = PACKET_RAYS / width;
        let group_rays = ((1u32 << width) - 1) as u16;
        // Each group's inverse directions, widened for the exit planes as a single ray's
        // (`Slabs4`), and, when they differ, origins.
        let zero = L::splat(0.0);
        let (mut inv, mut inv_far, mut origins) = ([[zero; 3]; 4], [[zero; 3]; 4], [[zero; 3]; 4]);
        let o = if SPREAD {
            by_axis(&std::array::from_fn(|i| rays[i.min(n - 1)].o.into()))
        } else {
            [[0.0; PACKET_RAYS]; 3]
        };
        for g in 0..groups {
            for a in 0..3 {
                inv[g][a] = L::from_slice(&frame.inv[a][g * width..]);
                inv_far[g][a] = inv[g][a] * L::splat(WIDEN);
                if SPREAD {
                    origins[g][a] = L::from_slice(&o[a][g * width..]);
                }
            }
        }
        let origin = splat3::<L>(frame.o_lo);
        // The triangle-test set-up, made at the first leaf that needs it (as a single
        // ray's): a packet that reaches no leaf never pays for it. Where the rays share
        // their permutation (`frame.k`) each group's rays are set up in lanes, else each
        // ray alone.
        let mut pre_lanes: [Option<RayLanes<L>>; 4] = [None; 4];
        let mut pre = [const { MaybeUninit::<RayLanes<Vec4>>::uninit() }; PACKET_RAYS];
        let mut made = 0u16;
        let all: u16 = if n == PACKET_RAYS {
            u16::MAX
        } else {
            (1 << n) - 1
        };
        let mut closest = Closest::new(t_max, n);
        // The rays still looking for a hit: all but those found occluded (`ANY`).
        let mut live = all;
        let mut packet_t = closest.farthest();
        // The near plane of each axis, shared because the direction signs are.
        let neg = frame.inv_lo.cmplt(Vec3A::ZERO);
        let near = [0, 1, 2].map(|a| 2 * a + (neg.test(a) as usize & 1));
        let far = near.map(|i| i ^ 1);
        // The node test's bounds, in `N`'s lanes.
        let (o_lo, o_hi) = (splat3::<N>(frame.o_lo), splat3::<N>(frame.o_hi));
        let (inv_lo, inv_hi) = (splat3::<N>(frame.inv_lo), splat3::<N>(frame.inv_hi));
        let far_lo = splat3::<N>(frame.inv_lo * WIDEN);
        let far_hi = splat3::<N>(frame.inv_hi * WIDEN);
        let (mut box_tests, mut tri_tests) = (0u64, 0u64);
        let mut entries = [const { MaybeUninit::uninit() }; STACK];
        let mut stack = PacketStack::new(&mut entries);
        let (mut cur, mut active) = (self.root, all);
        loop {
            if cur & LEAF_BIT != 0 {
                // SAFETY: the builder made every leaf ref this traversal meets.
                let (leaf, count) = unsafe { self.leaf(cur) };
                tri_tests += (count as u32 * active.count_ones()) as u64;
                // The rays tested one at a time: all where their permutations differ, and
                // those of a group with too few rays in this leaf to fill the lanes.
                let mut alone = active;
                if let Some(k) = frame.k {
                    alone = 0;
                    for (g, pre) in pre_lanes.iter_mut().enumerate().take(groups) {
                        let first = g * width;
                        let mut m = (active >> first) & group_rays;
                        // One test a triangle for the group, against one a packet of
                        // four for each of its rays. Counting a ray alone's tests of two
                        // packets at once on the AVX kernels (`N::LANES` triangles a
                        // test) sent more groups to the lanes: with it the packet bench
                        // ran 1.6 % more instructions (callgrind, AVX2).
                        if (m.count_ones() as usize) * count.div_ceil(PACKET) < count {
                            alone |= m << first;
                            continue;
                        }
                        if pre.is_none() {
                            let o = if SPREAD { &origins[g] } else { &origin };
                            let d = [
                                L::from_slice(&frame.d[0][first..]),
                                L::from_slice(&frame.d[1][first..]),
                                L::from_slice(&frame.d[2][first..]),
                            ];
                            *pre = Some(RayLanes::new(o, &d, &inv[g], k));
                        }
                        // SAFETY: `Some`, made just above or at an earlier leaf.
                        let pre = unsafe { pre.as_ref().unwrap_unchecked() };
                        // One loop a packet count, in which the rows' offsets are
                        // constant multiples (with one loop for both, the compiler kept
                        // the addresses of all eighteen rows and reloaded nine a
                        // triangle) and the rows' length is known, so reading triangle
                        // `j` of them takes no bounds check.
                        macro_rules! triangles {
                            ($leaf:expr, $lanes:expr) => {
                                for j in 0..count.min($lanes) {
                                    let tri = $leaf.id(j);
                                    let t = L::from_slice(&closest.t[first..]);
                                    let Some(h) = triangle::intersect_lanes(pre, $leaf, j, t)
                                    else {
                                        continue;
                                    };
                                    let mut found = h.mask() & m as u32;
                                    while found != 0 {
                                        let k = found.trailing_zeros() as usize;
                                        found &= found - 1;
                                        let (t, b) = h.hit(k);
                                        if closest.offer(first + k, t, tri, b, hits) && ANY {
                                            closest.retire(first + k);
                                            live &= !(1 << (first + k));
                                            m &= !(1 << k);
                                        }
                                    }
                                    if ANY && m == 0 {
                                        break;
                                    }
                                }
                            };
                        }
                        match leaf {
                            Leaf::One(p) => triangles!(Leaf::One(p), PACKET),
                            Leaf::Two(p) => triangles!(Leaf::Two(p), 2 * PACKET),
                        }
                    }
                }
                let mut m = alone;
                while m != 0 {
                    let ray = m.trailing_zeros() as usize;
                    m &= m - 1;
                    if made & (1 << ray) == 0 {
                        pre[ray].write(RayLanes::splat(&RayPre::new(&rays[ray])));
                        made |= 1 << ray;
                    }
                    // SAFETY: written just above or at an earlier leaf (`made`).
                    let pre = unsafe { pre[ray].assume_init_ref() };
                    if let Some((lane, t, b)) =
                        triangle::intersect_leaf::<N>(pre, leaf, closest.t[ray])
                    {
                        let tri = leaf.id(lane);
                        if closest.offer(ray, t, tri, b, hits) && ANY {
                            closest.retire(ray);
                            live &= !(1 << ray);
                        }
                    }
                }
                if ANY && live == 0 {
                    break;
                }
                packet_t = closest.farthest();
            } else {
                // SAFETY: the builder made every node ref this traversal meets.
                let node = unsafe { self.node(cur) };
                box_tests += WIDTH as u64;
                let mut mask = 0u32;
                let mut t_near = [0.0; WIDTH];
                let t_far = N::splat(packet_t * WIDEN);
                let nw = N::LANES as usize;
                for h in 0..WIDTH / nw {
                    // A macro, not a closure (see `width`).
                    macro_rules! bound {
                        ($plane:expr, $a:expr, $lo:expr, $hi:expr) => {
                            interval::<N, SPREAD>(
                                N::from_slice(&node.plane_f32($plane)[h * nw..]),
                                [o_lo[$a], o_hi[$a]],
                                [$lo[$a], $hi[$a]],
                            )
                        };
                    }
                    let enter = bound!(near[0], 0, inv_lo, inv_hi)
                        .0
                        .max(bound!(near[1], 1, inv_lo, inv_hi).0)
                        .max(bound!(near[2], 2, inv_lo, inv_hi).0)
                        .max(N::splat(0.0));
                    let leave = bound!(far[0], 0, far_lo, far_hi)
                        .1
                        .min(bound!(far[1], 1, far_lo, far_hi).1)
                        .min(bound!(far[2], 2, far_lo, far_hi).1)
                        .min(t_far);
                    mask |= N::bitmask(enter.cmple(leave)) << (nw * h);
                    t_near[nw * h..nw * (h + 1)].copy_from_slice(enter.to_array().as_ref());
                }
                let base = stack.mark();
                while mask != 0 {
                    let slot = mask.trailing_zeros() as usize;
                    mask &= mask - 1;
                    let child = node.child[slot];
                    let rays_in = if child & LEAF_BIT != 0 {
                        box_tests += active.count_ones() as u64;
                        // By `plane_f32`: `Vec4`'s own index is a match on the lane,
                        // which compiled to a jump table.
                        macro_rules! plane {
                            ($p:expr) => {
                                L::splat(node.plane_f32($p)[slot])
                            };
                        }
                        let bn = [plane!(near[0]), plane!(near[1]), plane!(near[2])];
                        let bf = [plane!(far[0]), plane!(far[1]), plane!(far[2])];
                        let mut inside = 0u16;
                        for g in 0..groups {
                            if (active >> (g * width)) & group_rays == 0 {
                                continue;
                            }
                            // The single-ray test (`Slabs4`), `L::LANES` rays to a test.
                            let o = if SPREAD { &origins[g] } else { &origin };
                            let t = L::from_slice(&closest.t[g * width..]) * L::splat(WIDEN);
                            let (_, m) = slab(bn, bf, o, &inv[g], &inv_far[g], t);
                            inside |= (m as u16) << (g * width);
                        }
                        inside & active
                    } else {
                        active
                    };
                    if rays_in != 0 {
                        stack.push((child, t_near[slot], rays_in));
                    }
                }
                if let Some((next, rays_in)) = stack.descend(base) {
                    (cur, active) = (next, rays_in);
                    continue;
                }
            }
            match stack.pop::<ANY>(packet_t, live) {
                Some((next, rays_in)) => (cur, active) = (next, rays_in),
                None => break,
            }
        }
        counters.box_tests += box_tests;
        counters.triangle_tests += tri_tests;
    }
}

/// `v` (one per ray of a packet, spare slots repeating the last ray) by axis: element `i`
/// of axis `a` is component `a` of `v[i]`. By 4x4 transposes (shuffles), not element by
/// element.
#[inline(always)]
fn by_axis(v: &[Vec3A; PACKET_RAYS]) -> [[f32; PACKET_RAYS]; 3] {
    let mut axes = [[0.0; PACKET_RAYS]; 3];
    for g in 0..PACKET_RAYS / 4 {
        let col = |i: usize| v[4 * g + i].extend(0.0);
        let t = Mat4::from_cols(col(0), col(1), col(2), col(3)).transpose();
        let quad = 4 * g..4 * g + 4;
        t.x_axis.write_to_slice(&mut axes[0][quad.clone()]);
        t.y_axis.write_to_slice(&mut axes[1][quad.clone()]);
        t.z_axis.write_to_slice(&mut axes[2][quad]);
    }
    axes
}

/// The least and greatest slab distance to the planes `b` (one lane a slot, on one axis)
/// of any ray of a packet whose origins lie in `o` (least, greatest) and whose inverse
/// directions in `inv`, on that axis.
///
/// Each ray's distance, rounded as its own test rounds it (`b - o` times its inverse
/// direction, widened first for the exit), lies between the products of the extremes of
/// `b - o` and of the inverse: rounding is monotone in each operand. So the packet enters
/// every box that one of its rays enters, down to the last rounding. Where the rays share
/// an origin (not `SPREAD`), `b - o` has one value.
#[inline(always)]
fn interval<N: Lanes, const SPREAD: bool>(b: N, o: [N; 2], inv: [N; 2]) -> (N, N) {
    let (d_lo, d_hi) = (b - o[1], b - o[0]);
    let (p, q) = (d_lo * inv[0], d_lo * inv[1]);
    if SPREAD {
        let (r, s) = (d_hi * inv[0], d_hi * inv[1]);
        (p.min(q).min(r.min(s)), p.max(q).max(r.max(s)))
    } else {
        (p.min(q), p.max(q))
    }
}

/// Each ray's closest hit so far in a packet traversal.
struct Closest {
    /// Its distance: the range the ray still searches; -inf in spare slots, for a range
    /// given as NaN and, in an any-hit traversal, for the rays found occluded: no test
    /// then hits and no bound counts it.
    t: [f32; PACKET_RAYS],
    /// Its triangle, `u32::MAX` before any.
    tri: [u32; PACKET_RAYS],
}

impl Closest {
    /// No hit yet for the first `n` rays, whose ranges end at `t_max`. A NaN range, which
    /// a single ray's tests never hit in (its slab exit and `t <= t_max` are then false),
    /// becomes -inf, which none hits in either: `maxps` in [`Closest::farthest`] would
    /// return a NaN operand over the others' ranges. Four lanes at a time: a branch a ray
    /// was 70 instructions a packet.
    #[inline(always)]
    fn new(t_max: [f32; PACKET_RAYS], n: usize) -> Closest {
        let mut t = [f32::NEG_INFINITY; PACKET_RAYS];
        for (out, quad) in t.chunks_exact_mut(4).zip(t_max.chunks_exact(4)) {
            let v = Vec4::from_slice(quad);
            Vec4::select(v.is_nan_mask(), Vec4::NEG_INFINITY, v).write_to_slice(out);
        }
        t[n..].fill(f32::NEG_INFINITY);
        Closest {
            t,
            tri: [u32::MAX; PACKET_RAYS],
        }
    }

    /// `ray` is done (found occluded): its range becomes empty.
    #[inline(always)]
    fn retire(&mut self, ray: usize) {
        self.t[ray] = f32::NEG_INFINITY;
    }

    /// Offer `ray` the hit of triangle `tri` at `t` (barycentrics `b`), which the triangle
    /// test accepted against its range: true when it replaces the ray's closest hit
    /// ([`super::bvh::replaces`]), which is then written to `hits` too.
    #[inline(always)]
    fn offer(&mut self, ray: usize, t: f32, tri: u32, b: Vec3, hits: &mut [Option<Hit>]) -> bool {
        if !super::bvh::replaces(t, tri, self.t[ray], self.tri[ray]) {
            return false;
        }
        (self.t[ray], self.tri[ray]) = (t, tri);
        hits[ray] = Some(Hit { t, tri, b });
        true
    }

    /// The farthest any ray may still hit: the greatest range, in four lanes (spare and
    /// retired slots are -inf).
    #[inline(always)]
    fn farthest(&self) -> f32 {
        let quad = |i: usize| Vec4::from_slice(&self.t[i..]);
        quad(0)
            .max(quad(4))
            .max(quad(8).max(quad(12)))
            .max_element()
    }
}

/// One entry of a [`PacketStack`]: a subtree, the distance at which the packet's interval
/// enters it, and the mask of the packet's rays that may hit in it.
type Entry = (ChildRef, f32, u16);

/// The packet traversal's stack: subtrees still to visit. Uninitialised, as the single-ray
/// stack: zeroing it would cost more than a short traversal. Its memory is the caller's
/// array.
struct PacketStack<'a> {
    entries: &'a mut [MaybeUninit<Entry>; STACK],
    sp: usize,
}

impl<'a> PacketStack<'a> {
    #[inline(always)]
    fn new(entries: &'a mut [MaybeUninit<Entry>; STACK]) -> PacketStack<'a> {
        PacketStack { entries, sp: 0 }
    }

    /// The stack's height, before a node's hit children are pushed.
    #[inline(always)]
    fn mark(&self) -> usize {
        self.sp
    }

    #[inline(always)]
    fn push(&mut self, entry: Entry) {
        // At most `WIDTH` entries above any reachable height: the bound of the single-ray
        // stack.
        self.entries[self.sp].write(entry);
        self.sp += 1;
    }

    /// After a node's hit children were pushed above `base` (in slot order): sorts them
    /// so the nearer pops first, on a tie the lower slot as with single rays (by
    /// insertion: at most eight), and pops the nearest to visit next; `None` when none was
    /// pushed.
    #[inline(always)]
    fn descend(&mut self, base: usize) -> Option<(ChildRef, u16)> {
        if self.sp == base {
            return None;
        }
        let t = |e: &MaybeUninit<Entry>| {
            // SAFETY: every entry from `base` to `sp` was pushed by this node's visit.
            unsafe { e.assume_init_ref().1 }
        };
        for i in base + 1..self.sp {
            let mut j = i;
            while j > base && t(&self.entries[j - 1]) <= t(&self.entries[j]) {
                self.entries.swap(j - 1, j);
                j -= 1;
            }
        }
        self.sp -= 1;
        // SAFETY: as above.
        let (child, _, rays) = unsafe { self.entries[self.sp].assume_init() };
        Some((child, rays))
    }

    /// The next subtree entered at or before `t_max` (widened as the node test widens it,
    /// see [`super::bvh::Stack::pop`]) and its rays, or `None` when there is none. With
    /// `ANY`, only the rays of `live` count (the others are occluded already), and a
    /// subtree none of them may hit in is passed over.
    #[inline(always)]
    fn pop<const ANY: bool>(&mut self, t_max: f32, live: u16) -> Option<(ChildRef, u16)> {
        let t_max = t_max * WIDEN;
        while self.sp > 0 {
            self.sp -= 1;
            // SAFETY: every entry below sp was written before sp passed it.
            let (child, t, rays) = unsafe { self.entries[self.sp].assume_init() };
            let rays = if ANY { rays & live } else { rays };
            if t <= t_max && (!ANY || rays != 0) {
                return Some((child, rays));
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use glam::Vec3;

    use super::*;
    use crate::accel::bench::{self, RayKind};

    /// Rays share their origin for a packet only bit for bit: origins that differ in a
    /// zero's sign, which `==` does not tell apart, are not one origin (the packet's
    /// triangle set-up takes the shared origin for each ray's).
    #[test]
    fn one_origin_means_the_same_bits() {
        let ray = |o: Vec3| Ray {
            o,
            d: Vec3::new(0.1, 0.2, -1.0),
        };
        let same = [ray(Vec3::new(0.0, 1.0, 2.0)), ray(Vec3::new(0.0, 1.0, 2.0))];
        let zeros = [
            ray(Vec3::new(0.0, 1.0, 2.0)),
            ray(Vec3::new(-0.0, 1.0, 2.0)),
        ];
        let apart = [ray(Vec3::new(0.0, 1.0, 2.0)), ray(Vec3::new(0.0, 1.5, 2.0))];
        assert!(Frame::of(&same).unwrap().shares_origin);
        assert!(!Frame::of(&zeros).unwrap().shares_origin);
        assert!(!Frame::of(&apart).unwrap().shares_origin);
    }

    /// A hit as bits: its triangle, `t` and barycentrics by `to_bits`, so that hits whose
    /// floats differ only in a zero's sign (which `Hit`'s `==` does not tell apart) differ.
    fn hit_bits(h: &Option<Hit>) -> Option<(u32, u32, [u32; 3])> {
        h.map(|h| (h.tri, h.t.to_bits(), h.b.to_array().map(f32::to_bits)))
    }

    /// Packets of rays whose origins differ only in the sign of a zero find each ray's own
    /// single-ray hit, bit for bit, on every kernel: the guard of `Frame::of`'s origin sign
    /// check (`one_origin_means_the_same_bits` above checks only the flag), since a packet
    /// taken as sharing an origin sets up every ray's triangle test from one ray's origin.
    ///
    /// The triangles are a fan around an edge in the plane x = -0 (both corners' x is
    /// `-0.0`), and the rays start at x = 0 or -0 and run along it, their x component so
    /// small against z that the shear `-d.x / d.z` underflows to -0: the sheared x of the
    /// edge's corners is then `-0 - o.x` plus -0, which is -0 from x = 0 and +0 from x =
    /// -0, and the edge function over them is an exact zero of either sign (recomputed in
    /// f64 with the same sign), so the barycentric of the apex is +0 from one origin and
    /// -0 from the other. The test checks that the two origins' answers do differ so.
    #[test]
    fn origins_apart_by_a_zeros_sign_find_their_own_hits() {
        let edge = [Vec3::new(-0.0, -1.0, 1.0), Vec3::new(-0.0, 1.0, 1.0)];
        let tris: Vec<[Vec3; 3]> = [1.0f32, -1.0, 0.5, -0.5, 2.0, -2.0]
            .iter()
            .enumerate()
            .map(|(i, &x)| {
                [
                    edge[0],
                    edge[1],
                    Vec3::new(x, 0.1 * i as f32, 2.0 + i as f32),
                ]
            })
            .collect();
        let mut bvh = Bvh::build(&tris);
        let ray = |i: usize, zero: f32| Ray {
            o: Vec3::new(zero, 0.0, 0.0),
            // x / z below half the least subnormal; y / z from 0.05 to 0.8.
            d: Vec3::new([1e-38, 2e-38, 4e-38][i % 3], 5e6 * (i + 1) as f32, 1e8),
        };
        let plus: Vec<Ray> = (0..PACKET_RAYS).map(|i| ray(i, 0.0)).collect();
        let minus: Vec<Ray> = (0..PACKET_RAYS).map(|i| ray(i, -0.0)).collect();
        let mixed: Vec<Ray> = (0..PACKET_RAYS)
            .map(|i| ray(i, if i % 2 == 0 { 0.0 } else { -0.0 }))
            .collect();
        let mut c = Counters::default();
        let (mut differ, mut hits) = (0, 0);
        for kernel in Kernel::ALL {
            if !kernel.is_supported() {
                continue;
            }
            bvh.set_kernel(kernel).unwrap();
            for (a, b) in plus.iter().zip(&minus) {
                let (ha, hb) = (
                    bvh.intersect(a, f32::INFINITY, &mut c),
                    bvh.intersect(b, f32::INFINITY, &mut c),
                );
                differ += (hit_bits(&ha) != hit_bits(&hb)) as usize;
                hits += (ha.is_some() && hb.is_some()) as usize;
            }
            for rays in [&plus, &minus, &mixed] {
                assert!(Frame::of(rays).is_some(), "{rays:?}");
                // The whole packet, a part of it (spare lanes), and a pair of each sign.
                for rays in [&rays[..], &rays[..5], &rays[6..8]] {
                    let mut got = vec![None; rays.len()];
                    bvh.intersect_packet(rays, f32::INFINITY, &mut got, &mut c);
                    for (ray, got) in rays.iter().zip(&got) {
                        let single = bvh.intersect(ray, f32::INFINITY, &mut c);
                        assert_eq!(hit_bits(got), hit_bits(&single), "{kernel:?} {ray:?}");
                    }
                    let t_max: Vec<f32> = (0..rays.len())
                        .map(|i| [f32::INFINITY, 1e-8, 5e-9][i % 3])
                        .collect();
                    let mut occluded = vec![false; rays.len()];
                    bvh.occluded_packet(rays, &t_max, &mut occluded, &mut c);
                    for ((ray, &t), &got) in rays.iter().zip(&t_max).zip(&occluded) {
                        assert_eq!(got, bvh.occluded(ray, t, &mut c), "{kernel:?} {ray:?} {t}");
                    }
                }
            }
        }
        assert!(hits > 0, "no ray hit the fan");
        assert!(
            differ > 0,
            "no pair of origins apart by a zero's sign hit differently"
        );
    }

    /// Directions with an infinite component pass `Frame::of` (their inverse is 0, which
    /// is finite) and reach the packet's node and leaf tests, where the shear of the
    /// triangle test can be NaN (`d[kx] / -d[kz]` is inf / inf for (-inf, inf, 1)): packets
    /// holding such rays, alone or among ordinary rays of the same signs and permutation,
    /// must not panic and must give every ray its single-ray answer (closest hit, bit for
    /// bit, and any hit), on every kernel; and none of them hits anything: its `1 / d[kz]`
    /// is 0, so every triangle's scaled distance is 0 or NaN, which the test refuses (a NaN
    /// `t` let through would be a hit on both paths, so the comparison alone would miss it).
    #[test]
    fn infinite_directions_in_packets_find_what_single_rays_find() {
        let mesh = crate::mesh::load("builtin:icosphere:3").unwrap();
        let tris = bench::corners(&mesh);
        let mut bvh = Bvh::build(&tris);
        let inf = f32::INFINITY;
        // Each packet's rays share their direction signs, and those of the first three the
        // axis of the largest component (the packet tests them in lanes): x, with a shear
        // of zeros; y and z, with NaN shears where a second component is infinite. The
        // last two's differ (each ray tests alone), and they start inside the sphere. The
        // ordinary rays hit the sphere.
        let packets: [(Vec3, bool, Vec<Vec3>); 5] = [
            (
                Vec3::new(-3.0, 0.05, 0.1),
                true,
                vec![
                    Vec3::new(inf, 0.1, 0.2),
                    Vec3::new(1.0, 0.01, 0.02),
                    Vec3::new(1.0, 0.1, 0.05),
                    Vec3::new(inf, 1e-3, 1e-3),
                    Vec3::new(1.0, 0.2, 0.1),
                ],
            ),
            (
                Vec3::new(0.2, -3.0, 0.1),
                true,
                vec![
                    Vec3::new(-0.05, 1.0, 0.1),
                    Vec3::new(-inf, inf, 1.0),
                    Vec3::new(-0.1, 1.0, 0.05),
                    Vec3::new(-0.1, inf, 0.5),
                    Vec3::new(-0.02, 1.0, 0.2),
                ],
            ),
            (
                Vec3::new(0.1, 0.2, -3.0),
                true,
                vec![
                    Vec3::new(inf, -0.1, inf),
                    Vec3::new(0.05, -0.1, 1.0),
                    Vec3::new(0.1, -inf, inf),
                    Vec3::new(inf, -inf, inf),
                    Vec3::new(0.1, -0.05, 1.0),
                    Vec3::new(0.2, -0.1, inf),
                ],
            ),
            (
                Vec3::new(0.1, 0.2, -0.3),
                false,
                vec![
                    Vec3::new(inf, inf, inf),
                    Vec3::new(1.0, 0.5, 0.5),
                    Vec3::new(inf, 0.5, 0.5),
                    Vec3::new(0.5, inf, 0.5),
                    Vec3::new(0.5, 0.5, inf),
                ],
            ),
            (
                Vec3::new(0.1, 0.2, -0.3),
                false,
                vec![
                    Vec3::new(-inf, inf, inf),
                    Vec3::new(-0.5, 1.0, 0.5),
                    Vec3::new(-inf, 0.5, 0.5),
                ],
            ),
        ];
        let mut c = Counters::default();
        let mut hits = 0;
        for kernel in Kernel::ALL {
            if !kernel.is_supported() {
                continue;
            }
            bvh.set_kernel(kernel).unwrap();
            for (o, lanes, dirs) in &packets {
                // From one origin (a closest-hit packet), and from origins apart (shadow
                // rays), each sixteen rays long (the directions repeated) and shorter.
                let one: Vec<Ray> = (0..PACKET_RAYS)
                    .map(|i| Ray {
                        o: *o,
                        d: dirs[i % dirs.len()],
                    })
                    .collect();
                let apart: Vec<Ray> = one
                    .iter()
                    .enumerate()
                    .map(|(i, r)| Ray {
                        o: r.o + Vec3::splat(0.01 * i as f32),
                        d: r.d,
                    })
                    .collect();
                let frame = Frame::of(&one);
                assert!(frame.as_ref().is_some_and(|f| f.shares_origin), "{one:?}");
                assert_eq!(frame.is_some_and(|f| f.k.is_some()), *lanes, "{one:?}");
                assert!(Frame::of(&apart).is_some(), "{apart:?}");
                for n in [PACKET_RAYS, dirs.len(), 2] {
                    let rays = &one[..n];
                    let mut got = vec![None; n];
                    bvh.intersect_packet(rays, inf, &mut got, &mut c);
                    for (ray, got) in rays.iter().zip(&got) {
                        let single = bvh.intersect(ray, inf, &mut c);
                        if !ray.d.is_finite() {
                            assert!(got.is_none() && single.is_none(), "{kernel:?} {ray:?}");
                        }
                        assert_eq!(hit_bits(got), hit_bits(&single), "{kernel:?} {ray:?}");
                        hits += single.is_some() as usize;
                    }
                    for rays in [&one[..n], &apart[..n]] {
                        let t_max: Vec<f32> =
                            (0..n).map(|i| [inf, 3.0, f32::NAN, 0.5][i % 4]).collect();
                        let mut occluded = vec![false; n];
                        bvh.occluded_packet(rays, &t_max, &mut occluded, &mut c);
                        for ((ray, &t), &got) in rays.iter().zip(&t_max).zip(&occluded) {
                            assert!(ray.d.is_finite() || !got, "{kernel:?} {ray:?} {t}");
                            assert_eq!(got, bvh.occluded(ray, t, &mut c), "{kernel:?} {ray:?} {t}");
                        }
                    }
                }
            }
        }
        assert!(hits > 0, "no ordinary ray hit the sphere");
    }

    /// Packets find each ray's single-ray closest hit, the same triangle at the same `t`
    /// with the same barycentrics; on every kernel; packets of two permutations test
    /// their rays one by one, and packets of mixed signs fall back to single rays.
    #[test]
    fn packets_find_what_single_rays_find() {
        let mesh = crate::mesh::load("builtin:icosphere:3").unwrap();
        let tris = bench::corners(&mesh);
        let mut bvh = Bvh::build(&tris);
        let (w, h) = (48, 32);
        let coherent = bench::rays(RayKind::Coherent, &mesh.view_bounds(), w, h);
        let incoherent = bench::rays(RayKind::Incoherent, &mesh.view_bounds(), 16, 16);
        // Tiles seen from a point on the diagonal x = y, so that some rays' largest
        // direction component is x and others' y: the same signs, two permutations.
        let diagonal: Vec<Ray> = (0..64)
            .map(|i| {
                let o = Vec3::new(2.0, 2.0, 0.1);
                let target = Vec3::new(
                    (i % 8) as f32 * 0.05 - 0.2,
                    (i / 8) as f32 * 0.05 - 0.2,
                    0.0,
                );
                Ray { o, d: target - o }
            })
            .collect();
        let (mut shared, mut two_permutations) = (0, 0);
        for kernel in Kernel::ALL {
            if !kernel.is_supported() {
                continue;
            }
            bvh.set_kernel(kernel).unwrap();
            let mut c = Counters::default();
            let tiles = bench::tiles(w, h).map(|tile| tile.map(|i| coherent[i]).collect());
            let mixed = incoherent.chunks(PACKET_RAYS).map(<[Ray]>::to_vec);
            let diagonal = diagonal.chunks(PACKET_RAYS).map(<[Ray]>::to_vec);
            for (k, rays) in tiles.chain(mixed).chain(diagonal).enumerate() {
                let rays: Vec<Ray> = rays;
                let t_max = if k % 3 == 0 { 2.5 } else { f32::INFINITY };
                let frame = Frame::of(&rays);
                if let Some(f) = &frame {
                    let first = &rays[..rays.len().min(PACKET_RAYS)];
                    assert_eq!(f.k, Permutation::shared(first), "{rays:?}");
                }
                let together = frame.is_some_and(|f| f.shares_origin);
                shared += together as usize;
                two_permutations += (together && Permutation::shared(&rays).is_none()) as usize;
                // The whole packet, and a part of it (2 to 15 rays: spare lanes).
                for rays in [&rays[..], &rays[..rays.len().min(2 + k % 14)]] {
                    let mut hits = vec![None; rays.len()];
                    bvh.trace_packet(rays, t_max, &mut hits, &mut c);
                    for (ray, got) in rays.iter().zip(&hits) {
                        assert_eq!(*got, bvh.intersect(ray, t_max, &mut c), "{ray:?}");
                    }
                }
            }
        }
        assert!(shared > 50, "{shared} packets traced together");
        assert!(two_permutations > 0, "no packet of two permutations");
    }

    /// Rays through an edge that every box on one side has as its own edge (a fan of
    /// triangles around it, on both sides), so every triangle is hit within an ulp or two
    /// of one `t`: packets and single rays meet the boxes and triangles in different
    /// orders, and must still agree on the nearest. The ray and the edge are a reviewer's
    /// case. It caught three ways the answer depended on the order: the packet's node test
    /// rounding the exit distance below the single ray's (the product was widened, not the
    /// inverse); pops comparing the unwidened range; and the triangle test refusing a hit
    /// whose `t` equals or is below the range, by its rounded product `t_max * det`.
    #[test]
    fn packets_enter_the_boxes_single_rays_enter_at_their_edges() {
        let (bx, by) = (0.85585976f32, 1.00625f32);
        let edge = [Vec3::new(bx, by, -100.0), Vec3::new(bx, by, 100.0)];
        let fan = |side: f32| {
            (0..16).map(move |i| {
                let k = i as f32 + 1.0;
                let apex = Vec3::new(bx + side * k, by - side * k, k * 10.0 - 80.0);
                [edge[0], edge[1], apex]
            })
        };
        let tris: Vec<[Vec3; 3]> = fan(1.0).chain(fan(-1.0)).collect();
        let mut bvh = Bvh::build(&tris);
        let mut c = Counters::default();
        let d = Vec3::new(0.6, 0.64, 0.48);
        let mut hits = 0;
        for kernel in Kernel::ALL {
            if !kernel.is_supported() {
                continue;
            }
            bvh.set_kernel(kernel).unwrap();
            for (kx, ky) in (-8i32..8).flat_map(|kx| (-8i32..8).map(move |ky| (kx, ky))) {
                let step = |v: f32, k: i32| f32::from_bits((v.to_bits() as i32 + k) as u32);
                let ray = Ray {
                    o: Vec3::new(step(0.1, kx), step(0.2, ky), 0.3),
                    d,
                };
                let single = bvh.intersect(&ray, f32::INFINITY, &mut c);
                let mut got = [None; 2];
                bvh.trace_packet(&[ray; 2], f32::INFINITY, &mut got, &mut c);
                assert_eq!(got, [single; 2], "{ray:?}");
                let mut occluded = [false; 2];
                let t = 10.0;
                bvh.occlude_packet(&[ray; 2], &[t; 2], &mut occluded, &mut c);
                assert_eq!(occluded, [bvh.occluded(&ray, t, &mut c); 2], "{ray:?}");
                hits += single.is_some() as usize;
            }
        }
        assert!(hits > 0);
    }

    /// Packets of shadow rays (from the hit points of a tile toward one light, each with
    /// its own `t_max`, some NaN) find each ray's single-ray any-hit answer, on every
    /// kernel: a NaN range finds nothing and hides no other ray's range.
    #[test]
    fn shadow_packets_find_what_single_rays_find() {
        let mesh = crate::mesh::load("builtin:icosphere:3").unwrap();
        let tris = bench::corners(&mesh);
        let mut bvh = Bvh::build(&tris);
        let (w, h) = (48, 32);
        let coherent = bench::rays(RayKind::Coherent, &mesh.view_bounds(), w, h);
        let mut c = Counters::default();
        let lights = [Vec3A::new(3.0, 4.0, 2.5), Vec3A::new(-0.2, 0.1, 0.3)];
        let (mut spread, mut blocked, mut lit) = (0, 0, 0);
        for kernel in Kernel::ALL {
            if !kernel.is_supported() {
                continue;
            }
            bvh.set_kernel(kernel).unwrap();
            for (k, tile) in bench::tiles(w, h).enumerate() {
                let light = lights[k % 2];
                let (mut rays, mut t_max) = (Vec::new(), Vec::new());
                for i in tile {
                    let r = coherent[i];
                    // Just short of the hit, or a point beyond the sphere on a miss.
                    let t = bvh
                        .intersect(&r, f32::INFINITY, &mut c)
                        .map_or(3.0, |h| h.t);
                    let o = Vec3A::from(r.o + r.d * (t * 0.999));
                    let to = light - o;
                    let dist = to.length();
                    rays.push(Ray {
                        o: o.into(),
                        d: (to / dist).into(),
                    });
                    t_max.push(match i % 7 {
                        0 => dist * 0.3,
                        3 => f32::NAN,
                        _ => dist,
                    });
                }
                spread += Frame::of(&rays).is_some() as usize;
                // The whole packet, and a part of it (2 to 15 rays: spare lanes).
                for n in [rays.len(), rays.len().min(2 + k % 14)] {
                    let (rays, t_max) = (&rays[..n], &t_max[..n]);
                    let mut occluded = vec![false; n];
                    bvh.occlude_packet(rays, t_max, &mut occluded, &mut c);
                    for ((ray, &t), &got) in rays.iter().zip(t_max).zip(&occluded) {
                        assert_eq!(got, bvh.occluded(ray, t, &mut c), "{ray:?} {t}");
                        blocked += got as usize;
                        lit += !got as usize;
                    }
                }
            }
        }
        assert!(spread > 50, "{spread} packets traced together");
        assert!(blocked > 100 && lit > 100, "{blocked} occluded, {lit} not");
    }
}
