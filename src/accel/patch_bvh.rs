//! The BVH over the patches of `lagrange-surface`: a binary tree built by binned SAH down
//! to single patches, collapsed to the triangle BVH's 8-wide nodes ([`super::bvh::Node`])
//! and walked by its slab tests and stack, with the kernel chosen at run time as there
//! (one 256-bit operation per plane with AVX2, two four-lane halves otherwise).
//!
//! Why wide nodes with patches as children: a ray meets about one patch per query, so the
//! walk, not the patch test, was a third of a frame's instructions with a binary tree
//! (one scalar slab test per node, then one per patch box in a leaf). A child is an inner
//! node or one patch, whose own tight box ([`patch_bounds`]) is thereby tested with its
//! siblings' before its net is moved into the ray's frame. Closest-hit visits the hit
//! children nearest first and skips subtrees entered beyond the closest hit so far; any-hit
//! (shadows) ends at the first hit. The triangle BVH's builder makes leaves of packed
//! triangles, so the patches keep a builder of their own.

use glam::Vec3A;

#[cfg(target_arch = "x86_64")]
use super::bvh::Slabs8;
use super::bvh::{self, Kernel, Node, Slabs, Slabs4, Stack, StackMem, EMPTY, LEAF_BIT};
use super::patch::{intersect_patch, patch_bounds, Net, PatchHit, RayFrame};
use super::patch_prism::Prism;
use super::{Counters, Ray};
use crate::geometry::gamma;

/// Children per node: the triangle BVH's.
const WIDTH: usize = bvh::WIDTH;
/// Centroid bins the build weighs its splits over.
const SAH_BINS: usize = 12;
/// Binary levels split by SAH; below them, subtrees are halved at the median, so no tree
/// is deeper than `SAH_DEPTH + 32` levels, nor is its 8-wide form (each node takes at least
/// one binary level of every path through it).
const SAH_DEPTH: usize = 40;
// The triangle BVH's traversal stack holds a path of `bvh_build::SAH_DEPTH + 28` nodes.
const _: () = assert!(SAH_DEPTH + 32 <= super::bvh_build::SAH_DEPTH + 28);
/// Patches an any-hit query puts off at most (see [`PatchBvh::traverse`]).
const DEFERRED: usize = 8;
/// The most patches a child reference can name ([`patch_ref`] keeps 27 bits).
const MAX_PATCHES: usize = 1 << 27;

/// The test a traversal runs on each patch it reaches: the ray's frame, the patch's index
/// and the closest hit so far; the new `t_max` on a hit (0 ends the walk).
trait PatchTest: FnMut(&RayFrame, u32, f32, &mut Counters) -> Option<f32> {}
impl<F: FnMut(&RayFrame, u32, f32, &mut Counters) -> Option<f32>> PatchTest for F {}

/// The BVH over a set of patches. It holds the nodes and each patch's bounding prism; the
/// nets stay with their owner and are passed to each query.
#[derive(Debug, Clone)]
pub struct PatchBvh {
    nodes: Vec<Node>,
    /// Each patch's prism, tested before the patch itself ([`super::patch_prism`]).
    prisms: Vec<Prism>,
    /// The root: a node, or (one patch) a patch reference; [`EMPTY`] with no patches.
    root: u32,
    /// Patches, when every ray is tested against every patch (no tree).
    brute: Option<u32>,
    /// The traversal this BVH runs.
    kernel: Kernel,
}

impl Default for PatchBvh {
    /// The BVH of no patches: every ray misses.
    fn default() -> PatchBvh {
        PatchBvh {
            nodes: Vec::new(),
            prisms: Vec::new(),
            root: EMPTY,
            brute: None,
            kernel: Kernel::best(),
        }
    }
}

/// The child reference of patch `id`: [`LEAF_BIT`], the id in bits 4..31 and a count of
/// one (an interior node's reference is its index in [`PatchBvh::nodes`], unlike the
/// triangle BVH's byte offsets: a patch visit is far from the cost of the node's address).
#[inline]
fn patch_ref(id: u32) -> u32 {
    debug_assert!((id as usize) < MAX_PATCHES);
    LEAF_BIT | id << 4 | 1
}

/// The patch a child reference names.
#[inline(always)]
fn patch_id(r: u32) -> u32 {
    (r & !LEAF_BIT) >> 4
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

impl PatchBvh {
    /// The BVH of `nets`.
    pub fn build(nets: &[Net]) -> PatchBvh {
        let mut bvh = PatchBvh::default();
        if nets.is_empty() {
            return bvh;
        }
        if nets.len() > MAX_PATCHES {
            // More than a child reference can name: no tree.
            return PatchBvh::brute_force(nets);
        }
        let boxes: Vec<(Vec3A, Vec3A)> = nets
            .iter()
            .map(|n| {
                let b = patch_bounds(n);
                // Padded by the rounding of the box test.
                let pad = Vec3A::from((b.min.abs().max(b.max.abs())) * gamma(4));
                (Vec3A::from(b.min) - pad, Vec3A::from(b.max) + pad)
            })
            .collect();
        bvh.prisms = nets.iter().map(Prism::of).collect();
        let mut ids: Vec<u32> = (0..nets.len() as u32).collect();
        let mut arena = Vec::with_capacity(2 * nets.len());
        let root = build_binary(&boxes, &mut ids, 0, &mut arena);
        bvh.nodes.reserve(nets.len() / (WIDTH - 1) + 1);
        bvh.root = bvh.flatten(&arena, root);
        bvh
    }

    /// No tree: each ray is tested against every patch, as the paper's brute-force
    /// renderer does with triangles.
    pub fn brute_force(nets: &[Net]) -> PatchBvh {
        PatchBvh {
            brute: Some(nets.len() as u32),
            prisms: nets.iter().map(Prism::of).collect(),
            ..PatchBvh::default()
        }
    }

    /// Emit the binary subtree `at` as 8-wide nodes (parent before children); its
    /// reference returned.
    fn flatten(&mut self, arena: &[BuildNode], at: usize) -> u32 {
        let Some(kids) = arena[at].kids else {
            return patch_ref(arena[at].patch);
        };
        // Gather up to eight children by opening the largest inner child.
        let mut slots = [0; WIDTH];
        slots[..2].copy_from_slice(&kids);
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
        let index = self.nodes.len();
        let mut node = Node::EMPTY;
        self.nodes.push(node);
        for (k, &s) in slots[..len].iter().enumerate() {
            node.set_box(k, arena[s].lo, arena[s].hi);
            node.child[k] = self.flatten(arena, s);
        }
        self.nodes[index] = node;
        index as u32
    }

    /// The closest hit with `0 < t < t_max` on the patches `nets` (the ones the BVH was
    /// built over), the patch `skip` not tested: the caller has shown the ray has no root
    /// on it (a ray leaving it, [`super::patch::curves_away`]).
    pub fn intersect(
        &self,
        nets: &[Net],
        ray: &Ray,
        t_max: f32,
        skip: Option<u32>,
        c: &mut Counters,
    ) -> Option<PatchHit> {
        let mut best = None;
        self.traverse::<false, _>(nets, ray, t_max, c, |frame, id, t_max, c| {
            let (t, b) = self.test(nets, frame, id, t_max, false, skip, c)?;
            best = Some(PatchHit { t, patch: id, b });
            Some(t)
        });
        best
    }

    /// True when any of `nets` but `skip` (as in [`Self::intersect`]) is hit with
    /// `0 < t < t_max`.
    pub fn occluded(
        &self,
        nets: &[Net],
        ray: &Ray,
        t_max: f32,
        skip: Option<u32>,
        c: &mut Counters,
    ) -> bool {
        let mut hit = false;
        self.traverse::<true, _>(nets, ray, t_max, c, |frame, id, t_max, c| {
            self.test(nets, frame, id, t_max, true, skip, c)?;
            hit = true;
            Some(0.0)
        });
        hit
    }

    /// The ray's hit on patch `id` (closest, or with `any` the first found): none where it
    /// is `skip` or its prism shows the ray misses it (counted as a box test), else the
    /// patch test.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn test(
        &self,
        nets: &[Net],
        frame: &RayFrame,
        id: u32,
        t_max: f32,
        any: bool,
        skip: Option<u32>,
        c: &mut Counters,
    ) -> Option<(f32, glam::Vec3)> {
        if skip == Some(id) {
            return None;
        }
        c.box_tests += 1;
        if self.prisms[id as usize].misses(frame, t_max) {
            return None;
        }
        intersect_patch(frame, &nets[id as usize], t_max, any, c)
    }

    /// Visit the patches whose boxes the ray enters before `t_max` (closest-hit: nearest
    /// first), by the kernel chosen at build. `test` returns the new `t_max` on a hit (0
    /// ends the walk).
    ///
    /// Any-hit puts off the patches whose net's box holds the ray's origin until the rest
    /// are tested: a shadow ray starts on the patch it leaves, whose only root near the
    /// origin is the point left (rejected, but only after the whole patch test), so an
    /// occluded ray usually ends at a farther patch first. The answer is the same: every
    /// patch is still tested unless a hit ends the walk.
    #[inline(always)]
    fn traverse<const ANY: bool, F: PatchTest>(
        &self,
        nets: &[Net],
        ray: &Ray,
        mut t_max: f32,
        c: &mut Counters,
        mut test: F,
    ) {
        if let Some(count) = self.brute {
            let frame = RayFrame::new(ray);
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
        if self.root == EMPTY {
            return;
        }
        match self.kernel {
            // SAFETY: `Kernel::best` admits AVX2 and AVX-512 only where the CPU has them.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => unsafe { self.traverse_avx2::<ANY, F>(nets, ray, t_max, c, test) },
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => unsafe { self.traverse_avx512::<ANY, F>(nets, ray, t_max, c, test) },
            _ => self.traverse_body::<ANY, Slabs4, F>(nets, ray, t_max, c, test),
        }
    }

    bvh::simd_kernels!(traverse_avx2, traverse_avx512: [const ANY: bool, F: PatchTest]
        traverse_body::<ANY, Slabs8, F>(nets: &[Net], ray: &Ray, t_max: f32, c: &mut Counters, test: F));

    /// [`Self::traverse`] by one walk (inlined into each kernel).
    #[inline(always)]
    fn traverse_body<const ANY: bool, S: Slabs, F: PatchTest>(
        &self,
        nets: &[Net],
        ray: &Ray,
        mut t_max: f32,
        c: &mut Counters,
        mut test: F,
    ) {
        let frame = RayFrame::new(ray);
        let slabs = S::of_ray(ray);
        let o = Vec3A::from(ray.o);
        let mut deferred = [0u32; DEFERRED];
        let mut deferred_len = 0;
        let mut mem = StackMem::new();
        let mut stack = Stack::new(&mut mem);
        let mut box_tests = 0;
        let mut cur = self.root;
        loop {
            if cur & LEAF_BIT != 0 {
                let id = patch_id(cur);
                if ANY && deferred_len < DEFERRED && holds(&nets[id as usize], o) {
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
                if let Some(next) = slabs.visit(n, t_max, &mut stack) {
                    cur = next;
                    continue;
                }
            }
            // The next subtree that can still hold a closer hit.
            match stack.pop(t_max) {
                Some(next) => cur = next,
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

/// True when the box of the net `n` holds the point `o`.
#[inline(always)]
fn holds(n: &Net, o: Vec3A) -> bool {
    let (mut lo, mut hi) = (Vec3A::from(n[0]), Vec3A::from(n[0]));
    for p in &n[1..] {
        let p = Vec3A::from(*p);
        lo = lo.min(p);
        hi = hi.max(p);
    }
    (o.cmpge(lo) & o.cmple(hi)).all()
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
        let mut todo = vec![bvh.root];
        while let Some(r) = todo.pop() {
            if r & LEAF_BIT != 0 {
                seen[patch_id(r) as usize] += 1;
                continue;
            }
            let n = &bvh.nodes[r as usize];
            for k in 0..WIDTH {
                if n.b[0][k / 4][k % 4] <= n.b[1][k / 4][k % 4] {
                    todo.push(n.child[k]);
                } else {
                    assert_eq!(n.child[k], EMPTY);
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
                .intersect(&nets, &ray, f32::INFINITY, None, &mut c)
                .expect("hit");
            assert_eq!(hit.patch as usize, k);
            assert!((hit.t - 1.0).abs() < 1e-5, "{}", hit.t);
            assert!(bvh.occluded(&nets, &ray, f32::INFINITY, None, &mut c));
            assert!(!bvh.occluded(&nets, &ray, 0.99, None, &mut c));
        }
    }

    /// Every kernel this CPU runs gives the same answers, closest and any hit, on a field
    /// of patches at different heights and bends.
    #[test]
    fn every_kernel_answers_the_same() {
        let nets: Vec<Net> = (0..300)
            .map(|k| {
                let o = Vec3::new(
                    (k % 20) as f32 * 0.4,
                    (k / 20) as f32 * 0.4,
                    (k % 7) as f32 * 0.1,
                );
                lifted(o, 0.5, 0.1 * (k % 3) as f32)
            })
            .collect();
        let mut bvh = PatchBvh::build(&nets);
        let unit = |i: u32, k: u32| {
            let h = (i * 8 + k).wrapping_mul(2_654_435_761) >> 8;
            h as f32 / (1 << 24) as f32
        };
        let rays: Vec<Ray> = (0..3000)
            .map(|i| Ray {
                o: Vec3::new(unit(i, 0) * 8.0, unit(i, 1) * 6.0, 3.0),
                d: Vec3::new(unit(i, 2) - 0.5, unit(i, 3) - 0.5, -unit(i, 4) - 0.05),
            })
            .collect();
        let mut c = Counters::default();
        let answers: Vec<Vec<_>> = Kernel::ALL
            .into_iter()
            .filter(|k| k.is_supported())
            .map(|k| {
                bvh.kernel = k;
                rays.iter()
                    .map(|r| {
                        let hit = bvh.intersect(&nets, r, f32::INFINITY, None, &mut c);
                        (hit, bvh.occluded(&nets, r, 20.0, None, &mut c))
                    })
                    .collect()
            })
            .collect();
        for a in &answers[1..] {
            assert!(a == &answers[0]);
        }
        let hits = answers[0].iter().filter(|(h, _)| h.is_some()).count();
        assert!(hits > 300, "{hits}");
        assert!(answers[0].iter().all(|(h, o)| h.is_some() == *o));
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
        assert!(bvh.occluded(&both, &up(inside), f32::INFINITY, None, &mut c));
        assert_eq!(c.triangle_tests, 1);
        // The dome alone: put off, then tested, and hit from below.
        let alone = [dome];
        let bvh = PatchBvh::build(&alone);
        let mut c = Counters::default();
        assert!(bvh.occluded(&alone, &up(inside), f32::INFINITY, None, &mut c));
        assert_eq!(c.triangle_tests, 1);
        // Stopped short of the dome, or starting above it: no hit.
        assert!(!bvh.occluded(&alone, &up(inside), 0.05, None, &mut c));
        assert!(!bvh.occluded(&alone, &up(Vec3::new(0.25, 0.25, 0.19)), 1.0, None, &mut c));
        // Closest-hit agrees.
        let hit = bvh.intersect(&alone, &up(inside), f32::INFINITY, None, &mut c);
        assert!(hit.is_some_and(|h| h.t > 0.05 && h.t < 0.2));
    }
}
