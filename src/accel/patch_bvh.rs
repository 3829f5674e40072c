//! The BVH over the patches of `lagrange-surface`: a binary tree built by binned SAH down
//! to single patches, collapsed to a 4-wide tree for tracing, as the triangle BVH
//! ([`super::bvh`]) is to 8-wide.
//!
//! Why 4-wide with patches as children: a ray meets about one patch per query, so the
//! walk, not the patch test, was a third of a frame's instructions with a binary tree
//! (one scalar slab test per node, then one per patch box in a leaf). A node holds its four
//! children's boxes in structure-of-arrays form (glam's `Vec4`: SSE on x86-64, scalar
//! elsewhere), so one ray tests all four with a few vector operations, and a child is an
//! inner node or one patch, whose own tight box ([`patch_bounds`]) is thereby tested with
//! its siblings' before its net is moved into the ray's frame. Closest-hit visits the hit
//! children nearest first and skips subtrees entered beyond the closest hit so far; any-hit
//! (shadows) visits them unordered, as any hit ends the walk.

use std::mem::MaybeUninit;

use glam::{Vec3A, Vec4};

use super::patch::{intersect_patch, patch_bounds, Net, PatchHit, RayFrame};
use super::{Counters, Ray};
use crate::geometry::gamma;

/// Children per node.
const WIDTH: usize = 4;
/// Centroid bins the build weighs its splits over.
const SAH_BINS: usize = 12;
/// Binary levels split by SAH; below them, subtrees are halved at the median, so no tree
/// is deeper than `SAH_DEPTH + 32` levels.
const SAH_DEPTH: usize = 48;
/// Traversal stack entries: each node pushes at most `WIDTH - 1` children, on a path no
/// longer than the binary tree's depth.
const STACK: usize = (WIDTH - 1) * (SAH_DEPTH + 33) + 1;
/// pbrt's conservative slab test: the exit distance is widened by its rounding error.
const WIDEN: f32 = 1.0 + 2.0 * gamma(3);
/// Patches an any-hit query puts off at most (see [`PatchBvh::traverse`]).
const DEFERRED: usize = 8;
/// A child reference with this bit set is a patch (its index in the low bits), else a node.
const PATCH_BIT: u32 = 1 << 31;

/// A 4-wide node: `b[2 * axis]` holds the four children's minima on `axis`,
/// `b[2 * axis + 1]` their maxima. Empty slots have min = +inf, max = -inf, which every ray
/// misses.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(16))]
struct Node {
    b: [Vec4; 6],
    child: [u32; WIDTH],
}

/// The BVH over a set of patches. It holds nodes only; the nets stay with their owner and
/// are passed to each query.
#[derive(Debug, Clone, Default)]
pub struct PatchBvh {
    nodes: Vec<Node>,
    /// The root: a node, or (one patch) a patch reference; `None` with no patches.
    root: Option<u32>,
    /// Patches, when every ray is tested against every patch (no tree).
    brute: Option<u32>,
}

/// A node of the binary build: two children, or one patch.
struct BuildNode {
    lo: Vec3A,
    hi: Vec3A,
    kids: Option<[usize; 2]>,
    patch: u32,
}

/// Half the surface area of a box (0 for an empty one).
#[inline]
fn half_area(lo: Vec3A, hi: Vec3A) -> f32 {
    let e = (hi - lo).max(Vec3A::ZERO);
    e.x * e.y + e.y * e.z + e.z * e.x
}

/// Partition `ids` at the bin boundary of least surface area heuristic cost along `axis`,
/// whose doubled centroids span `c0..c1`: the left part first, its length returned.
/// `None` when every centroid falls in one bin.
fn sah_partition(
    boxes: &[(Vec3A, Vec3A)],
    ids: &mut [u32],
    axis: usize,
    c0: f32,
    c1: f32,
) -> Option<usize> {
    let width = c1 - c0;
    if width.is_nan() || width <= 0.0 {
        return None;
    }
    let bin = |i: u32| {
        let (a, b) = boxes[i as usize];
        ((((a + b)[axis] - c0) / width * SAH_BINS as f32) as usize).min(SAH_BINS - 1)
    };
    let empty = (Vec3A::INFINITY, Vec3A::NEG_INFINITY);
    let union = |x: (Vec3A, Vec3A), y: (Vec3A, Vec3A)| (x.0.min(y.0), x.1.max(y.1));
    let mut count = [0usize; SAH_BINS];
    let mut bins = [empty; SAH_BINS];
    for &i in ids.iter() {
        let k = bin(i);
        count[k] += 1;
        bins[k] = union(bins[k], boxes[i as usize]);
    }
    // The right side of each boundary k (bins k..), swept from the right.
    let mut right = [(0f32, 0usize); SAH_BINS];
    let (mut acc, mut n) = (empty, 0);
    for k in (1..SAH_BINS).rev() {
        acc = union(acc, bins[k]);
        n += count[k];
        right[k] = (half_area(acc.0, acc.1), n);
    }
    let (mut acc, mut n) = (empty, 0);
    let mut best: Option<(f32, usize)> = None;
    for k in 1..SAH_BINS {
        acc = union(acc, bins[k - 1]);
        n += count[k - 1];
        let (right_area, right_n) = right[k];
        if n == 0 || right_n == 0 {
            continue;
        }
        let cost = half_area(acc.0, acc.1) * n as f32 + right_area * right_n as f32;
        if best.is_none_or(|(c, _)| cost < c) {
            best = Some((cost, k));
        }
    }
    let (_, split) = best?;
    let mut left = 0;
    for j in 0..ids.len() {
        if bin(ids[j]) < split {
            ids.swap(left, j);
            left += 1;
        }
    }
    Some(left)
}

/// Build the binary subtree of `ids` (at `depth`) into `arena`; its index returned.
fn build_binary(
    boxes: &[(Vec3A, Vec3A)],
    ids: &mut [u32],
    depth: usize,
    arena: &mut Vec<BuildNode>,
) -> usize {
    let (mut lo, mut hi) = (Vec3A::INFINITY, Vec3A::NEG_INFINITY);
    let (mut clo, mut chi) = (Vec3A::INFINITY, Vec3A::NEG_INFINITY);
    for &i in ids.iter() {
        let (a, b) = boxes[i as usize];
        lo = lo.min(a);
        hi = hi.max(b);
        clo = clo.min(a + b);
        chi = chi.max(a + b);
    }
    let node = arena.len();
    arena.push(BuildNode {
        lo,
        hi,
        kids: None,
        patch: ids[0],
    });
    if ids.len() == 1 {
        return node;
    }
    let e = chi - clo;
    let axis = if e.x >= e.y && e.x >= e.z {
        0
    } else if e.y >= e.z {
        1
    } else {
        2
    };
    // A node of at most `WIDTH` patches becomes one 4-wide node whatever its split.
    let sah = (depth < SAH_DEPTH && ids.len() > WIDTH)
        .then(|| sah_partition(boxes, ids, axis, clo[axis], chi[axis]))
        .flatten();
    let mid = sah.unwrap_or_else(|| {
        let mid = ids.len() / 2;
        ids.select_nth_unstable_by(mid, |&a, &b| {
            let (a, b) = (boxes[a as usize], boxes[b as usize]);
            (a.0 + a.1)[axis].total_cmp(&(b.0 + b.1)[axis])
        });
        mid
    });
    let (left, right) = ids.split_at_mut(mid);
    let l = build_binary(boxes, left, depth + 1, arena);
    let r = build_binary(boxes, right, depth + 1, arena);
    arena[node].kids = Some([l, r]);
    node
}

/// A ray's slab test against a node's four boxes.
struct Slabs {
    o: [Vec4; 3],
    inv: [Vec4; 3],
    /// The near plane's index in [`Node::b`] per axis, by the direction's sign.
    near: [usize; 3],
}

impl Slabs {
    #[inline]
    fn new(ray: &Ray) -> Slabs {
        // A zero direction component would give 0 * inf = NaN in the slab test; a tiny one
        // gives the same answer without it.
        let d = Vec3A::from(ray.d);
        let d = Vec3A::select(
            d.cmpeq(Vec3A::ZERO),
            Vec3A::splat(f32::MIN_POSITIVE).copysign(d),
            d,
        );
        let inv = Vec3A::ONE / d;
        let neg = inv.cmplt(Vec3A::ZERO);
        Slabs {
            o: [ray.o.x, ray.o.y, ray.o.z].map(Vec4::splat),
            inv: [inv.x, inv.y, inv.z].map(Vec4::splat),
            near: [0, 1, 2].map(|a| 2 * a + neg.test(a) as usize),
        }
    }

    /// The mask of children whose box the ray enters no later than `t_max`, and the
    /// distances at which it enters them.
    #[inline(always)]
    fn test(&self, n: &Node, t_max: f32) -> (u32, Vec4) {
        let [nx, ny, nz] = self.near;
        let (o, inv) = (&self.o, &self.inv);
        let t_near = ((n.b[nx] - o[0]) * inv[0])
            .max((n.b[ny] - o[1]) * inv[1])
            .max((n.b[nz] - o[2]) * inv[2])
            .max(Vec4::ZERO);
        let t_far = ((n.b[nx ^ 1] - o[0]) * inv[0])
            .min((n.b[ny ^ 1] - o[1]) * inv[1])
            .min((n.b[nz ^ 1] - o[2]) * inv[2])
            .min(Vec4::splat(t_max))
            * WIDEN;
        (t_near.cmple(t_far).bitmask(), t_near)
    }
}

impl PatchBvh {
    /// The BVH of `nets`.
    pub fn build(nets: &[Net]) -> PatchBvh {
        let boxes: Vec<(Vec3A, Vec3A)> = nets
            .iter()
            .map(|n| {
                let b = patch_bounds(n);
                // Padded by the rounding of the box test.
                let pad = Vec3A::from((b.min.abs().max(b.max.abs())) * gamma(4));
                (Vec3A::from(b.min) - pad, Vec3A::from(b.max) + pad)
            })
            .collect();
        let mut bvh = PatchBvh::default();
        if nets.is_empty() {
            return bvh;
        }
        let mut ids: Vec<u32> = (0..nets.len() as u32).collect();
        let mut arena = Vec::with_capacity(2 * nets.len());
        let root = build_binary(&boxes, &mut ids, 0, &mut arena);
        bvh.nodes.reserve(nets.len() / 2 + 1);
        bvh.root = Some(bvh.flatten(&arena, root));
        bvh
    }

    /// No tree: each ray is tested against every patch, as the paper's brute-force
    /// renderer does with triangles.
    pub fn brute_force(nets: &[Net]) -> PatchBvh {
        PatchBvh {
            brute: Some(nets.len() as u32),
            ..PatchBvh::default()
        }
    }

    /// Emit the binary subtree `at` as 4-wide nodes (parent before children); its
    /// reference returned.
    fn flatten(&mut self, arena: &[BuildNode], at: usize) -> u32 {
        let Some(kids) = arena[at].kids else {
            return PATCH_BIT | arena[at].patch;
        };
        // Gather up to four children by opening the largest inner child.
        let mut slots = [kids[0], kids[1], 0, 0];
        let mut len = 2;
        while len < WIDTH {
            let widest = slots[..len]
                .iter()
                .enumerate()
                .filter(|(_, &s)| arena[s].kids.is_some())
                .max_by(|a, b| {
                    let area = |s: usize| half_area(arena[s].lo, arena[s].hi);
                    area(*a.1).total_cmp(&area(*b.1))
                })
                .map(|(i, _)| i);
            let Some(i) = widest else { break };
            let [l, r] = arena[slots[i]].kids.expect("an inner node");
            slots.copy_within(i + 1..len, i + 2);
            slots[i] = l;
            slots[i + 1] = r;
            len += 1;
        }
        let slots = &slots[..len];
        let index = self.nodes.len();
        let mut node = Node {
            b: [0, 1, 2, 3, 4, 5].map(|i| {
                if i % 2 == 0 {
                    Vec4::INFINITY
                } else {
                    Vec4::NEG_INFINITY
                }
            }),
            child: [PATCH_BIT; WIDTH],
        };
        self.nodes.push(node);
        for (k, &s) in slots.iter().enumerate() {
            for axis in 0..3 {
                node.b[2 * axis][k] = arena[s].lo[axis];
                node.b[2 * axis + 1][k] = arena[s].hi[axis];
            }
            node.child[k] = self.flatten(arena, s);
        }
        self.nodes[index] = node;
        index as u32
    }

    /// The closest hit with `0 < t < t_max` on the patches `nets` (the ones the BVH was
    /// built over).
    pub fn intersect(
        &self,
        nets: &[Net],
        ray: &Ray,
        t_max: f32,
        c: &mut Counters,
    ) -> Option<PatchHit> {
        let mut best = None;
        self.traverse::<false>(ray, t_max, c, |frame, id, t_max, c| {
            let (t, b) = intersect_patch(frame, &nets[id as usize], t_max, false, c)?;
            best = Some(PatchHit { t, patch: id, b });
            Some(t)
        });
        best
    }

    /// True when any of `nets` is hit with `0 < t < t_max`.
    pub fn occluded(&self, nets: &[Net], ray: &Ray, t_max: f32, c: &mut Counters) -> bool {
        let mut hit = false;
        self.traverse::<true>(ray, t_max, c, |frame, id, t_max, c| {
            intersect_patch(frame, &nets[id as usize], t_max, true, c)?;
            hit = true;
            Some(0.0)
        });
        hit
    }

    /// Visit the patches whose boxes the ray enters before `t_max` (closest-hit: nearest
    /// first; `ANY`: in tree order). `test` returns the new `t_max` on a hit (0 ends the
    /// walk).
    ///
    /// Any-hit puts off the patches whose box holds the ray's origin (entered at 0) until
    /// the rest are tested: a shadow ray starts on the patch it leaves, whose only root near
    /// the origin is the point left (rejected, but only after the whole patch test), so an
    /// occluded ray usually ends at a farther patch first. The answer is the same: every
    /// patch is still tested unless a hit ends the walk.
    #[inline(always)]
    fn traverse<const ANY: bool>(
        &self,
        ray: &Ray,
        mut t_max: f32,
        c: &mut Counters,
        mut test: impl FnMut(&RayFrame, u32, f32, &mut Counters) -> Option<f32>,
    ) {
        let frame = RayFrame::new(ray);
        if let Some(count) = self.brute {
            for id in 0..count {
                if let Some(t) = test(&frame, id, t_max, c) {
                    t_max = t;
                    if t_max <= 0.0 {
                        return;
                    }
                }
            }
            return;
        }
        let Some(mut cur) = self.root else { return };
        // The distance at which the ray enters `cur`'s box.
        let mut cur_t = 0.0;
        let mut deferred = [0u32; DEFERRED];
        let mut deferred_len = 0;
        let slabs = Slabs::new(ray);
        // Uninitialised: entries below `sp` were written.
        let mut stack = [const { MaybeUninit::<(u32, f32)>::uninit() }; STACK];
        let mut sp = 0;
        let mut box_tests = 0;
        loop {
            if cur & PATCH_BIT != 0 {
                let id = cur & !PATCH_BIT;
                if ANY && cur_t == 0.0 && deferred_len < DEFERRED {
                    deferred[deferred_len] = id;
                    deferred_len += 1;
                } else if let Some(t) = test(&frame, id, t_max, c) {
                    t_max = t;
                    if t_max <= 0.0 {
                        break;
                    }
                }
            } else {
                let n = &self.nodes[cur as usize];
                box_tests += WIDTH as u64;
                let (mut mask, t) = slabs.test(n, t_max);
                if mask != 0 {
                    let t = t.to_array();
                    if mask & (mask - 1) == 0 {
                        let k = mask.trailing_zeros() as usize;
                        (cur, cur_t) = (n.child[k], t[k]);
                        continue;
                    }
                    if ANY {
                        // Any order will do: the first child next, the others pushed.
                        let first = mask.trailing_zeros() as usize;
                        mask &= mask - 1;
                        while mask != 0 {
                            let k = mask.trailing_zeros() as usize;
                            mask &= mask - 1;
                            stack[sp].write((n.child[k], t[k]));
                            sp += 1;
                        }
                        (cur, cur_t) = (n.child[first], t[first]);
                        continue;
                    }
                    // Two to four hit children, sorted farthest first (ties: the later
                    // slot first), the nearest visited next.
                    let mut hits = [(0u32, 0f32); WIDTH];
                    let mut count = 0;
                    while mask != 0 {
                        let k = mask.trailing_zeros() as usize;
                        mask &= mask - 1;
                        let mut j = count;
                        while j > 0 && hits[j - 1].1 <= t[k] {
                            hits[j] = hits[j - 1];
                            j -= 1;
                        }
                        hits[j] = (n.child[k], t[k]);
                        count += 1;
                    }
                    for &h in &hits[..count - 1] {
                        stack[sp].write(h);
                        sp += 1;
                    }
                    (cur, cur_t) = hits[count - 1];
                    continue;
                }
            }
            // Pop the next subtree that can still hold a closer hit.
            let mut next = None;
            while sp > 0 {
                sp -= 1;
                // SAFETY: entries below the old `sp` were written.
                let (r, t) = unsafe { stack[sp].assume_init() };
                if t <= t_max * WIDEN {
                    next = Some((r, t));
                    break;
                }
            }
            match next {
                Some(r) => (cur, cur_t) = r,
                None => break,
            }
        }
        c.box_tests += box_tests;
        // No hit yet (a hit sets `t_max` to 0): the patches put off.
        if ANY && t_max > 0.0 {
            for &id in &deferred[..deferred_len] {
                if test(&frame, id, t_max, c).is_some() {
                    break;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// The net of the right triangle at `o` with legs `s` along x and y, its edge points
    /// lifted by `lift` along z (a dome; flat at 0).
    fn lifted(o: Vec3, s: f32, lift: f32) -> Net {
        let [a, b, c] = [o, o + Vec3::X * s, o + Vec3::Y * s];
        let up = Vec3::Z * lift;
        [
            a,
            b,
            c,
            (a + b) * 0.5 + up,
            (b + c) * 0.5 + up,
            (c + a) * 0.5 + up,
        ]
    }

    /// Every patch is reached from the root exactly once, and found by a ray through it,
    /// on patches along a line at geometrically growing distances (an unbalanced tree).
    #[test]
    fn the_tree_holds_every_patch_once() {
        let nets: Vec<Net> = (0..200)
            .map(|k| {
                lifted(
                    Vec3::new(1.2f32.powi(k % 60), (k / 60) as f32, 0.0),
                    0.5,
                    0.0,
                )
            })
            .collect();
        let bvh = PatchBvh::build(&nets);
        let mut seen = vec![0; nets.len()];
        let mut todo = vec![bvh.root.unwrap()];
        while let Some(r) = todo.pop() {
            if r & PATCH_BIT != 0 {
                seen[(r & !PATCH_BIT) as usize] += 1;
                continue;
            }
            let n = &bvh.nodes[r as usize];
            for k in 0..WIDTH {
                if n.b[0][k] <= n.b[1][k] {
                    todo.push(n.child[k]);
                }
            }
        }
        assert!(seen.iter().all(|&s| s == 1), "{seen:?}");
        // A ray down through each patch's centroid hits that patch, at height 0.
        let mut c = Counters::default();
        for (k, n) in nets.iter().enumerate() {
            let centroid = (n[0] + n[1] + n[2]) / 3.0;
            let ray = Ray {
                o: centroid + Vec3::Z,
                d: -Vec3::Z,
            };
            let hit = bvh
                .intersect(&nets, &ray, f32::INFINITY, &mut c)
                .expect("hit");
            assert_eq!(hit.patch as usize, k);
            assert!((hit.t - 1.0).abs() < 1e-5, "{}", hit.t);
            assert!(bvh.occluded(&nets, &ray, f32::INFINITY, &mut c));
            assert!(!bvh.occluded(&nets, &ray, 0.99, &mut c));
        }
    }

    /// Any-hit tests the patch whose box holds the ray's origin last, and still finds a hit
    /// on it when nothing else is hit.
    #[test]
    fn any_hit_puts_off_the_patch_the_ray_starts_in() {
        // A dome over the unit triangle (0.125 high where the ray rises), and a flat patch far
        // above it.
        let dome = lifted(Vec3::ZERO, 1.0, 0.2);
        let lid = lifted(Vec3::new(-0.1, -0.1, 5.0), 1.0, 0.0);
        let up = |o: Vec3| Ray { o, d: Vec3::Z };
        let inside = Vec3::new(0.25, 0.25, 0.01);
        // Both: the lid ends the walk, the dome is never tested.
        let both = [dome, lid];
        let bvh = PatchBvh::build(&both);
        let mut c = Counters::default();
        assert!(bvh.occluded(&both, &up(inside), f32::INFINITY, &mut c));
        assert_eq!(c.triangle_tests, 1);
        // The dome alone: put off, then tested, and hit from below.
        let alone = [dome];
        let bvh = PatchBvh::build(&alone);
        let mut c = Counters::default();
        assert!(bvh.occluded(&alone, &up(inside), f32::INFINITY, &mut c));
        assert_eq!(c.triangle_tests, 1);
        // Stopped short of the dome, or starting above it: no hit.
        assert!(!bvh.occluded(&alone, &up(inside), 0.05, &mut c));
        assert!(!bvh.occluded(&alone, &up(Vec3::new(0.25, 0.25, 0.19)), 1.0, &mut c));
        // Closest-hit agrees.
        let hit = bvh.intersect(&alone, &up(inside), f32::INFINITY, &mut c);
        assert!(hit.is_some_and(|h| h.t > 0.05 && h.t < 0.2));
    }
}
