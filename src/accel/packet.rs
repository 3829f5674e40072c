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

use glam::{Mat4, Vec3A, Vec4};

use super::bvh::{
    leaf_packets, simd_kernels, slab4, Bvh, ChildRef, Kernel, EMPTY, LEAF_BIT, STACK, WIDEN, WIDTH,
};
use super::triangle::{self, RayPre, RayPre4};
use super::{Counters, Hit, Intersect, Ray};

/// Most rays in a packet: a 4x4 tile.
pub const PACKET_RAYS: usize = 16;

/// What bounds the rays of a packet: the box of their origins and, per axis, the least and
/// greatest inverse direction component (whose signs they share); and each ray's inverse
/// direction, four rays to a lane group, which the leaves' per-ray slab tests read.
struct Frame {
    o_lo: Vec3A,
    o_hi: Vec3A,
    inv_lo: Vec3A,
    inv_hi: Vec3A,
    inv: [[Vec4; 3]; GROUPS],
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
            inv_lo: Vec3A::splat(f32::INFINITY),
            inv_hi: Vec3A::splat(f32::NEG_INFINITY),
            inv: [[Vec4::ZERO; 3]; GROUPS],
        };
        let mut inv = [Vec3A::ZERO; PACKET_RAYS];
        // `x * 0` is zero for a finite `x` and NaN for an infinity or a NaN, so one test
        // of the sum over the packet finds a ray that is not finite; the signs are
        // compared once too, as the union and the intersection of the rays' sign masks.
        let mut finite = Vec3A::ZERO;
        let (mut neg_any, mut neg_all) = (0, 0b111);
        for (r, inv) in rays.iter().zip(&mut inv) {
            let (o, d) = (Vec3A::from(r.o), Vec3A::from(r.d));
            *inv = Vec3A::ONE / d;
            finite = finite + o * 0.0 + *inv * 0.0;
            let neg = d.cmplt(Vec3A::ZERO).bitmask();
            (neg_any, neg_all) = (neg_any | neg, neg_all & neg);
            f.inv_lo = f.inv_lo.min(*inv);
            f.inv_hi = f.inv_hi.max(*inv);
            f.o_lo = f.o_lo.min(o);
            f.o_hi = f.o_hi.max(o);
        }
        if finite != Vec3A::ZERO || neg_any != neg_all {
            return None;
        }
        let last = inv[rays.len() - 1];
        inv[rays.len()..].fill(last);
        f.inv = lane_groups(&inv);
        Some(f)
    }

    /// True when every ray starts at one point.
    fn shares_origin(&self) -> bool {
        self.o_lo == self.o_hi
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
        let Some(frame) = Frame::of(rays).filter(|f| rays.len() > 1 && f.shares_origin()) else {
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
            _ => self.packet_body::<ANY, SPREAD, false>(rays, frame, t_max, hits, counters),
        }
    }

    simd_kernels!(packet_avx2, packet_avx512: [const ANY: bool, const SPREAD: bool]
        packet_body::<ANY, SPREAD, true>(
        rays: &[Ray],
        frame: &Frame,
        t_max: [f32; PACKET_RAYS],
        hits: &mut [Option<Hit>],
        counters: &mut Counters
    ));

    /// The packet traversal: each ray's closest hit with `0 < t <= t_max[i]` into `hits`,
    /// or with `ANY`, a hit (any) of each ray that has one. `SPREAD` when the origins
    /// differ (`frame`'s box of origins is then part of the node test), false when they
    /// are one point.
    ///
    /// Each node is tested once for the whole packet against its interval of inverse
    /// directions; a leaf child that passes is then tested against each ray still active
    /// in the packet (pbrt's conservative slab test, four rays to a SIMD operation, each
    /// lane the single-ray test bit for bit), and only the rays that enter its box test
    /// its triangles: with `PAIRS` (the AVX2 and AVX-512 kernels), two rays to one
    /// 256-bit test of four triangles ([`triangle::intersect4x2`]), each ray's answers
    /// those of its own four-lane test in the same order. A subtree carries the mask of
    /// the packet's rays that may still hit in it. Counts one box test per child slot per
    /// node visit (the interval test), one per ray per leaf box tested, and one triangle
    /// test per ray and triangle.
    #[inline(always)]
    fn packet_body<const ANY: bool, const SPREAD: bool, const PAIRS: bool>(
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
        // Each ray's triangle-test set-up, made at its first leaf (as a single ray's): a
        // ray that reaches none never pays for it, and no array of sixteen is built and
        // copied up front.
        let mut pre = [const { MaybeUninit::<RayPre4>::uninit() }; PACKET_RAYS];
        let mut made = 0u16;
        // Each ray's inverse direction, widened for the exit planes as a single ray's
        // (`Slabs4`), and, when they differ, its origin, four rays to a lane group (spare
        // lanes repeat the last ray and are never active).
        let lanes = &frame.inv;
        let lanes_far = lanes.map(|inv| inv.map(|v| v * WIDEN));
        let origins: [[Vec4; 3]; GROUPS] = if SPREAD {
            lane_groups(&std::array::from_fn(|i| rays[i.min(n - 1)].o.into()))
        } else {
            [[Vec4::ZERO; 3]; GROUPS]
        };
        let all: u16 = if n == PACKET_RAYS {
            u16::MAX
        } else {
            (1 << n) - 1
        };
        let mut ray_t = t_max;
        let mut ray_tri = [u32::MAX; PACKET_RAYS];
        // The rays still looking for a hit: all but those found occluded (`ANY`).
        let mut live = all;
        // The farthest any live ray of the packet may still hit.
        let farthest = |ray_t: &[f32; PACKET_RAYS], live: u16| {
            let t = ray_t[..n].iter().enumerate();
            t.filter(|&(i, _)| !ANY || live & (1 << i) != 0)
                .fold(f32::NEG_INFINITY, |a, (_, &t)| a.max(t))
        };
        let mut packet_t = farthest(&ray_t, live);
        // The near plane of each axis, shared because the direction signs are.
        let neg = frame.inv_lo.cmplt(Vec3A::ZERO);
        let near = [0, 1, 2].map(|a| 2 * a + (neg.test(a) as usize & 1));
        let far = near.map(|i| i ^ 1);
        let o_lo4 = [frame.o_lo.x, frame.o_lo.y, frame.o_lo.z].map(Vec4::splat);
        let o_hi4 = [frame.o_hi.x, frame.o_hi.y, frame.o_hi.z].map(Vec4::splat);
        let lo4 = [frame.inv_lo.x, frame.inv_lo.y, frame.inv_lo.z].map(Vec4::splat);
        let hi4 = [frame.inv_hi.x, frame.inv_hi.y, frame.inv_hi.z].map(Vec4::splat);
        let (lo_far4, hi_far4) = (lo4.map(|v| v * WIDEN), hi4.map(|v| v * WIDEN));
        let (mut box_tests, mut tri_tests) = (0u64, 0u64);
        let mut entries = [const { MaybeUninit::uninit() }; STACK];
        let mut stack = PacketStack::new(&mut entries);
        let (mut cur, mut active) = (self.root, all);
        loop {
            if cur & LEAF_BIT != 0 {
                let (packets, count) = leaf_packets(cur);
                tri_tests += (count as u32 * active.count_ones()) as u64;
                let mut m = active;
                while m != 0 {
                    // The active rays two at a time (one 256-bit test of a pair where
                    // `PAIRS`), the last alone.
                    let r = m.trailing_zeros() as usize;
                    m &= m - 1;
                    let pair = PAIRS && m != 0;
                    let q = if pair { m.trailing_zeros() as usize } else { r };
                    m &= if pair { m - 1 } else { m };
                    for ray in [r, q] {
                        if made & (1 << ray) == 0 {
                            pre[ray].write(RayPre4::new(&RayPre::new(&rays[ray])));
                            made |= 1 << ray;
                        }
                    }
                    // SAFETY: written just above or at an earlier leaf (`made`).
                    let (pre_r, pre_q) =
                        unsafe { (pre[r].assume_init_ref(), pre[q].assume_init_ref()) };
                    // The rays of `[r, q]` whose search in this leaf is over (occluded).
                    let mut done = 0u16;
                    let searching = 1 + pair as usize;
                    for i in packets.clone() {
                        let tri4 = &self.tris[i];
                        let found = match pair {
                            #[cfg(target_arch = "x86_64")]
                            // SAFETY: `PAIRS` only in the AVX2 and AVX-512 kernels.
                            true => unsafe {
                                triangle::intersect4x2(pre_r, pre_q, tri4, [ray_t[r], ray_t[q]])
                            },
                            _ => [triangle::intersect4(pre_r, tri4, ray_t[r]), None],
                        };
                        for k in 0..searching {
                            let ray = [r, q][k];
                            let Some((lane, t, b)) = found[k] else {
                                continue;
                            };
                            let tri = self.ids[i][lane];
                            if done & (1 << k) == 0
                                && super::bvh::replaces(t, tri, ray_t[ray], ray_tri[ray])
                            {
                                ray_t[ray] = t;
                                ray_tri[ray] = tri;
                                hits[ray] = Some(Hit { t, tri, b });
                                if ANY {
                                    live &= !(1 << ray);
                                    done |= 1 << k;
                                }
                            }
                        }
                        if ANY && done.count_ones() as usize == searching {
                            break;
                        }
                    }
                }
                if ANY && live == 0 {
                    break;
                }
                packet_t = farthest(&ray_t, live);
            } else {
                let node = &self.nodes[cur as usize];
                box_tests += WIDTH as u64;
                let mut mask = 0u32;
                let mut t_near = [0.0; WIDTH];
                let t_far = Vec4::splat(packet_t * WIDEN);
                for h in 0..2 {
                    // Each ray's slab distance, rounded as its own test rounds it (`b - o`
                    // times its inverse direction, widened first for the exit), lies
                    // between the products of the extremes of `b - o` and of the
                    // inverse: rounding is monotone in each operand. So the packet enters
                    // every box that one of its rays enters, down to the last rounding.
                    let bound = |plane: usize, a: usize, lo: &[Vec4; 3], hi: &[Vec4; 3]| {
                        let b = node.b[plane][h];
                        let (d_lo, d_hi) = (b - o_hi4[a], b - o_lo4[a]);
                        let (p, q) = (d_lo * lo[a], d_lo * hi[a]);
                        if SPREAD {
                            let (r, s) = (d_hi * lo[a], d_hi * hi[a]);
                            (p.min(q).min(r.min(s)), p.max(q).max(r.max(s)))
                        } else {
                            (p.min(q), p.max(q))
                        }
                    };
                    let entry = |a: usize| bound(near[a], a, &lo4, &hi4).0;
                    let exit = |a: usize| bound(far[a], a, &lo_far4, &hi_far4).1;
                    let enter = entry(0).max(entry(1)).max(entry(2)).max(Vec4::ZERO);
                    let leave = exit(0).min(exit(1)).min(exit(2)).min(t_far);
                    mask |= enter.cmple(leave).bitmask() << (4 * h);
                    t_near[4 * h..4 * h + 4].copy_from_slice(&enter.to_array());
                }
                let base = stack.mark();
                while mask != 0 {
                    let slot = mask.trailing_zeros() as usize;
                    mask &= mask - 1;
                    let child = node.child[slot];
                    let rays_in = if child & LEAF_BIT != 0 {
                        box_tests += active.count_ones() as u64;
                        let box_of = |plane: usize| Vec4::splat(node.b[plane][slot >> 2][slot & 3]);
                        let (bn, bf) = (near.map(box_of), far.map(box_of));
                        let mut inside = 0u16;
                        for (g, (inv, inv_far)) in lanes.iter().zip(&lanes_far).enumerate() {
                            if (active >> (4 * g)) & 15 == 0 {
                                continue;
                            }
                            // The single-ray test (`Slabs4`), four rays to a lane.
                            let o = if SPREAD { &origins[g] } else { &o_lo4 };
                            let t = Vec4::from_slice(&ray_t[4 * g..4 * g + 4]) * WIDEN;
                            let (_, m) = slab4(bn, bf, o, inv, inv_far, t);
                            inside |= (m as u16) << (4 * g);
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

/// Lane groups of four rays in a packet.
const GROUPS: usize = PACKET_RAYS / 4;

/// The vectors `v` (one per ray of a packet, spare slots repeating the last ray) four to
/// a lane group, transposed: lane `i` of axis `a` in group `g` is component `a` of `v[4 g
/// + i]`. By 4x4 transposes (shuffles), not lane by lane.
#[inline(always)]
fn lane_groups(v: &[Vec3A; PACKET_RAYS]) -> [[Vec4; 3]; GROUPS] {
    std::array::from_fn(|g| {
        let col = |i: usize| v[4 * g + i].extend(0.0);
        let t = Mat4::from_cols(col(0), col(1), col(2), col(3)).transpose();
        [t.x_axis, t.y_axis, t.z_axis]
    })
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

    /// Packets find each ray's single-ray closest hit, the same triangle at the same `t`
    /// with the same barycentrics; on every kernel; and mixed packets fall back.
    #[test]
    fn packets_find_what_single_rays_find() {
        let mesh = crate::mesh::load("builtin:icosphere:3").unwrap();
        let tris = bench::corners(&mesh);
        let mut bvh = Bvh::build(&tris);
        let (w, h) = (48, 32);
        let coherent = bench::rays(RayKind::Coherent, &mesh.view_bounds(), w, h);
        let incoherent = bench::rays(RayKind::Incoherent, &mesh.view_bounds(), 16, 16);
        let mut shared = 0;
        for kernel in Kernel::ALL {
            if !kernel.is_supported() {
                continue;
            }
            bvh.set_kernel(kernel).unwrap();
            let mut c = Counters::default();
            let tiles = bench::tiles(w, h).map(|tile| tile.map(|i| coherent[i]).collect());
            let mixed = incoherent.chunks(PACKET_RAYS).map(<[Ray]>::to_vec);
            for (k, rays) in tiles.chain(mixed).enumerate() {
                let rays: Vec<Ray> = rays;
                let t_max = if k % 3 == 0 { 2.5 } else { f32::INFINITY };
                shared += Frame::of(&rays).is_some_and(|f| f.shares_origin()) as usize;
                let mut hits = vec![None; rays.len()];
                bvh.trace_packet(&rays, t_max, &mut hits, &mut c);
                for (ray, got) in rays.iter().zip(&hits) {
                    assert_eq!(*got, bvh.intersect(ray, t_max, &mut c), "{ray:?}");
                }
            }
        }
        assert!(shared > 50, "{shared} packets traced together");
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
    /// its own `t_max`) find each ray's single-ray any-hit answer, on every kernel.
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
                    t_max.push(if i % 5 == 0 { dist * 0.3 } else { dist });
                }
                spread += Frame::of(&rays).is_some() as usize;
                let mut occluded = vec![false; rays.len()];
                bvh.occlude_packet(&rays, &t_max, &mut occluded, &mut c);
                for ((ray, &t), &got) in rays.iter().zip(&t_max).zip(&occluded) {
                    assert_eq!(got, bvh.occluded(ray, t, &mut c), "{ray:?} {t}");
                    blocked += got as usize;
                    lit += !got as usize;
                }
            }
        }
        assert!(spread > 50, "{spread} packets traced together");
        assert!(blocked > 100 && lit > 100, "{blocked} occluded, {lit} not");
    }
}
