//! The BVH's builder: binned SAH (up to 16 bins on all three axes in one pass) building the
//! 8-wide nodes directly, Embree's way. A node starts as one subset of the triangles and
//! splits the subset of largest surface area among its children until it has eight or none
//! can be split; each split partitions the triangles' references in place, and each new
//! subset is binned once, when it is made, to find its own split. No binary tree is built
//! and collapsed: the only allocations are the reference array and the BVH's own vectors.
//!
//! The references and the BVH's arrays live in [`PageVec`]s (2 MB pages where the kernel
//! gives them). References are 32 bytes (box corners, the triangle's index in the lower corner's fourth
//! lane), so a pass over them moves two thirds of the bytes of a three-vector layout.

use glam::{Vec3, Vec3A, Vec4};
use rayon::prelude::*;

use super::bvh::{
    leaf_ref, node_ref, Bvh, ChildRef, Node, EMPTY, LEAF_BIT, MAX_LEAF, MAX_TRIANGLES, PACKET,
    WIDTH,
};
use super::bvh_pages::PageVec;
use super::triangle::{self, Tri4};
use crate::error::{Error, Result};

/// Subsets this small always become a leaf (one packet).
const MIN_LEAF: usize = 4;
/// Most SAH bins per axis; small subsets use fewer ([`bins_for`]).
const BINS: usize = 16;
/// Cost of a node visit relative to one packet test.
const TRAVERSAL_COST: f32 = 1.0;
/// Nodes over more triangles than this build their children on several threads (when the
/// pool has more than one).
const PARALLEL_MIN: usize = 4096;
/// Levels split by SAH; below them, subsets are halved at the median, so no path is deeper
/// than `SAH_DEPTH + 27` binary splits (triangle indices have 27 bits).
pub(super) const SAH_DEPTH: usize = 48;

/// Packets a leaf of `n` triangles needs: the SAH's leaf cost.
#[inline]
pub(super) fn packets(n: u32) -> f32 {
    n.div_ceil(PACKET as u32) as f32
}

/// Bins for a subset of `n` triangles (Embree's rule): a few bins resolve a small subset as
/// well as many, and the sweep over them is the fixed cost of every split.
#[inline]
fn bins_for(n: usize) -> usize {
    (4 + n / 20).min(BINS)
}

/// The fourth lane of a reference's lower corner holds `ID_BASE + index` as bits: the float
/// 1.0 and up, a normal number for every index below 2^30, so no arithmetic on that lane
/// meets a subnormal (which costs a microcode assist on x86).
const ID_BASE: u32 = 0x3f80_0000;

/// A triangle's box while building (Embree's `PrimRef`): the upper corner's fourth lane is
/// the negated lower one's, so the doubled centroid's fourth lane is exactly zero.
#[derive(Clone, Copy)]
#[repr(C, align(32))]
struct PrimRef {
    lo: Vec4,
    hi: Vec4,
}

impl PrimRef {
    #[inline]
    fn new(lo: Vec3A, hi: Vec3A, id: u32) -> PrimRef {
        let w = f32::from_bits(ID_BASE + id);
        PrimRef {
            lo: lo.extend(w),
            hi: hi.extend(-w),
        }
    }
    #[inline]
    fn lo(&self) -> Vec3A {
        Vec3A::from_vec4(self.lo)
    }
    #[inline]
    fn hi(&self) -> Vec3A {
        Vec3A::from_vec4(self.hi)
    }
    #[inline]
    fn id(&self) -> u32 {
        self.lo.w.to_bits() - ID_BASE
    }
    /// Twice the box centre (the factor cancels in binning).
    #[inline]
    fn centroid2(&self) -> Vec3A {
        Vec3A::from_vec4(self.lo + self.hi)
    }
}

/// A box of the build, with SIMD-friendly corners.
#[derive(Clone, Copy)]
struct Box3 {
    lo: Vec3A,
    hi: Vec3A,
}

impl Box3 {
    const EMPTY: Box3 = Box3 {
        lo: Vec3A::splat(f32::INFINITY),
        hi: Vec3A::splat(f32::NEG_INFINITY),
    };
    #[inline]
    fn grow(&mut self, lo: Vec3A, hi: Vec3A) {
        self.lo = self.lo.min(lo);
        self.hi = self.hi.max(hi);
    }
    #[inline]
    fn union(self, o: Box3) -> Box3 {
        Box3 {
            lo: self.lo.min(o.lo),
            hi: self.hi.max(o.hi),
        }
    }
    #[inline]
    fn area(&self) -> f32 {
        let e = (self.hi - self.lo).max(Vec3A::ZERO);
        2.0 * (e.x * e.y + e.y * e.z + e.z * e.x)
    }
}

/// How a subset is to be split, decided when it is made.
#[derive(Clone, Copy)]
enum Plan {
    Leaf,
    /// By the binned SAH split.
    Sah(Split),
    /// At the median centroid of the widest axis (no useful SAH split: coincident
    /// centroids, or below [`SAH_DEPTH`]).
    Median,
}

/// A subset of the references: `refs[start..start + len]` of its node's slice.
#[derive(Clone, Copy)]
struct Subset {
    start: usize,
    len: usize,
    depth: usize,
    bounds: Box3,
    /// Bounds of the (doubled) centroids.
    centroids: Box3,
    area: f32,
    plan: Plan,
}

impl Subset {
    /// The subset `refs` at `start` of its node's slice, with its bounds and centroid
    /// bounds (handed down from the parent's split), binned to plan its own split.
    fn new(refs: &[PrimRef], start: usize, depth: usize, bounds: Box3, centroids: Box3) -> Subset {
        let len = refs.len();
        let area = bounds.area();
        let plan = if len <= MIN_LEAF {
            Plan::Leaf
        } else {
            let split = if depth < SAH_DEPTH {
                best_split(refs, &centroids, area)
            } else {
                None
            };
            match split {
                Some(s) if s.cost >= packets(len as u32) && len <= MAX_LEAF => Plan::Leaf,
                Some(s) => Plan::Sah(s),
                None if len <= MAX_LEAF => Plan::Leaf,
                None => Plan::Median,
            }
        };
        Subset {
            start,
            len,
            depth,
            bounds,
            centroids,
            area,
            plan,
        }
    }

    fn splits(&self) -> bool {
        !matches!(self.plan, Plan::Leaf)
    }
}

/// The last of the subsets of largest area that split, if any; by selects, not branches
/// (which child is widest is data dependent).
fn widest(slots: &[Subset]) -> Option<usize> {
    let (mut found, mut at, mut area) = (false, 0, 0.0);
    for (i, c) in slots.iter().enumerate() {
        // Areas are never negative or NaN, so `>=` orders them as `total_cmp` would.
        let take = c.splits() & (!found | (c.area >= area));
        at = if take { i } else { at };
        area = if take { c.area } else { area };
        found |= take;
    }
    found.then_some(at)
}

/// Split `s` (of `refs`, its node's slice) as planned: its references are partitioned in
/// place and both sides binned, on two threads when `parallel` and the subset is large.
fn split(refs: &mut [PrimRef], s: &Subset, parallel: bool) -> (Subset, Subset) {
    let mine = &mut refs[s.start..s.start + s.len];
    let (mid, (lb, lc), (rb, rc)) = match s.plan {
        Plan::Sah(sp) => {
            let nb = bins_for(s.len);
            let (lo, scale) = bin_params(&s.centroids, nb);
            let (lo, scale) = (lo[sp.axis], scale[sp.axis]);
            let (mid, cl, cr) = partition(mine, |c| bin_on(c[sp.axis], lo, scale, nb) <= sp.bin);
            // Binning and partitioning compute each bin alike, so both sides have the
            // triangles the sweep counted: never empty.
            debug_assert!(mid > 0 && mid < s.len);
            (mid, (sp.left, cl), (sp.right, cr))
        }
        Plan::Median | Plan::Leaf => {
            let axis = (s.centroids.hi - s.centroids.lo).max_position();
            let half = s.len / 2;
            mine.select_nth_unstable_by(half, |a, b| {
                a.centroid2()[axis].total_cmp(&b.centroid2()[axis])
            });
            (half, extents(&mine[..half]), extents(&mine[half..]))
        }
    };
    let (left, right) = mine.split_at(mid);
    let depth = s.depth + 1;
    let make_left = || Subset::new(left, s.start, depth, lb, lc);
    let make_right = || Subset::new(right, s.start + mid, depth, rb, rc);
    if parallel && s.len > PARALLEL_MIN {
        rayon::join(make_left, make_right)
    } else {
        (make_left(), make_right())
    }
}

impl Bvh {
    /// Whether a BVH can be built over `triangles` triangles: an error naming the limit
    /// where not.
    pub fn check_size(triangles: usize) -> Result<()> {
        if triangles > MAX_TRIANGLES {
            return Err(Error::new(format!(
                "{triangles} triangles: more than a BVH holds ({MAX_TRIANGLES} at most: its \
                 child references are 31-bit byte offsets)"
            )));
        }
        Ok(())
    }

    /// Build over `tris` (corner positions); hit indices refer to positions in `tris`.
    /// Uses the current rayon pool for large subtrees.
    ///
    /// # Panics
    /// Over more than [`MAX_TRIANGLES`] triangles, which callers refuse first
    /// ([`Bvh::check_size`]).
    pub fn build(tris: &[[Vec3; 3]]) -> Bvh {
        assert!(
            tris.len() <= MAX_TRIANGLES,
            "{} triangles: more than a BVH holds ({MAX_TRIANGLES})",
            tris.len()
        );
        // Degenerate triangles can never be hit: leave them out.
        let mut refs = PageVec::new();
        refs.reserve(tris.len());
        for (i, t) in tris.iter().enumerate() {
            if !triangle::is_degenerate(t) {
                let [a, b, c] = t.map(Vec3A::from);
                refs.push(PrimRef::new(a.min(b).min(c), a.max(b).max(c), i as u32));
            }
        }
        let mut bvh = Bvh::default();
        if !refs.is_empty() {
            let (bounds, centroids) = extents(&refs);
            let root = Subset::new(&refs, 0, 0, bounds, centroids);
            let parallel = rayon::current_num_threads() > 1;
            bvh.nodes.reserve(refs.len() / 8 + 1);
            bvh.tris.reserve(refs.len() / 2 + 2);
            // The room that empty slots name (`Bvh::leaf`).
            bvh.tris.push(Tri4::NO_HIT);
            bvh.root = bvh.subtree(&mut refs, tris, root, parallel);
        }
        bvh
    }

    /// Emit the subtree of `s`, which covers all of `refs`: its 8-wide nodes (depth first,
    /// parent before children) and its leaves as packets of `tris`; returns its ref.
    fn subtree(
        &mut self,
        refs: &mut [PrimRef],
        tris: &[[Vec3; 3]],
        s: Subset,
        parallel: bool,
    ) -> ChildRef {
        if !s.splits() {
            return self.emit_leaf(refs, tris);
        }
        // Split the child of largest area until there are eight or none splits (the slots
        // keep the order of their ranges in `refs`).
        let mut slots = [s; WIDTH];
        let mut len = 1;
        while len < WIDTH {
            let Some(i) = widest(&slots[..len]) else {
                break;
            };
            let (l, r) = split(refs, &slots[i], parallel);
            slots.copy_within(i + 1..len, i + 2);
            slots[i] = l;
            slots[i + 1] = r;
            len += 1;
        }
        let slots = &slots[..len];
        let mut node = Node::EMPTY;
        for (k, c) in slots.iter().enumerate() {
            node.set_box(k, c.bounds.lo, c.bounds.hi);
        }
        let index = self.nodes.len();
        self.nodes.push(node);
        // Each child's references, in slot order.
        let mut parts: [&mut [PrimRef]; WIDTH] = Default::default();
        let mut rest = refs;
        for (p, c) in parts.iter_mut().zip(slots) {
            let (mine, tail) = rest.split_at_mut(c.len);
            *p = mine;
            rest = tail;
        }
        let rebased = |c: &Subset| Subset { start: 0, ..*c };
        if parallel && s.len > PARALLEL_MIN {
            // Children built apart on the pool, then appended in slot order.
            let subs: Vec<(Bvh, ChildRef)> = parts[..len]
                .par_iter_mut()
                .zip(slots.par_iter())
                .map(|(p, c)| {
                    let mut sub = Bvh::default();
                    let root = sub.subtree(p, tris, rebased(c), true);
                    (sub, root)
                })
                .collect();
            for (k, (sub, root)) in subs.into_iter().enumerate() {
                node.child[k] = self.append(sub, root);
            }
        } else {
            for (k, (p, c)) in parts[..len].iter_mut().zip(slots).enumerate() {
                node.child[k] = self.subtree(p, tris, rebased(c), false);
            }
        }
        self.nodes[index].child = node.child;
        node_ref(index)
    }

    /// Append the nodes and packets of `sub`, whose root is `root`; returns the root's ref
    /// here.
    fn append(&mut self, sub: Bvh, root: ChildRef) -> ChildRef {
        // The byte offsets of `sub`'s first node and packet here.
        let nodes = node_ref(self.nodes.len());
        let packets = leaf_ref(self.tris.len(), 0) & !LEAF_BIT;
        let moved = |c: ChildRef| match c {
            EMPTY => EMPTY,
            c if c & LEAF_BIT != 0 => c + packets,
            c => c + nodes,
        };
        self.nodes.reserve(sub.nodes.len());
        for n in sub.nodes.iter() {
            self.nodes.push(Node {
                child: n.child.map(moved),
                ..*n
            });
        }
        self.tris.extend_from_slice(&sub.tris);
        moved(root)
    }

    /// Emit the leaf of `refs` as packets; returns its ref.
    fn emit_leaf(&mut self, refs: &[PrimRef], tris: &[[Vec3; 3]]) -> ChildRef {
        let packet = self.tris.len();
        // In index order, for the tie rule of `replaces`.
        let mut ids = [u32::MAX; MAX_LEAF];
        for (id, r) in ids.iter_mut().zip(refs) {
            *id = r.id();
        }
        sort_leaf(&mut ids);
        let ids = &ids[..refs.len()];
        let mut corners = [[Vec3::ZERO; 3]; MAX_LEAF];
        for (c, &id) in corners.iter_mut().zip(ids) {
            *c = tris[id as usize];
        }
        let (rooms, n) = Tri4::leaf(&corners[..ids.len()], ids);
        for room in &rooms[..n] {
            self.tris.push(*room);
        }
        leaf_ref(packet, refs.len())
    }

    /// The tree's SAH cost in units of one packet test, the measure the build minimises:
    /// each node's surface area times [`TRAVERSAL_COST`] plus each leaf's area times its
    /// packets, over the root's area (for statistics: a faster build must not raise it).
    pub fn sah_cost(&self) -> f64 {
        let area = |lo: [f32; 3], hi: [f32; 3]| {
            let e = [0, 1, 2].map(|a| f64::from((hi[a] - lo[a]).max(0.0)));
            2.0 * (e[0] * e[1] + e[1] * e[2] + e[2] * e[0])
        };
        let lane = |n: &Node, plane: usize, k: usize| n.b[plane][k / 4][k % 4];
        let node_area = |n: &Node| {
            let lo = [0, 1, 2].map(|a| {
                (0..WIDTH)
                    .map(|k| lane(n, 2 * a, k))
                    .fold(f32::INFINITY, f32::min)
            });
            let hi = [0, 1, 2].map(|a| {
                (0..WIDTH)
                    .map(|k| lane(n, 2 * a + 1, k))
                    .fold(f32::NEG_INFINITY, f32::max)
            });
            area(lo, hi)
        };
        if self.root & LEAF_BIT != 0 {
            return f64::from(packets(self.root & 15));
        }
        let mut cost = 0.0;
        for n in self.nodes.iter() {
            cost += node_area(n) * f64::from(TRAVERSAL_COST);
            for (k, &c) in n.child.iter().enumerate() {
                if c & LEAF_BIT != 0 && c != EMPTY {
                    let lo = [0, 1, 2].map(|a| lane(n, 2 * a, k));
                    let hi = [0, 1, 2].map(|a| lane(n, 2 * a + 1, k));
                    cost += area(lo, hi) * f64::from(packets(c & 15));
                }
            }
        }
        // SAFETY: the root is a node (a leaf root returned above).
        cost / node_area(unsafe { self.node(self.root) }).max(f64::MIN_POSITIVE)
    }
}

/// Sort a leaf's indices (padded with `u32::MAX`) by a fixed network of 19
/// compare-exchanges, free of data-dependent branches: callgrind's branch simulation put
/// 14 % of the build's mispredictions in the insertion sort this replaces.
fn sort_leaf(ids: &mut [u32; MAX_LEAF]) {
    const NETWORK: [(usize, usize); 19] = [
        (0, 2),
        (1, 3),
        (4, 6),
        (5, 7),
        (0, 4),
        (1, 5),
        (2, 6),
        (3, 7),
        (0, 1),
        (2, 3),
        (4, 5),
        (6, 7),
        (2, 4),
        (3, 5),
        (1, 4),
        (3, 6),
        (1, 2),
        (3, 4),
        (5, 6),
    ];
    for (a, b) in NETWORK {
        let (x, y) = (ids[a], ids[b]);
        ids[a] = x.min(y);
        ids[b] = x.max(y);
    }
}

/// The bounds of `refs` and of their (doubled) centroids.
fn extents(refs: &[PrimRef]) -> (Box3, Box3) {
    let mut bounds = Box3::EMPTY;
    let mut centroids = Box3::EMPTY;
    for r in refs {
        bounds.grow(r.lo(), r.hi());
        let c = r.centroid2();
        centroids.grow(c, c);
    }
    (bounds, centroids)
}

/// Bin origin and scale (bins per unit) of each axis; scale 0 on a flat axis.
#[inline]
fn bin_params(centroids: &Box3, nb: usize) -> (Vec3A, Vec3A) {
    let ext = centroids.hi - centroids.lo;
    let scale = Vec3A::select(
        ext.cmpgt(Vec3A::ZERO),
        Vec3A::splat(nb as f32) / ext,
        Vec3A::ZERO,
    );
    (centroids.lo, scale)
}

/// The bin of a (doubled) centroid on each axis, in `0..nb` (`nb <= N`, a power of two).
/// Rounds `x - 0.5` to an integer by adding 2^23 instead of converting, which is exact and
/// branch-free.
#[inline]
fn bins_of<const N: usize>(c2: Vec3A, lo: Vec3A, scale: Vec3A, nb: usize) -> [usize; 3] {
    let top = Vec3A::splat((nb - 1) as f32);
    let k =
        ((c2 - lo) * scale - Vec3A::splat(0.5)).clamp(Vec3A::ZERO, top) + Vec3A::splat(8_388_608.0);
    k.to_array()
        .map(|f| (f.to_bits() & (N as u32 - 1)) as usize)
}

/// [`bins_of`] on one axis, by the same operations in the same order, so partitioning puts
/// each triangle on the side binning counted it.
#[inline]
fn bin_on(c2: f32, lo: f32, scale: f32, nb: usize) -> usize {
    let k = ((c2 - lo) * scale - 0.5).max(0.0).min((nb - 1) as f32) + 8_388_608.0;
    (k.to_bits() & (BINS as u32 - 1)) as usize
}

/// A split of a subset: bins `0..=bin` on `axis` go left.
#[derive(Clone, Copy)]
struct Split {
    axis: usize,
    bin: usize,
    /// SAH cost in units of one packet test.
    cost: f32,
    /// Bounds of the two sides.
    left: Box3,
    right: Box3,
}

/// The best split's axis, bin and cost while the sweeps run (its boxes are gathered once
/// at the end, not copied at every improvement).
#[derive(Clone, Copy)]
struct Candidate {
    axis: usize,
    bin: usize,
    cost: f32,
}

/// The best binned SAH split over all three axes, in bin arrays no larger than the subset's
/// bin count needs: setting up sixteen empty bins per axis cost a small subset more than
/// binning its triangles.
fn best_split(refs: &[PrimRef], centroids: &Box3, area: f32) -> Option<Split> {
    match bins_for(refs.len()) {
        ..=4 => best_split_in::<4>(refs, centroids, area),
        5..=8 => best_split_in::<8>(refs, centroids, area),
        _ => best_split_in::<BINS>(refs, centroids, area),
    }
}

/// [`best_split`] with arrays of `N` bins, at least [`bins_for`] the subset.
fn best_split_in<const N: usize>(refs: &[PrimRef], centroids: &Box3, area: f32) -> Option<Split> {
    let nb = bins_for(refs.len());
    debug_assert!(nb <= N);
    let (lo, scale) = bin_params(centroids, nb);
    let mut bounds = [[Box3::EMPTY; N]; 3];
    let mut counts = [[0u32; N]; 3];
    for r in refs {
        let k = bins_of::<N>(r.centroid2(), lo, scale, nb);
        let (rlo, rhi) = (r.lo(), r.hi());
        for axis in 0..3 {
            let b = k[axis];
            bounds[axis][b].grow(rlo, rhi);
            counts[axis][b] += 1;
        }
    }
    // The best split so far, updated by selects rather than branches: which bin wins is
    // data dependent, so a branch there is often mispredicted.
    let mut found = false;
    let mut best = Candidate {
        axis: 0,
        bin: 0,
        cost: f32::INFINITY,
    };
    let inv_area = 1.0 / area.max(f32::MIN_POSITIVE);
    for axis in 0..3 {
        if scale[axis] == 0.0 {
            continue;
        }
        let (bounds, counts) = (&bounds[axis], &counts[axis]);
        // Sweep from the right to get each suffix's area times count.
        let mut right = [0f32; N];
        let (mut acc, mut count) = (Box3::EMPTY, 0u32);
        for i in (1..nb).rev() {
            acc = acc.union(bounds[i]);
            count += counts[i];
            right[i] = if count == 0 {
                f32::NAN
            } else {
                acc.area() * packets(count)
            };
        }
        let (mut acc, mut count) = (Box3::EMPTY, 0u32);
        for i in 0..nb - 1 {
            acc = acc.union(bounds[i]);
            count += counts[i];
            // NaN (an empty right side) never compares less.
            let cost = TRAVERSAL_COST + (acc.area() * packets(count) + right[i + 1]) * inv_area;
            let take = (count > 0) & (!found | (cost < best.cost));
            best = if take {
                Candidate { axis, bin: i, cost }
            } else {
                best
            };
            found |= take;
        }
    }
    found.then_some(best).map(|Candidate { axis, bin, cost }| {
        let side = |bins: &[Box3]| bins.iter().fold(Box3::EMPTY, |a, &b| a.union(b));
        Split {
            axis,
            bin,
            cost,
            left: side(&bounds[axis][..=bin]),
            right: side(&bounds[axis][bin + 1..nb]),
        }
    })
}

/// Move the references whose (doubled) centroid `left` accepts to the front, from both ends
/// (each is read once and only misplaced pairs are swapped: Hoare's scheme); returns how
/// many there are and the centroid bounds of the two sides.
fn partition(refs: &mut [PrimRef], left: impl Fn(Vec3A) -> bool) -> (usize, Box3, Box3) {
    let (mut cl, mut cr) = (Box3::EMPTY, Box3::EMPTY);
    let (mut i, mut j) = (0, refs.len());
    loop {
        while i < j {
            let c = refs[i].centroid2();
            if !left(c) {
                break;
            }
            cl.grow(c, c);
            i += 1;
        }
        while i < j {
            let c = refs[j - 1].centroid2();
            if left(c) {
                break;
            }
            cr.grow(c, c);
            j -= 1;
        }
        if i == j {
            return (i, cl, cr);
        }
        // refs[i] goes right and refs[j - 1] left, with j - 1 > i.
        refs.swap(i, j - 1);
        let (a, b) = (refs[i].centroid2(), refs[j - 1].centroid2());
        cl.grow(a, a);
        cr.grow(b, b);
        i += 1;
        j -= 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A reference keeps its triangle's index and box, and its centroid's fourth lane is
    /// zero (no subnormal or other stray value enters the binning arithmetic).
    #[test]
    fn a_reference_round_trips_its_index() {
        for id in [0u32, 1, 12345, (1 << 27) - 1] {
            let r = PrimRef::new(Vec3A::new(-1.0, 2.0, 3.0), Vec3A::new(4.0, 5.0, 6.5), id);
            assert_eq!(r.id(), id);
            assert_eq!(r.lo(), Vec3A::new(-1.0, 2.0, 3.0));
            assert_eq!(r.hi(), Vec3A::new(4.0, 5.0, 6.5));
            assert_eq!((r.lo + r.hi).w, 0.0);
            assert!(r.lo.w.is_normal());
        }
    }

    /// Partitioning puts exactly the accepted references first, with each side's centroid
    /// bounds, whatever the order they came in.
    #[test]
    fn partition_splits_by_the_predicate() {
        let mut rng = crate::accel::bench::SplitMix64(7);
        for n in [0usize, 1, 2, 3, 10, 57] {
            let mut refs: Vec<PrimRef> = (0..n as u32)
                .map(|i| {
                    let lo = Vec3A::new(rng.next_f32(), rng.next_f32(), rng.next_f32());
                    PrimRef::new(lo, lo + Vec3A::splat(0.1), i)
                })
                .collect();
            let left = |c: Vec3A| c.x < 1.0;
            let want = refs.iter().filter(|r| left(r.centroid2())).count();
            let (mid, cl, cr) = partition(&mut refs, left);
            assert_eq!(mid, want);
            assert!(refs[..mid].iter().all(|r| left(r.centroid2())));
            assert!(refs[mid..].iter().all(|r| !left(r.centroid2())));
            let mut ids: Vec<u32> = refs.iter().map(PrimRef::id).collect();
            ids.sort_unstable();
            assert_eq!(ids, (0..n as u32).collect::<Vec<_>>());
            let (_, el) = extents(&refs[..mid]);
            let (_, er) = extents(&refs[mid..]);
            assert_eq!((cl.lo, cl.hi), (el.lo, el.hi));
            assert_eq!((cr.lo, cr.hi), (er.lo, er.hi));
        }
    }

    /// Binning one axis gives the bin binning all three does, for centroids across and
    /// beyond the range and at every bin count.
    #[test]
    fn one_axis_bins_as_three() {
        let mut rng = crate::accel::bench::SplitMix64(11);
        for nb in 4..=BINS {
            let lo = Vec3A::new(-1.0, 0.25, 3.0);
            let scale = Vec3A::new(nb as f32 / 2.0, nb as f32 / 0.5, 0.0);
            for _ in 0..500 {
                let c = Vec3A::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 4.0 - 1.5;
                let k = bins_of::<BINS>(c, lo, scale, nb);
                for axis in 0..3 {
                    assert_eq!(k[axis], bin_on(c[axis], lo[axis], scale[axis], nb));
                    assert!(k[axis] < nb);
                }
            }
        }
    }

    /// The network sorts every sequence of zeros and ones (so, by the zero-one principle,
    /// every sequence) and keeps the padding last.
    #[test]
    fn the_leaf_network_sorts() {
        for bits in 0u32..256 {
            let mut v: [u32; MAX_LEAF] = std::array::from_fn(|i| bits >> i & 1);
            let mut want = v;
            want.sort_unstable();
            sort_leaf(&mut v);
            assert_eq!(v, want, "{bits:08b}");
        }
        let mut v = [9, 3, 7, u32::MAX, u32::MAX, u32::MAX, u32::MAX, u32::MAX];
        sort_leaf(&mut v);
        assert_eq!(v[..3], [3, 7, 9]);
    }

    /// Two threads build the tree one thread builds, node for node and packet for packet
    /// (subtrees built apart are appended in slot order).
    #[test]
    fn two_threads_build_the_one_thread_tree() {
        let mesh = crate::mesh::load("builtin:icosphere:5").unwrap();
        let tris = crate::accel::bench::corners(&mesh);
        assert!(tris.len() > 4 * PARALLEL_MIN);
        let build = |threads| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| Bvh::build(&tris))
        };
        let (one, two) = (build(1), build(2));
        assert_eq!(one.root, two.root);
        assert_eq!(one.nodes.len(), two.nodes.len());
        for (a, b) in one.nodes.iter().zip(two.nodes.iter()) {
            assert_eq!((a.b, a.child), (b.b, b.child));
        }
        assert_eq!(one.tris.len(), two.tris.len());
        assert!(one.tris.iter().zip(two.tris.iter()).all(|(a, b)| a == b));
    }

    /// A tree of one leaf costs its packets; a larger tree costs at least one node visit
    /// more than a packet.
    #[test]
    fn the_sah_cost_counts_packets_and_visits() {
        let tri = |x: f32| {
            [
                Vec3::new(x, 0.0, 0.0),
                Vec3::new(x + 1.0, 0.0, 0.0),
                Vec3::new(x, 1.0, 0.0),
            ]
        };
        let three: Vec<_> = (0..3).map(|i| tri(i as f32)).collect();
        assert_eq!(Bvh::build(&three).sah_cost(), 1.0);
        let many: Vec<_> = (0..64).map(|i| tri(i as f32 * 2.0)).collect();
        let cost = Bvh::build(&many).sah_cost();
        assert!(cost > 2.0 && cost < 64.0, "{cost}");
    }
}
