//! Coherent rays traced together: a packet of up to [`PACKET_RAYS`] rays that share an
//! origin and the signs of their direction components (a 4x4 tile of primary rays) walks
//! the BVH once. Each node is tested against the packet's interval of inverse directions
//! (Wald, Boulos and Shirley's interval culling, 2007): a child is skipped only when every
//! ray of the packet misses it. A leaf's box is then tested against each ray of the
//! packet by the single-ray slab test, and only the rays that enter it test its
//! triangles: near the silhouette, and wherever a tile spans several leaves, most rays of
//! a packet miss most of the leaves it visits. The slab test is conservative, so no ray
//! skips a leaf that could hold a hit at or before its closest so far, and the closest
//! hits are those of single rays (ties at equal `t` go to the lower triangle index on
//! both paths). Packets that do not share
//! an origin or direction signs fall back to single rays.

use std::mem::MaybeUninit;

use glam::{Vec3A, Vec4};

use super::bvh::{
    leaf_packets, simd_kernels, slab4, Bvh, ChildRef, Kernel, EMPTY, LEAF_BIT, STACK, WIDEN, WIDTH,
};
use super::triangle::{self, RayPre, RayPre4};
use super::{Counters, Hit, Intersect, Ray};

/// Most rays in a packet: a 4x4 tile.
pub const PACKET_RAYS: usize = 16;

/// What the rays of a packet share.
struct Frame {
    o: Vec3A,
    /// Per axis, the least and greatest inverse direction component.
    inv_lo: Vec3A,
    inv_hi: Vec3A,
}

/// The shared frame of `rays`, or `None` when they differ in origin or in a direction
/// component's sign, or have a zero component.
fn shared_frame(rays: &[Ray]) -> Option<Frame> {
    let first = rays.first()?;
    let mut inv_lo = Vec3A::splat(f32::INFINITY);
    let mut inv_hi = Vec3A::splat(f32::NEG_INFINITY);
    let neg = Vec3A::from(first.d).cmplt(Vec3A::ZERO);
    for r in rays {
        let d = Vec3A::from(r.d);
        if r.o != first.o || d.cmpeq(Vec3A::ZERO).any() || d.cmplt(Vec3A::ZERO) != neg {
            return None;
        }
        let inv = Vec3A::ONE / d;
        inv_lo = inv_lo.min(inv);
        inv_hi = inv_hi.max(inv);
    }
    Some(Frame {
        o: Vec3A::from(first.o),
        inv_lo,
        inv_hi,
    })
}

impl Bvh {
    /// The closest hit with `0 < t < t_max` of each of `rays` (at most [`PACKET_RAYS`])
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
        let Some(frame) = shared_frame(rays).filter(|_| rays.len() > 1) else {
            for (ray, hit) in rays.iter().zip(hits) {
                *hit = self.intersect(ray, t_max, counters);
            }
            return;
        };
        match self.kernel {
            // SAFETY: `set_kernel` and `Kernel::best` admit AVX2 only where the CPU has it.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => unsafe { self.packet_avx2(rays, &frame, t_max, hits, counters) },
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => unsafe { self.packet_avx512(rays, &frame, t_max, hits, counters) },
            _ => self.packet_body(rays, &frame, t_max, hits, counters),
        }
    }

    simd_kernels!(packet_avx2, packet_avx512: [] packet_body::<>(
        rays: &[Ray],
        frame: &Frame,
        t_max: f32,
        hits: &mut [Option<Hit>],
        counters: &mut Counters
    ));

    /// The packet traversal. Each node is tested once for the whole packet against its
    /// interval of inverse directions; a leaf child that passes is then tested against
    /// each ray still active in the packet (pbrt's conservative slab test, four rays to a
    /// SIMD operation, each lane the single-ray test bit for bit), and only the rays that
    /// enter its box test its triangles. A subtree carries the mask of the packet's rays
    /// that may still hit in it. Counts one box test per child slot per node visit (the
    /// interval test), one per ray per leaf box tested, and one triangle test per ray and
    /// triangle.
    #[inline(always)]
    fn packet_body(
        &self,
        rays: &[Ray],
        frame: &Frame,
        t_max: f32,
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
        // Each ray's inverse direction, four rays to a lane group (spare lanes repeat the
        // last ray and are never active).
        let lanes: [[Vec4; 3]; GROUPS] = std::array::from_fn(|g| {
            let inv = |i: usize| Vec3A::ONE / Vec3A::from(rays[(4 * g + i).min(n - 1)].d);
            let v = [inv(0), inv(1), inv(2), inv(3)];
            [0, 1, 2].map(|a| Vec4::new(v[0][a], v[1][a], v[2][a], v[3][a]))
        });
        let lanes_far = lanes.map(|inv| inv.map(|v| v * WIDEN));
        let all: u16 = if n == PACKET_RAYS {
            u16::MAX
        } else {
            (1 << n) - 1
        };
        let mut ray_t = [t_max; PACKET_RAYS];
        let mut ray_tri = [u32::MAX; PACKET_RAYS];
        // The farthest any ray of the packet may still hit.
        let mut packet_t = t_max;
        let o = frame.o;
        // The near plane of each axis, shared because the direction signs are.
        let neg = frame.inv_lo.cmplt(Vec3A::ZERO);
        let near = [0, 1, 2].map(|a| 2 * a + (neg.test(a) as usize & 1));
        let far = near.map(|i| i ^ 1);
        let o4 = [o.x, o.y, o.z].map(Vec4::splat);
        let lo4 = [frame.inv_lo.x, frame.inv_lo.y, frame.inv_lo.z].map(Vec4::splat);
        let hi4 = [frame.inv_hi.x, frame.inv_hi.y, frame.inv_hi.z].map(Vec4::splat);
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
                    let r = m.trailing_zeros() as usize;
                    m &= m - 1;
                    if made & (1 << r) == 0 {
                        pre[r].write(RayPre4::new(&RayPre::new(&rays[r])));
                        made |= 1 << r;
                    }
                    // SAFETY: written just above or at an earlier leaf (`made`).
                    let pre = unsafe { pre[r].assume_init_ref() };
                    for i in packets.clone() {
                        if let Some((lane, t, b)) =
                            triangle::intersect4(pre, &self.tris[i], ray_t[r])
                        {
                            let tri = self.ids[i][lane];
                            if super::bvh::replaces(t, tri, ray_t[r], ray_tri[r]) {
                                ray_t[r] = t;
                                ray_tri[r] = tri;
                                hits[r] = Some(Hit { t, tri, b });
                            }
                        }
                    }
                }
                packet_t = ray_t[..n].iter().copied().fold(f32::NEG_INFINITY, f32::max);
            } else {
                let node = &self.nodes[cur as usize];
                box_tests += WIDTH as u64;
                let mut mask = 0u32;
                let mut t_near = [0.0; WIDTH];
                for h in 0..2 {
                    // Each ray's slab distance (b - o) / d lies between the products with
                    // the least and the greatest inverse; rounding keeps that order.
                    let bound = |plane: usize, a: usize| {
                        let d = node.b[plane][h] - o4[a];
                        (d * lo4[a], d * hi4[a])
                    };
                    let entry = |a: usize| {
                        let (p, q) = bound(near[a], a);
                        p.min(q)
                    };
                    let exit = |a: usize| {
                        let (p, q) = bound(far[a], a);
                        p.max(q)
                    };
                    let enter = entry(0).max(entry(1)).max(entry(2)).max(Vec4::ZERO);
                    let leave =
                        exit(0).min(exit(1)).min(exit(2)).min(Vec4::splat(packet_t)) * WIDEN;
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
                            let t = Vec4::from_slice(&ray_t[4 * g..4 * g + 4]) * WIDEN;
                            let (_, m) = slab4(bn, bf, &o4, inv, inv_far, t);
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
            match stack.pop(packet_t) {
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
    /// so the nearer pops first (by insertion: at most eight), and pops the nearest to
    /// visit next; `None` when none was pushed.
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
            while j > base && t(&self.entries[j - 1]) < t(&self.entries[j]) {
                self.entries.swap(j - 1, j);
                j -= 1;
            }
        }
        self.sp -= 1;
        // SAFETY: as above.
        let (child, _, rays) = unsafe { self.entries[self.sp].assume_init() };
        Some((child, rays))
    }

    /// The next subtree entered at or before `t_max` and its rays, or `None` when there
    /// is none.
    #[inline(always)]
    fn pop(&mut self, t_max: f32) -> Option<(ChildRef, u16)> {
        while self.sp > 0 {
            self.sp -= 1;
            // SAFETY: every entry below sp was written before sp passed it.
            let (child, t, rays) = unsafe { self.entries[self.sp].assume_init() };
            if t <= t_max {
                return Some((child, rays));
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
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
                shared += shared_frame(&rays).is_some() as usize;
                let mut hits = vec![None; rays.len()];
                bvh.trace_packet(&rays, t_max, &mut hits, &mut c);
                for (ray, got) in rays.iter().zip(&hits) {
                    assert_eq!(*got, bvh.intersect(ray, t_max, &mut c), "{ray:?}");
                }
            }
        }
        assert!(shared > 50, "{shared} packets traced together");
    }
}
