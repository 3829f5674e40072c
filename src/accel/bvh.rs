//! A bounding volume hierarchy over triangles: binned SAH build (16 bins on each axis),
//! nodes flattened to 32 bytes in depth-first order (left child follows its parent), and a
//! distance-ordered traversal that visits the nearer child first and skips subtrees that
//! start beyond the closest hit so far.

use glam::{Vec3, Vec3A};

use super::triangle::{self, RayPre};
use super::{Counters, Hit, Intersect, Ray};
use crate::geometry::{gamma, Aabb};

/// Most triangles a leaf may hold.
const MAX_LEAF: usize = 8;
/// SAH bins per axis.
const BINS: usize = 16;
/// Cost of a node visit (two box tests) relative to one triangle test.
const TRAVERSAL_COST: f32 = 1.0;

/// A flattened node: an interior node's left child is the next node and `payload` the
/// right child; a leaf (`count > 0`) holds triangles `payload..payload + count`.
#[derive(Debug, Clone, Copy, Default)]
#[repr(C, align(32))]
struct Node {
    min: [f32; 3],
    payload: u32,
    max: [f32; 3],
    count: u32,
}

/// The BVH, holding its own copy of the triangles in leaf order for locality.
#[derive(Debug, Clone, Default)]
pub struct Bvh {
    nodes: Vec<Node>,
    /// Triangle corners in leaf order.
    tris: Vec<[Vec3; 3]>,
    /// The caller's index of each triangle in leaf order.
    ids: Vec<u32>,
}

#[derive(Clone, Copy)]
struct PrimRef {
    bounds: Aabb,
    centroid: Vec3,
    id: u32,
}

impl Bvh {
    /// Build over `tris` (corner positions); hit indices refer to positions in `tris`.
    pub fn build(tris: &[[Vec3; 3]]) -> Bvh {
        let mut refs: Vec<PrimRef> = tris
            .iter()
            .enumerate()
            .map(|(i, t)| {
                let bounds = Aabb::from_points(t);
                PrimRef {
                    bounds,
                    centroid: bounds.centre(),
                    id: i as u32,
                }
            })
            .collect();
        let mut bvh = Bvh {
            nodes: Vec::with_capacity(2 * tris.len() / MAX_LEAF.min(2) + 1),
            ..Default::default()
        };
        if !refs.is_empty() {
            bvh.build_node(&mut refs, 0);
        }
        bvh.nodes.shrink_to_fit();
        bvh.tris = refs.iter().map(|r| tris[r.id as usize]).collect();
        bvh.ids = refs.iter().map(|r| r.id).collect();
        bvh
    }

    /// Number of nodes (for statistics).
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// Build the subtree over `refs`, which start at `first` in the final triangle order.
    fn build_node(&mut self, refs: &mut [PrimRef], first: usize) -> usize {
        let index = self.nodes.len();
        self.nodes.push(Node::default());
        let bounds = refs.iter().fold(Aabb::EMPTY, |b, r| b.union(r.bounds));
        let leaf = |count: usize| Node {
            min: bounds.min.to_array(),
            max: bounds.max.to_array(),
            payload: first as u32,
            count: count as u32,
        };
        if refs.len() <= 2 {
            self.nodes[index] = leaf(refs.len());
            return index;
        }
        let centroids = refs
            .iter()
            .fold(Aabb::EMPTY, |b, r| b.grow_point(r.centroid));
        let mid = match best_split(refs, &centroids, bounds.surface_area()) {
            Some((axis, bin, cost)) => {
                if cost >= refs.len() as f32 && refs.len() <= MAX_LEAF {
                    self.nodes[index] = leaf(refs.len());
                    return index;
                }
                let (lo, ext) = (centroids.min[axis], centroids.extent()[axis]);
                partition(refs, |r| bin_of(r.centroid[axis], lo, ext) <= bin)
            }
            None => 0,
        };
        let mid = if mid == 0 || mid == refs.len() {
            if refs.len() <= MAX_LEAF {
                self.nodes[index] = leaf(refs.len());
                return index;
            }
            // No useful SAH split (coincident centroids): halve along the widest axis.
            let axis = centroids.extent().max_position();
            let half = refs.len() / 2;
            refs.select_nth_unstable_by(half, |a, b| a.centroid[axis].total_cmp(&b.centroid[axis]));
            half
        } else {
            mid
        };
        let (left, right) = refs.split_at_mut(mid);
        self.build_node(left, first);
        let right_index = self.build_node(right, first + mid);
        self.nodes[index] = Node {
            min: bounds.min.to_array(),
            max: bounds.max.to_array(),
            payload: right_index as u32,
            count: 0,
        };
        index
    }

    /// Closest hit or any hit, by one traversal loop.
    #[inline]
    fn traverse<const ANY: bool>(
        &self,
        ray: &Ray,
        mut t_max: f32,
        counters: &mut Counters,
    ) -> Option<Hit> {
        if self.nodes.is_empty() {
            return None;
        }
        let pre = RayPre::new(ray);
        let o = Vec3A::from(ray.o);
        // A zero direction component would give 0 * inf = NaN in the slab test; a tiny one
        // gives the same answer without it.
        let safe = |d: f32| {
            if d == 0.0 {
                f32::MIN_POSITIVE.copysign(d)
            } else {
                d
            }
        };
        let inv = Vec3A::new(
            1.0 / safe(ray.d.x),
            1.0 / safe(ray.d.y),
            1.0 / safe(ray.d.z),
        );
        // pbrt's conservative slab test: widen the exit distance by its rounding error.
        let widen = 1.0 + 2.0 * gamma(3);
        let slab = |n: &Node, t_max: f32| -> f32 {
            let t0 = (Vec3A::from_array(n.min) - o) * inv;
            let t1 = (Vec3A::from_array(n.max) - o) * inv;
            let near = t0.min(t1).max_element().max(0.0);
            let far = t0.max(t1).min_element().min(t_max) * widen;
            if near <= far {
                near
            } else {
                f32::INFINITY
            }
        };
        let mut hit: Option<Hit> = None;
        counters.box_tests += 1;
        if slab(&self.nodes[0], t_max) == f32::INFINITY {
            return None;
        }
        let mut stack = [(0u32, 0f32); 64];
        let mut sp = 0usize;
        let mut node = 0usize;
        loop {
            let n = &self.nodes[node];
            if n.count > 0 {
                let start = n.payload as usize;
                for i in start..start + n.count as usize {
                    counters.triangle_tests += 1;
                    if let Some((t, b)) = triangle::intersect(&pre, &self.tris[i], t_max) {
                        t_max = t;
                        hit = Some(Hit {
                            t,
                            tri: self.ids[i],
                            b,
                        });
                        if ANY {
                            return hit;
                        }
                    }
                }
            } else {
                let (l, r) = (node + 1, n.payload as usize);
                counters.box_tests += 2;
                let tl = slab(&self.nodes[l], t_max);
                let tr = slab(&self.nodes[r], t_max);
                let (near, far, t_far) = if tl <= tr { (l, r, tr) } else { (r, l, tl) };
                if tl.min(tr) != f32::INFINITY {
                    if t_far != f32::INFINITY {
                        stack[sp] = (far as u32, t_far);
                        sp += 1;
                    }
                    node = near;
                    continue;
                }
            }
            // Pop the next subtree that can still hold a closer hit.
            loop {
                if sp == 0 {
                    return hit;
                }
                sp -= 1;
                let (next, t_entry) = stack[sp];
                if t_entry <= t_max {
                    node = next as usize;
                    break;
                }
            }
        }
    }
}

impl Intersect for Bvh {
    #[inline]
    fn intersect(&self, ray: &Ray, t_max: f32, counters: &mut Counters) -> Option<Hit> {
        self.traverse::<false>(ray, t_max, counters)
    }

    #[inline]
    fn occluded(&self, ray: &Ray, t_max: f32, counters: &mut Counters) -> bool {
        self.traverse::<true>(ray, t_max, counters).is_some()
    }

    fn heap_bytes(&self) -> usize {
        self.nodes.capacity() * std::mem::size_of::<Node>()
            + self.tris.capacity() * 36
            + self.ids.capacity() * 4
    }
}

#[inline]
fn bin_of(c: f32, lo: f32, extent: f32) -> usize {
    (((c - lo) / extent * BINS as f32) as usize).min(BINS - 1)
}

/// The best binned SAH split over all three axes: (axis, last bin of the left side, cost
/// in units of one triangle test).
fn best_split(refs: &[PrimRef], centroids: &Aabb, area: f32) -> Option<(usize, usize, f32)> {
    let ext = centroids.extent();
    let mut best: Option<(usize, usize, f32)> = None;
    for axis in 0..3 {
        if ext[axis] <= 0.0 {
            continue;
        }
        let mut bins = [(Aabb::EMPTY, 0usize); BINS];
        for r in refs {
            let b = bin_of(r.centroid[axis], centroids.min[axis], ext[axis]);
            bins[b].0 = bins[b].0.union(r.bounds);
            bins[b].1 += 1;
        }
        // Sweep from the right to get each suffix's area and count.
        let mut right = [(0f32, 0usize); BINS];
        let (mut acc, mut count) = (Aabb::EMPTY, 0);
        for i in (1..BINS).rev() {
            acc = acc.union(bins[i].0);
            count += bins[i].1;
            right[i] = (acc.surface_area(), count);
        }
        let (mut acc, mut count) = (Aabb::EMPTY, 0);
        for i in 0..BINS - 1 {
            acc = acc.union(bins[i].0);
            count += bins[i].1;
            let (ra, rc) = right[i + 1];
            if count == 0 || rc == 0 {
                continue;
            }
            let cost = TRAVERSAL_COST
                + (acc.surface_area() * count as f32 + ra * rc as f32)
                    / area.max(f32::MIN_POSITIVE);
            if best.is_none_or(|b| cost < b.2) {
                best = Some((axis, i, cost));
            }
        }
    }
    best
}

/// Move the elements satisfying `left` to the front; returns how many there are.
fn partition(refs: &mut [PrimRef], left: impl Fn(&PrimRef) -> bool) -> usize {
    let mut i = 0;
    for j in 0..refs.len() {
        if left(&refs[j]) {
            refs.swap(i, j);
            i += 1;
        }
    }
    i
}
