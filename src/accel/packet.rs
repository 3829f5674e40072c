//! Coherent rays traced together: a packet of up to [`PACKET_RAYS`] rays that share an
//! origin and the signs of their direction components (a 4x4 tile of primary rays) walks
//! the BVH once. Each node is tested against the packet's interval of inverse directions
//! (Wald, Boulos and Shirley's interval culling, 2007): a child is skipped only when every
//! ray of the packet misses it, so each ray still meets every triangle its own traversal
//! would, and the closest hits are those of single rays (up to ties at equal `t`). Packets
//! that do not share an origin or direction signs fall back to single rays.

use glam::{Vec3A, Vec4};

use super::bvh::{
    leaf_packets, simd_kernels, Bvh, Kernel, Stack, StackMem, EMPTY, LEAF_BIT, WIDEN, WIDTH,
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

    /// The packet traversal. Counts one box test per child slot per node visit (the
    /// packet's interval test) and one triangle test per ray and triangle.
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
        let pre: [RayPre4; PACKET_RAYS] =
            std::array::from_fn(|i| RayPre4::new(&RayPre::new(&rays[i.min(n - 1)])));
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
        let mut mem = StackMem::new();
        let mut stack = Stack::new(&mut mem);
        let mut cur = self.root;
        loop {
            if cur & LEAF_BIT != 0 {
                let (packets, count) = leaf_packets(cur);
                tri_tests += (count * n) as u64;
                for r in 0..n {
                    for i in packets.clone() {
                        if let Some((lane, t, b)) =
                            triangle::intersect4(&pre[r], &self.tris[i], ray_t[r])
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
                let mut mask = 0;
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
                if let Some(next) = stack.descend(node, mask, t_near) {
                    cur = next;
                    continue;
                }
            }
            match stack.pop(packet_t) {
                Some(next) => cur = next,
                None => break,
            }
        }
        counters.box_tests += box_tests;
        counters.triangle_tests += tri_tests;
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
