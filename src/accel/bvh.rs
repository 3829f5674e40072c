//! A bounding volume hierarchy over triangles, 8-wide, built by binned SAH
//! ([`super::bvh_build`]): each node holds its eight children's boxes in structure-of-arrays
//! form, so one ray tests all eight with a few SIMD operations (one 256-bit operation per
//! step with AVX2, two four-lane halves of glam's `Vec4` otherwise: SSE on
//! x86-64, scalar elsewhere). Traversal visits the nearest hit child first and skips
//! subtrees that start beyond the closest hit so far.
//!
//! Leaves hold packets of four triangles transposed across SIMD lanes, with their indices,
//! in rooms of 160 bytes ([`Tri4`]; a leaf of two with their rows interleaved: [`Leaf`]),
//! tested together by the vectorised watertight test; the SAH counts leaf cost in packets.
//! A single ray tests a leaf's two packets at once in eight lanes on the AVX2 and AVX-512
//! kernels ([`triangle::intersect_leaf`]). The traversal is compiled three times, for
//! baseline x86-64 (SSE2), for AVX2 and for AVX-512 (the AVX2 code with 32 registers; the
//! packets' leaves in 512-bit lanes), and the BVH picks the widest the CPU runs
//! ([`Kernel::best`]); all give the same answers bit for bit (no FMA: the operations and
//! their rounding are the same, only the encoding differs).

use std::mem::MaybeUninit;

use glam::{Vec3, Vec3A, Vec4};

use super::bvh_build::SAH_DEPTH;
use super::bvh_pages::PageVec;
#[cfg(target_arch = "x86_64")]
use super::lanes::Lanes8;
use super::lanes::{splat3, Lanes};
use super::triangle::{self, Leaf, RayLanes, RayPre, Tri4};
use super::{Counters, Hit, Intersect, Ray};
use crate::error::{Error, Result};
use crate::geometry::gamma;

/// Triangles per leaf packet.
pub(super) const PACKET: usize = 4;
/// Most triangles a leaf holds: two packets, which the AVX2 kernel tests in one
/// eight-lane operation, so a single ray's leaf visit is one test with no loop (the
/// builder makes no larger leaf; [`leaf_ref`] checks it).
pub(super) const MAX_LEAF: usize = 2 * PACKET;
/// Traversal stack entries: at most `WIDTH - 1` per level, and no path is deeper than
/// `SAH_DEPTH + 28` levels.
pub(super) const STACK: usize = (WIDTH - 1) * (SAH_DEPTH + 28) + WIDTH;

/// pbrt's conservative slab test: the exit distance is widened by its rounding error.
///
/// pbrt rounds four times on the way to a widened exit distance: `1 / d`, `b - o`, their
/// product, and the product with `WIDEN`. The traversal instead multiplies the inverse
/// direction by `WIDEN` once per ray ([`widened`]) and the exit planes' `b - o` by that:
/// again four roundings, each of relative error at most `u = 2^-24` (the sign of `b - o`
/// is exact), so the computed exit is at least `(1 - u)^4 (1 + 2 gamma(3))` times the exact
/// one, which is more than once. It stays an upper bound, and the multiply leaves the
/// chain from a node's load to its hit mask. The range limit is widened alike (`t_max *
/// WIDEN`, as before), so a box entered exactly at the closest hit so far is still visited
/// despite the rounding of its entry distance.
pub(super) const WIDEN: f32 = 1.0 + 2.0 * gamma(3);

/// The inverse direction that the exit planes are multiplied by (see [`WIDEN`]).
#[inline(always)]
pub(super) fn widened(inv: Vec3A) -> Vec3A {
    inv * WIDEN
}

/// pbrt's conservative slab test in lanes: the distances at which the ray enters each
/// lane's box (its `near` and `far` planes per axis; `o`, `inv` and [`widened`] `inv_far`
/// the ray's, per lane) and the mask of the boxes entered no later than `t_max` (already
/// widened by [`WIDEN`]). The minima and maxima are taken as pairs then joined, which
/// shortens the chain of dependent operations by one on each side; they are exact, and an
/// operand that is NaN (0 * inf) drops out of them as it did in a chain, since `max` and
/// `min` return their second operand then. The AVX2 kernel's [`Slabs8`] computes the same
/// values on eight lanes (by the operations its doc gives); the lanes may hold one ray and several
/// boxes or several rays and one box (the packets' leaves).
#[inline(always)]
pub(super) fn slab<L: Lanes>(
    near: [L; 3],
    far: [L; 3],
    o: &[L; 3],
    inv: &[L; 3],
    inv_far: &[L; 3],
    t_max: L,
) -> (L, u32) {
    let zero = L::splat(0.0);
    let enter = ((near[0] - o[0]) * inv[0])
        .max((near[1] - o[1]) * inv[1])
        .max(((near[2] - o[2]) * inv[2]).max(zero));
    let leave = ((far[0] - o[0]) * inv_far[0])
        .min((far[1] - o[1]) * inv_far[1])
        .min(((far[2] - o[2]) * inv_far[2]).min(t_max));
    (enter, L::bitmask(enter.cmple(leave)))
}

/// A child reference. An interior node: its byte offset in [`Bvh::nodes`]. A leaf (top
/// bit set): its first room's byte offset in [`Bvh::tris`] (bits 4..31; a room is a
/// multiple of 16 bytes) and its triangle count (bits 0..4); count zero is an empty slot.
/// Byte offsets, so a visit adds the reference to the array's address: no multiply on the
/// chain of dependent loads from one node to the next, nor in the prefetch of the next.
pub(super) type ChildRef = u32;
pub(super) const LEAF_BIT: u32 = 1 << 31;
pub(super) const EMPTY: ChildRef = LEAF_BIT;
/// The bits of a leaf ref that hold its first packet's byte offset.
const LEAF_OFFSET: u32 = !LEAF_BIT & !15;
const _: () = assert!(std::mem::size_of::<Tri4>().is_multiple_of(16));
const _: () = assert!(std::mem::size_of::<Tri4>() <= std::mem::size_of::<Node>());

/// Most triangles a BVH is built over: as many leaves, rooms and nodes as that can take
/// have byte offsets below [`LEAF_BIT`] (a leaf may hold one triangle, and a node two
/// children; nodes are the larger, 224 bytes against a room's 160).
pub const MAX_TRIANGLES: usize = LEAF_BIT as usize / std::mem::size_of::<Node>();

/// The reference of node `index`.
#[inline]
pub(super) fn node_ref(index: usize) -> ChildRef {
    debug_assert!(index < MAX_TRIANGLES);
    (index * std::mem::size_of::<Node>()) as ChildRef
}

/// The reference of a leaf of `count` triangles from packet `first` on.
#[inline]
pub(super) fn leaf_ref(first: usize, count: usize) -> ChildRef {
    assert!(count <= MAX_LEAF && first < MAX_TRIANGLES);
    LEAF_BIT | (first * std::mem::size_of::<Tri4>()) as u32 | count as u32
}

/// A leaf ref's packet indices and triangle count.
#[inline(always)]
pub(super) fn leaf_packets(leaf: ChildRef) -> (std::ops::Range<usize>, usize) {
    let start = (leaf & LEAF_OFFSET) as usize / std::mem::size_of::<Tri4>();
    let count = (leaf & 15) as usize;
    (start..start + count.div_ceil(PACKET), count)
}

/// Children per node: eight, so AVX2 tests all their boxes with one 256-bit operation per
/// plane (Embree's BVH8); the baseline kernel tests them as two four-lane halves.
pub(super) const WIDTH: usize = 8;

/// An 8-wide node: `b[2 * axis]` holds the eight children's minima on `axis` (two four-lane
/// halves, contiguous), `b[2 * axis + 1]` their maxima. Empty slots have min = +inf,
/// max = -inf, which every ray misses whose slab test is not NaN on every axis.
#[derive(Debug, Clone, Copy)]
#[repr(C, align(32))]
pub(super) struct Node {
    pub(super) b: [[Vec4; 2]; 6],
    pub(super) child: [ChildRef; WIDTH],
}

/// Bytes of one plane (eight children's minima or maxima on one axis) of a [`Node`].
const PLANE_BYTES: usize = std::mem::size_of::<[Vec4; 2]>();

/// The byte offsets in a [`Node`] of each axis's near plane for a ray whose direction
/// components have the signs `neg` (1 where negative); the far plane is at `offset ^
/// PLANE_BYTES`. Offsets rather than indices, so a node visit adds them to the node's
/// address with no arithmetic of its own.
#[inline(always)]
fn near_planes(neg: [usize; 3]) -> [usize; 3] {
    // Masked to one bit, so every offset is that of a plane.
    [0, 1, 2].map(|a| (2 * a + (neg[a] & 1)) * PLANE_BYTES)
}

impl Node {
    /// A node of eight empty slots (see [`Node`]).
    pub(super) const EMPTY: Node = {
        let (lo, hi) = ([Vec4::INFINITY; 2], [Vec4::NEG_INFINITY; 2]);
        Node {
            b: [lo, hi, lo, hi, lo, hi],
            child: [EMPTY; WIDTH],
        }
    };

    /// Slot `k`'s box: minima `lo`, maxima `hi`.
    #[inline]
    pub(super) fn set_box(&mut self, k: usize, lo: Vec3A, hi: Vec3A) {
        for axis in 0..3 {
            self.b[2 * axis][k / 4][k % 4] = lo[axis];
            self.b[2 * axis + 1][k / 4][k % 4] = hi[axis];
        }
    }

    /// Plane `p` (`b[p]`, see [`Node`]) as eight floats, the eight slots in order, for
    /// lanes of any width.
    #[inline(always)]
    pub(super) fn plane_f32(&self, p: usize) -> &[f32; WIDTH] {
        // SAFETY: `[Vec4; 2]` is eight `f32`s in order (glam's `Vec4` is four `f32`s,
        // `repr(C)` or a transparent `__m128`), aligned at least as `f32`.
        unsafe { &*self.b[p].as_ptr().cast::<[f32; WIDTH]>() }
    }

    /// The plane at byte offset `off`, one of [`near_planes`]'s or its far plane.
    #[inline(always)]
    fn plane(&self, off: usize) -> &[Vec4; 2] {
        debug_assert!(off.is_multiple_of(PLANE_BYTES) && off < 6 * PLANE_BYTES);
        // SAFETY: `near_planes` makes each offset that of one of `b`'s six planes (and `^
        // PLANE_BYTES` flips between a near and a far plane of one axis); `b` is the first
        // field of the `repr(C)` node.
        unsafe {
            &*(self as *const Node)
                .cast::<u8>()
                .add(off)
                .cast::<[Vec4; 2]>()
        }
    }
}

/// A ray's slab test against a node's eight boxes, one implementation per kernel; each
/// lane's value is that of pbrt's conservative test ([`slab`]), so every kernel gives the
/// same entry distances and hits bit for bit.
pub(super) trait Slabs {
    /// The ray's origin and inverse direction; `neg` holds the signs of the direction
    /// (1 where negative), which pick each axis's near plane.
    fn new(o: Vec3A, inv: Vec3A, neg: [usize; 3]) -> Self;
    /// Test node `n`'s boxes against the range up to `t_max` and step down: the nearest
    /// hit child, with the other hit children pushed on `stack` as [`Stack::descend`]
    /// pushes them; `None` when none is hit.
    fn visit(&self, n: &Node, t_max: f32, stack: &mut Stack) -> Option<ChildRef>;

    /// The slab test of `ray`, for the triangle BVH and the patch BVH alike. A zero
    /// direction component would give 0 * inf = NaN in the slab test; a tiny one gives the
    /// same answer without it. One vector division, not three scalar ones (each lane rounds
    /// as the scalar division would).
    #[inline(always)]
    fn of_ray(ray: &Ray) -> Self
    where
        Self: Sized,
    {
        let d = Vec3A::from(ray.d);
        let d = Vec3A::select(
            d.cmpeq(Vec3A::ZERO),
            Vec3A::splat(f32::MIN_POSITIVE).copysign(d),
            d,
        );
        let inv = Vec3A::ONE / d;
        // The near plane per axis, chosen once by the direction's signs.
        let neg = inv.cmplt(Vec3A::ZERO);
        Self::new(
            Vec3A::from(ray.o),
            inv,
            [0, 1, 2].map(|a| neg.test(a) as usize),
        )
    }
}

/// The slab test in two four-lane halves (SSE2 on x86-64).
pub(super) struct Slabs4 {
    o: [Vec4; 3],
    inv: [Vec4; 3],
    inv_far: [Vec4; 3],
    near: [usize; 3],
}

impl Slabs for Slabs4 {
    #[inline(always)]
    fn new(o: Vec3A, inv: Vec3A, neg: [usize; 3]) -> Self {
        Slabs4 {
            o: splat3(o),
            inv: splat3(inv),
            inv_far: splat3(widened(inv)),
            near: near_planes(neg),
        }
    }

    #[inline(always)]
    fn visit(&self, n: &Node, t_max: f32, stack: &mut Stack) -> Option<ChildRef> {
        let (mask, t) = self.test(n, t_max);
        stack.descend(n, mask, t)
    }
}

impl Slabs4 {
    /// The mask of children whose box the ray enters no later than `t_max`, and the
    /// distances at which it enters them.
    #[inline(always)]
    fn test(&self, n: &Node, t_max: f32) -> (u32, [f32; WIDTH]) {
        let t_max = Vec4::splat(t_max * WIDEN);
        let mut mask = 0;
        let mut t = [0.0; WIDTH];
        for h in 0..2 {
            let near = self.near.map(|p| n.plane(p)[h]);
            let far = self.near.map(|p| n.plane(p ^ PLANE_BYTES)[h]);
            let (t_near, m) = slab(near, far, &self.o, &self.inv, &self.inv_far, t_max);
            mask |= m << (4 * h);
            t[4 * h..4 * h + 4].copy_from_slice(&t_near.to_array());
        }
        (mask, t)
    }
}

/// The slab test with one 256-bit operation per step; only inlined into AVX2 code.
///
/// It holds the negated inverse direction and computes each plane's `(o - b) * -inv`
/// rather than [`slab`]'s `(b - o) * inv`: with the plane `b` the second operand, its load
/// folds into the subtraction, which saves an instruction a plane. The two give the same
/// entry distances and masks bit for bit. Rounding to nearest is symmetric, so where `b !=
/// o` the difference is exactly negated and the negations cancel in the product. Where `b
/// == o` both differences are `+0`, so the product is a zero of the other sign; but a zero
/// only ever meets `max` with the `+0` at the end of the entry chain, which returns `+0`
/// for either, and the exit only meets `<=`, for which the zeros are equal. A NaN (`0 *
/// inf`) is x86's default NaN either way.
#[cfg(target_arch = "x86_64")]
pub(super) struct Slabs8 {
    o: [std::arch::x86_64::__m256; 3],
    neg_inv: [std::arch::x86_64::__m256; 3],
    neg_inv_far: [std::arch::x86_64::__m256; 3],
    near: [usize; 3],
}

#[cfg(target_arch = "x86_64")]
impl Slabs8 {
    /// The entry distances of the eight boxes and the mask vector of those entered no
    /// later than `t_max` (all ones in a hit slot): [`slab`]'s operations in its order.
    #[inline(always)]
    fn slab(&self, n: &Node, t_max: f32) -> (std::arch::x86_64::__m256, std::arch::x86_64::__m256) {
        use std::arch::x86_64::*;
        let [nx, ny, nz] = self.near;
        let (o, inv, inv_far) = (&self.o, &self.neg_inv, &self.neg_inv_far);
        // SAFETY: only called from the AVX2 and AVX-512 traversals, which run where the CPU has AVX2; the
        // planes are 32-byte aligned (`Node` is, and each plane is 32 bytes).
        unsafe {
            // A macro, not a closure: a closure lacks AVX and could keep the intrinsics
            // out of line.
            macro_rules! slab {
                ($p:expr, $a:expr, $inv:expr) => {
                    _mm256_mul_ps(
                        _mm256_sub_ps(o[$a], _mm256_load_ps(n.plane($p).as_ptr().cast::<f32>())),
                        $inv[$a],
                    )
                };
            }
            let near = _mm256_max_ps(
                _mm256_max_ps(slab!(nx, 0, inv), slab!(ny, 1, inv)),
                _mm256_max_ps(slab!(nz, 2, inv), _mm256_setzero_ps()),
            );
            let f = PLANE_BYTES;
            let far = _mm256_min_ps(
                _mm256_min_ps(slab!(nx ^ f, 0, inv_far), slab!(ny ^ f, 1, inv_far)),
                _mm256_min_ps(slab!(nz ^ f, 2, inv_far), _mm256_set1_ps(t_max * WIDEN)),
            );
            (near, _mm256_cmp_ps::<_CMP_LE_OS>(near, far))
        }
    }
}

#[cfg(target_arch = "x86_64")]
impl Slabs for Slabs8 {
    #[inline(always)]
    fn new(o: Vec3A, inv: Vec3A, neg: [usize; 3]) -> Self {
        use std::arch::x86_64::_mm256_set1_ps;
        let (neg_inv, neg_inv_far) = (-inv, -widened(inv));
        // SAFETY: only called from the AVX2 and AVX-512 traversals, which run where the CPU has AVX2.
        unsafe {
            Slabs8 {
                o: [
                    _mm256_set1_ps(o.x),
                    _mm256_set1_ps(o.y),
                    _mm256_set1_ps(o.z),
                ],
                neg_inv: [
                    _mm256_set1_ps(neg_inv.x),
                    _mm256_set1_ps(neg_inv.y),
                    _mm256_set1_ps(neg_inv.z),
                ],
                neg_inv_far: [
                    _mm256_set1_ps(neg_inv_far.x),
                    _mm256_set1_ps(neg_inv_far.y),
                    _mm256_set1_ps(neg_inv_far.z),
                ],
                near: near_planes(neg),
            }
        }
    }

    /// [`Stack::descend`] with the sort of three or more children in registers.
    #[inline(always)]
    fn visit(&self, n: &Node, t_max: f32, stack: &mut Stack) -> Option<ChildRef> {
        use std::arch::x86_64::*;
        // SAFETY: only called from the AVX2 and AVX-512 traversals, which run where the CPU has AVX2;
        // the builder fills all eight child slots of every node.
        unsafe {
            let (near, hit) = self.slab(n, t_max);
            let mask = _mm256_movemask_ps(hit) as u32;
            if mask == 0 {
                return None;
            }
            let first = mask.trailing_zeros() as usize;
            let rest = mask & (mask - 1);
            if rest == 0 {
                return Some(*n.child.get_unchecked(first));
            }
            if rest & (rest - 1) == 0 {
                let mut t = [0.0; WIDTH];
                _mm256_storeu_ps(t.as_mut_ptr(), near);
                return Some(stack.descend_two(n, first, rest.trailing_zeros() as usize, &t));
            }
            Some(stack.descend_sorted_avx2(n, mask.count_ones() as usize, hit, near))
        }
    }
}

/// Defines, inside `impl Bvh`, the methods `$avx2` and `$avx512`: the `#[inline(always)]`
/// method `$body` compiled for [`Kernel::Avx2`] and [`Kernel::Avx512`] (the one place that
/// names their target features), with the generic arguments `$targs`, or for AVX-512
/// `$wide` where given (code that runs only there). Callers must check
/// [`Kernel::is_supported`].
macro_rules! simd_kernels {
    ($avx2:ident, $avx512:ident: [$($generics:tt)*]
        $body:ident::<$($targs:tt),*>($($arg:ident: $ty:ty),*) $(-> $ret:ty)?) => {
        $crate::accel::bvh::simd_kernels!($avx2, $avx512: [$($generics)*]
            $body::<$($targs),*> | <$($targs),*>($($arg: $ty),*) $(-> $ret)?);
    };
    ($avx2:ident, $avx512:ident: [$($generics:tt)*]
        $body:ident::<$($targs:tt),*> | <$($wide:tt),*>($($arg:ident: $ty:ty),*)
        $(-> $ret:ty)?) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,bmi1,bmi2,lzcnt,popcnt")]
        unsafe fn $avx2<$($generics)*>(&self, $($arg: $ty),*) $(-> $ret)? {
            self.$body::<$($targs),*>($($arg),*)
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,bmi1,bmi2,lzcnt,popcnt,avx512f,avx512vl,avx512bw,avx512dq")]
        unsafe fn $avx512<$($generics)*>(&self, $($arg: $ty),*) $(-> $ret)? {
            self.$body::<$($wide),*>($($arg),*)
        }
    };
}
pub(super) use simd_kernels;

/// The instruction set a traversal is compiled for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    /// What every CPU of the target runs (SSE2 on x86-64).
    Baseline,
    /// AVX2, with the bit instructions that come with it (x86-64 only, detected at run
    /// time).
    Avx2,
    /// The AVX2 traversal compiled with AVX-512 (F, VL, BW, DQ) enabled: the same 256-bit
    /// operations, with 32 vector registers instead of 16 (no spills of the ray's
    /// constants around a leaf) and compares into mask registers (wider nodes would not
    /// fill 16 lanes); the packets test their leaves with a packet's sixteen rays in
    /// 512-bit lanes (x86-64 only, detected at run time).
    Avx512,
}

impl Kernel {
    /// The widest kernel this CPU runs, detected once.
    pub fn best() -> Kernel {
        static BEST: std::sync::OnceLock<Kernel> = std::sync::OnceLock::new();
        *BEST.get_or_init(|| {
            Kernel::ALL
                .into_iter()
                .rfind(|k| k.is_supported())
                .unwrap_or(Kernel::Baseline)
        })
    }

    /// Every kernel, narrowest first.
    pub const ALL: [Kernel; 3] = [Kernel::Baseline, Kernel::Avx2, Kernel::Avx512];

    /// True when this CPU can run the kernel.
    pub fn is_supported(self) -> bool {
        match self {
            Kernel::Baseline => true,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => Kernel::has_avx2_set(),
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => {
                use std::arch::is_x86_feature_detected as has;
                Kernel::has_avx2_set()
                    && has!("avx512f")
                    && has!("avx512vl")
                    && has!("avx512bw")
                    && has!("avx512dq")
            }
            #[cfg(not(target_arch = "x86_64"))]
            Kernel::Avx2 | Kernel::Avx512 => false,
        }
    }

    /// AVX2 and the bit instructions every CPU with it has (BMI1 and 2, LZCNT, POPCNT),
    /// which the kernels enable too: without them a mask's `count_ones` was a dozen
    /// instructions of shifts and masks, and `m & (m - 1)` two.
    #[cfg(target_arch = "x86_64")]
    fn has_avx2_set() -> bool {
        use std::arch::is_x86_feature_detected as has;
        has!("avx2") && has!("bmi1") && has!("bmi2") && has!("lzcnt") && has!("popcnt")
    }

    /// Its name, as `lagrt bench` reports it and `--kernel` takes it.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Baseline => "baseline",
            Kernel::Avx2 => "avx2",
            Kernel::Avx512 => "avx512",
        }
    }
}

impl std::str::FromStr for Kernel {
    type Err = Error;
    fn from_str(s: &str) -> Result<Kernel> {
        Kernel::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                Error::new(format!(
                    "unknown kernel '{s}' (expected baseline, avx2 or avx512)"
                ))
            })
    }
}

/// The BVH, holding its own copy of the triangles in leaf order for locality.
#[derive(Debug, Clone)]
pub struct Bvh {
    pub(super) nodes: PageVec<Node>,
    /// The root: a node, a single leaf, or [`EMPTY`] when there are no triangles.
    pub(super) root: ChildRef,
    /// The leaves' rooms in leaf order, a leaf's one or two with its triangles' indices
    /// and corners as [`Leaf`] lays them out.
    pub(super) tris: PageVec<Tri4>,
    /// The traversal this BVH runs.
    pub(super) kernel: Kernel,
}

impl Default for Bvh {
    /// The BVH of no triangles: every ray misses.
    fn default() -> Bvh {
        Bvh {
            nodes: PageVec::new(),
            root: EMPTY,
            tris: PageVec::new(),
            kernel: Kernel::best(),
        }
    }
}

impl Bvh {
    /// Run `kernel` from now on; an error when this CPU cannot run it.
    pub fn set_kernel(&mut self, kernel: Kernel) -> Result<()> {
        if !kernel.is_supported() {
            return Err(Error::new(format!(
                "this CPU cannot run the {} kernel",
                kernel.name()
            )));
        }
        self.kernel = kernel;
        Ok(())
    }

    /// The kernel the traversal runs.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// Number of 8-wide nodes (for statistics).
    pub fn node_count(&self) -> usize {
        self.nodes.len()
    }

    /// The node `c` names.
    ///
    /// # Safety
    /// `c` is a node ref of this BVH (as the builder makes them).
    #[inline(always)]
    pub(super) unsafe fn node(&self, c: ChildRef) -> &Node {
        debug_assert!(c & LEAF_BIT == 0 && (c as usize) < self.nodes.len() * size_of::<Node>());
        debug_assert!((c as usize).is_multiple_of(size_of::<Node>()));
        unsafe { &*self.nodes.as_ptr().byte_add(c as usize) }
    }

    /// The triangles of leaf `c` and their count. An empty slot ([`EMPTY`], count 0) names
    /// the BVH's first room, [`Tri4::NO_HIT`], which the builder puts there: a leaf of one
    /// packet that no ray hits. Only a ray whose slab tests are NaN on every axis (an
    /// infinite or NaN component in each) enters an empty slot, whose box is inverted.
    /// With no branch for it, a leaf visit's common path stays as short as before: `None`
    /// for it cost ten instructions a ray on icosphere:6.
    ///
    /// # Safety
    /// `c` is a leaf ref of this BVH (as the builder makes them), or [`EMPTY`] in a BVH
    /// with a node.
    #[inline(always)]
    pub(super) unsafe fn leaf(&self, c: ChildRef) -> (Leaf<'_>, usize) {
        let count = (c & 15) as usize;
        debug_assert!(leaf_packets(c).0.end <= self.tris.len() && count <= MAX_LEAF);
        debug_assert!(((c & LEAF_OFFSET) as usize).is_multiple_of(size_of::<Tri4>()));
        debug_assert!(!self.tris.is_empty());
        // SAFETY: the leaf's rooms, one for up to `PACKET` triangles (or none: the first
        // room) and else two, lie in `tris` (the caller's promise).
        let leaf = unsafe {
            let first = self.tris.as_ptr().byte_add((c & LEAF_OFFSET) as usize);
            if count > PACKET {
                Leaf::Two(&*first.cast::<[Tri4; 2]>())
            } else {
                Leaf::One(&*first)
            }
        };
        (leaf, count)
    }

    /// Ask the CPU to bring subtree `c` (a node, or a leaf's first packet) into its caches:
    /// a hint only, which changes no result.
    #[inline(always)]
    fn prefetch(&self, c: ChildRef) {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
            let p = if c & LEAF_BIT != 0 {
                self.tris
                    .as_ptr()
                    .cast::<i8>()
                    .wrapping_add((c & LEAF_OFFSET) as usize)
            } else {
                self.nodes.as_ptr().cast::<i8>().wrapping_add(c as usize)
            };
            // Four cache lines from the start: a node's 224 bytes, and most of a leaf (its
            // triangle indices and rows: one packet's room is 160 bytes, two 320).
            // SAFETY: a prefetch never faults, whatever the address.
            unsafe {
                _mm_prefetch::<_MM_HINT_T0>(p);
                _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(64));
                _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(128));
                _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(192));
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = c;
    }

    /// Closest hit or any hit, by the kernel chosen at build.
    #[inline]
    fn traverse<const ANY: bool>(
        &self,
        ray: &Ray,
        t_max: f32,
        counters: &mut Counters,
    ) -> Option<Hit> {
        match self.kernel {
            // SAFETY: `set_kernel` and `Kernel::best` admit AVX2 only where the CPU has it.
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => unsafe { self.traverse_avx2::<ANY>(ray, t_max, counters) },
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => unsafe { self.traverse_avx512::<ANY>(ray, t_max, counters) },
            _ => self.traverse_baseline::<ANY>(ray, t_max, counters),
        }
    }

    /// The baseline kernel, out of line as the others are: inlined, its loop and stack
    /// came with this dispatch into every caller's loop, whose registers the compiler
    /// then shuffled around the other kernels' calls (the bench's per-ray loop, AVX2
    /// kernel: 24 instructions a ray, 12 with this).
    #[inline(never)]
    fn traverse_baseline<const ANY: bool>(
        &self,
        ray: &Ray,
        t_max: f32,
        counters: &mut Counters,
    ) -> Option<Hit> {
        self.traverse_body::<ANY, Slabs4, Vec4>(ray, t_max, counters)
    }

    simd_kernels!(traverse_avx2, traverse_avx512: [const ANY: bool]
        traverse_body::<ANY, Slabs8, Lanes8>(ray: &Ray, t_max: f32, counters: &mut Counters) -> Option<Hit>);

    /// Closest hit or any hit, by one traversal loop (inlined into each kernel).
    #[inline(always)]
    fn traverse_body<const ANY: bool, S: Slabs, H: Lanes>(
        &self,
        ray: &Ray,
        mut t_max: f32,
        counters: &mut Counters,
    ) -> Option<Hit> {
        if self.root == EMPTY {
            return None;
        }
        // No test of the whole tree's box first: the root node's test answers for it, and
        // most rays traced meet it. The triangle test's permutation and shear are made at
        // the first leaf, so a ray that meets none never pays for them.
        let mut pre: Option<RayLanes<Vec4>> = None;
        let slabs = S::of_ray(ray);

        // The closest hit so far is at `t_max`, of `best_tri` (`u32::MAX` before any).
        let mut best_tri = u32::MAX;
        let mut best_b = Vec3::ZERO;
        // Counted in registers, added to `counters` on the way out.
        let (mut box_tests, mut tri_tests) = (0u64, 0u64);
        let mut mem = StackMem::new();
        let mut stack = Stack::new(&mut mem);
        let mut cur = self.root;
        loop {
            if cur & LEAF_BIT != 0 {
                // SAFETY: the builder made every leaf ref this traversal meets.
                let (leaf, count) = unsafe { self.leaf(cur) };
                tri_tests += count as u64;
                let pre = &*pre.get_or_insert_with(|| RayLanes::splat(&RayPre::new(ray)));
                if let Some((lane, t, b)) = triangle::intersect_leaf::<H>(pre, leaf, t_max) {
                    let tri = leaf.id(lane);
                    if replaces(t, tri, t_max, best_tri) {
                        t_max = t;
                        best_tri = tri;
                        best_b = b;
                        if ANY {
                            break;
                        }
                    }
                }
            } else {
                // SAFETY: the builder made every node ref this traversal meets.
                let n = unsafe { self.node(cur) };
                box_tests += WIDTH as u64;
                let sp = stack.sp;
                if let Some(next) = slabs.visit(n, t_max, &mut stack) {
                    if stack.sp > sp {
                        // The subtree that pops next, fetched while this one is walked.
                        self.prefetch(stack.top());
                    }
                    cur = next;
                    continue;
                }
            }
            // Pop the next subtree that can still hold a closer hit.
            match stack.pop(t_max) {
                Some(next) => cur = next,
                None => break,
            }
        }
        counters.box_tests += box_tests;
        counters.triangle_tests += tri_tests;
        (best_tri != u32::MAX).then_some(Hit {
            t: t_max,
            tri: best_tri,
            b: best_b,
        })
    }
}

/// The traversal stack: subtrees still to visit with the distance at which their box is
/// entered, as two arrays so the AVX2 kernel pushes eight children with two stores.
/// Uninitialised: zeroing a kilobyte per ray costs more than a short traversal. The arrays
/// live in a [`StackMem`] of their own, apart from `sp`: in one object with them, `sp` could
/// be overwritten (as far as the compiler knows) by the vector stores of a push, so it was
/// reloaded from memory after each.
pub(super) struct Stack<'a> {
    mem: &'a mut StackMem,
    sp: usize,
}

/// The memory of a [`Stack`].
pub(super) struct StackMem {
    refs: [MaybeUninit<ChildRef>; STACK],
    ts: [MaybeUninit<f32>; STACK],
}

impl StackMem {
    #[inline(always)]
    pub(super) fn new() -> StackMem {
        StackMem {
            refs: [const { MaybeUninit::uninit() }; STACK],
            ts: [const { MaybeUninit::uninit() }; STACK],
        }
    }
}

/// The sort key of a hit child entered at `t` (never negative) in slot `lane`: the
/// distance's bits with the slot in the lowest three, so keys are distinct and order as the
/// distances do (up to 8 ulps, broken by slot).
#[inline(always)]
fn order_key(t: f32, lane: usize) -> u32 {
    (t.to_bits() & !7) | lane as u32
}

impl<'a> Stack<'a> {
    #[inline(always)]
    pub(super) fn new(mem: &'a mut StackMem) -> Stack<'a> {
        Stack { mem, sp: 0 }
    }

    #[inline(always)]
    fn push(&mut self, child: ChildRef, t: f32) {
        debug_assert!(self.sp < STACK);
        // SAFETY: no traversal pushes more than `STACK` entries (see its bound).
        unsafe {
            self.mem.refs.get_unchecked_mut(self.sp).write(child);
            self.mem.ts.get_unchecked_mut(self.sp).write(t);
        }
        self.sp += 1;
    }

    /// After testing node `n`'s children (`mask`: those hit, entered at `t`): the child to
    /// visit next, with the others pushed so the nearest pops first; `None` when no child is
    /// hit. Two children are ordered by distance (ties: the first slot); three or more by
    /// [`order_key`], which every kernel sorts alike.
    #[inline(always)]
    pub(super) fn descend(&mut self, n: &Node, mask: u32, t: [f32; WIDTH]) -> Option<ChildRef> {
        if mask == 0 {
            return None;
        }
        let first = mask.trailing_zeros() as usize;
        let rest = mask & (mask - 1);
        if rest == 0 {
            return Some(n.child[first]);
        }
        if rest & (rest - 1) == 0 {
            return Some(self.descend_two(n, first, rest.trailing_zeros() as usize, &t));
        }
        // Three or more: push them farthest first, pop the nearest.
        let mut keys = [0u32; WIDTH];
        let mut k = 0;
        let mut m = mask;
        while m != 0 {
            let i = m.trailing_zeros() as usize;
            m &= m - 1;
            keys[k] = order_key(t[i], i);
            k += 1;
        }
        let keys = &mut keys[..k];
        keys.sort_unstable_by(|a, b| b.cmp(a));
        for &key in keys.iter() {
            let i = (key & 7) as usize;
            self.push(n.child[i], t[i]);
        }
        self.sp -= 1;
        // SAFETY: entry sp was written just above.
        Some(unsafe { self.mem.refs.get_unchecked(self.sp).assume_init() })
    }

    /// [`Self::descend`] for two hit children, in slots `first < second`: visit the nearer
    /// (on a tie the first), push the farther.
    #[inline(always)]
    fn descend_two(&mut self, n: &Node, first: usize, second: usize, t: &[f32; WIDTH]) -> ChildRef {
        let (a, b) = if t[first] <= t[second] {
            (first, second)
        } else {
            (second, first)
        };
        self.push(n.child[b], t[b]);
        n.child[a]
    }

    /// [`Self::descend`] for three or more hit children, by a sorting network on the keys
    /// in one AVX2 register: `hit` is the mask vector of the hit children (all ones where
    /// hit), `t` their entry distances; pushes the same entries in the same order.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    unsafe fn descend_sorted_avx2(
        &mut self,
        n: &Node,
        count: usize,
        hit: std::arch::x86_64::__m256,
        t: std::arch::x86_64::__m256,
    ) -> ChildRef {
        use std::arch::x86_64::*;
        // Keys of hit slots (non-negative as i32), -1 for the others, which sort last.
        let lanes = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        let keys = _mm256_or_si256(
            _mm256_and_si256(_mm256_castps_si256(t), _mm256_set1_epi32(!7)),
            lanes,
        );
        let mut v = _mm256_blendv_epi8(_mm256_set1_epi32(-1), keys, _mm256_castps_si256(hit));
        // Batcher's odd-even merge sort of eight (19 comparators in 6 layers), descending:
        // each layer swaps pairs by `perm` and keeps the larger in the slots of `first`.
        macro_rules! layer {
            ($p0:expr, $p1:expr, $p2:expr, $p3:expr, $p4:expr, $p5:expr, $p6:expr, $p7:expr, $first:expr) => {
                let p = _mm256_permutevar8x32_epi32(
                    v,
                    _mm256_setr_epi32($p0, $p1, $p2, $p3, $p4, $p5, $p6, $p7),
                );
                v = _mm256_blend_epi32::<$first>(_mm256_min_epi32(v, p), _mm256_max_epi32(v, p));
            };
        }
        layer!(1, 0, 3, 2, 5, 4, 7, 6, 0b0101_0101);
        layer!(2, 3, 0, 1, 6, 7, 4, 5, 0b0011_0011);
        layer!(0, 2, 1, 3, 4, 6, 5, 7, 0b0010_0010);
        layer!(4, 5, 6, 7, 0, 1, 2, 3, 0b0000_1111);
        layer!(0, 1, 4, 5, 2, 3, 6, 7, 0b0000_1100);
        layer!(0, 2, 1, 4, 3, 6, 5, 7, 0b0010_1010);
        let slot = _mm256_and_si256(v, _mm256_set1_epi32(7));
        let child = _mm256_load_si256(n.child.as_ptr().cast());
        let refs = _mm256_permutevar8x32_epi32(child, slot);
        let ts = _mm256_permutevar8x32_ps(t, slot);
        // The stack has room for `WIDTH` entries above any reachable `sp` (see `STACK`).
        debug_assert!(self.sp + WIDTH <= STACK);
        _mm256_storeu_si256(self.mem.refs.as_mut_ptr().add(self.sp).cast(), refs);
        _mm256_storeu_ps(self.mem.ts.as_mut_ptr().add(self.sp).cast(), ts);
        self.sp += count - 1;
        self.mem.refs.get_unchecked(self.sp).assume_init()
    }

    /// The entry that pops next; the stack must not be empty.
    #[inline(always)]
    fn top(&self) -> ChildRef {
        debug_assert!(self.sp > 0);
        // SAFETY: every entry below sp was written before sp passed it.
        unsafe { self.mem.refs.get_unchecked(self.sp - 1).assume_init() }
    }

    /// The next subtree entered at or before `t_max`, or `None` when there is none. The
    /// range is widened by [`WIDEN`], as the slab test widens it: a subtree pushed when the
    /// range was wider, whose entry's rounding puts it just past the range, is visited as
    /// the node test would visit it now. So whether a subtree is visited does not depend
    /// on when the closest hit so far was found (the packets meet subtrees in another
    /// order than single rays).
    #[inline(always)]
    pub(super) fn pop(&mut self, t_max: f32) -> Option<ChildRef> {
        let t_max = t_max * WIDEN;
        while self.sp > 0 {
            self.sp -= 1;
            // SAFETY: every entry below sp was written before sp passed it.
            let t_entry = unsafe { self.mem.ts.get_unchecked(self.sp).assume_init() };
            if t_entry <= t_max {
                return Some(unsafe { self.mem.refs.get_unchecked(self.sp).assume_init() });
            }
        }
        None
    }
}

/// Whether a hit of triangle `tri` at `t`, which the triangle test accepted against the
/// closest hit so far (at `best_t`, of triangle `best_tri`; `u32::MAX` before any), replaces
/// it: always, except at exactly the same `t`, where the lower triangle index wins. So the
/// closest hit does not depend on the order in which the triangles are met (single rays and
/// packets meet them in different orders); a leaf's packets hold its triangles in index
/// order, so the lowest lane of a tie is its lowest index.
#[inline(always)]
pub(super) fn replaces(t: f32, tri: u32, best_t: f32, best_tri: u32) -> bool {
    t != best_t || tri < best_tri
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

    #[inline]
    fn intersect_packet(
        &self,
        rays: &[Ray],
        t_max: f32,
        hits: &mut [Option<Hit>],
        counters: &mut Counters,
    ) {
        self.trace_packet(rays, t_max, hits, counters)
    }

    #[inline]
    fn occluded_packet(
        &self,
        rays: &[Ray],
        t_max: &[f32],
        occluded: &mut [bool],
        counters: &mut Counters,
    ) {
        self.occlude_packet(rays, t_max, occluded, counters)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::accel::BruteForce;
    use glam::Vec3;

    #[test]
    fn the_default_and_the_empty_bvh_miss_every_ray() {
        let mut c = Counters::default();
        // Through the origin, where a zeroed root box would sit.
        let ray = Ray {
            o: Vec3::new(-1.0, 0.0, 0.0),
            d: Vec3::X,
        };
        for bvh in [Bvh::default(), Bvh::build(&[])] {
            assert!(bvh.intersect(&ray, f32::INFINITY, &mut c).is_none());
            assert!(!bvh.occluded(&ray, f32::INFINITY, &mut c));
            assert_eq!(bvh.node_count(), 0);
        }
    }

    /// An empty slot names the room no ray hits, not the first leaf, which a reviewer
    /// found read as one packet where it held two; and rays that enter empty slots (their
    /// slab tests NaN on every axis: infinite or NaN components) find nothing, by single
    /// rays and packets on every kernel, in a tree whose root has empty slots and whose
    /// leaves hold two packets each.
    #[test]
    fn rays_into_empty_slots_find_nothing() {
        // Two fans of six triangles far apart: a root of two leaves of two packets.
        let tri = |x: f32, i: usize| {
            let y = i as f32 * 0.1;
            [
                Vec3::new(x, y, 0.0),
                Vec3::new(x + 1.0, y, 0.0),
                Vec3::new(x, y + 1.0, 0.5),
            ]
        };
        let tris: Vec<[Vec3; 3]> = (0..12)
            .map(|i| tri(if i < 6 { 0.0 } else { 100.0 }, i % 6))
            .collect();
        let mut bvh = Bvh::build(&tris);
        assert_eq!(bvh.root & LEAF_BIT, 0);
        // SAFETY: the root is a node.
        let root = unsafe { bvh.node(bvh.root) };
        assert!(root.child.contains(&EMPTY));
        let two = |c: &ChildRef| c & LEAF_BIT != 0 && (c & 15) as usize > PACKET;
        assert!(root.child.iter().all(|c| *c == EMPTY || two(c)));
        // SAFETY: `EMPTY` in a BVH with a node.
        let (empty, count) = unsafe { bvh.leaf(EMPTY) };
        assert_eq!(count, 0);
        assert!(matches!(empty, Leaf::One(room) if *room == Tri4::NO_HIT));
        let (inf, nan) = (f32::INFINITY, f32::NAN);
        let rays = [
            Ray {
                o: Vec3::ZERO,
                d: Vec3::splat(inf),
            },
            Ray {
                o: Vec3::splat(-inf),
                d: Vec3::ONE,
            },
            Ray {
                o: Vec3::splat(nan),
                d: Vec3::ONE,
            },
            Ray {
                o: Vec3::ZERO,
                d: Vec3::splat(nan),
            },
            Ray {
                o: Vec3::new(-inf, 0.5, 0.0),
                d: Vec3::new(1.0, inf, -inf),
            },
        ];
        let mut c = Counters::default();
        for kernel in Kernel::ALL {
            if !kernel.is_supported() {
                continue;
            }
            bvh.set_kernel(kernel).unwrap();
            for ray in &rays {
                assert!(
                    bvh.intersect(ray, inf, &mut c).is_none(),
                    "{kernel:?} {ray:?}"
                );
                assert!(!bvh.occluded(ray, inf, &mut c), "{kernel:?} {ray:?}");
            }
            let mut hits = [None; 5];
            bvh.intersect_packet(&rays, inf, &mut hits, &mut c);
            assert!(hits.iter().all(Option::is_none), "{kernel:?}");
            let mut occluded = [true; 5];
            bvh.occluded_packet(&rays, &[inf; 5], &mut occluded, &mut c);
            assert!(occluded.iter().all(|o| !o), "{kernel:?}");
        }
        // An ordinary ray hits the first fan: the tree is not empty.
        let ray = Ray {
            o: Vec3::new(0.2, 0.2, -1.0),
            d: Vec3::Z,
        };
        assert!(bvh.intersect(&ray, inf, &mut c).is_some());
    }

    /// Child references name what they were made of: a leaf's first packet and count, a
    /// node's index, as byte offsets below the leaf bit up to [`MAX_TRIANGLES`] (the most
    /// nodes and packets a build makes of that many). One triangle more is refused before a
    /// build, by an error naming both counts.
    #[test]
    fn child_references_round_trip_up_to_the_limit() {
        for first in [0, 1, 7, 12345, MAX_TRIANGLES - 1] {
            for count in 1..=MAX_LEAF {
                let leaf = leaf_ref(first, count);
                assert_ne!(leaf, EMPTY);
                assert_eq!(
                    leaf_packets(leaf),
                    (first..first + count.div_ceil(PACKET), count)
                );
            }
            let node = node_ref(first);
            assert_eq!(node & LEAF_BIT, 0);
            assert_eq!(node as usize, first * std::mem::size_of::<Node>());
        }
        assert!(Bvh::check_size(MAX_TRIANGLES).is_ok());
        let e = Bvh::check_size(MAX_TRIANGLES + 1).unwrap_err().to_string();
        assert!(
            e.contains(&format!("{} triangles", MAX_TRIANGLES + 1)),
            "{e}"
        );
        assert!(e.contains(&format!("{MAX_TRIANGLES} at most")), "{e}");
    }

    /// Every kernel this CPU runs gives the same hits, bit for bit, closest and any hit.
    #[test]
    fn every_kernel_answers_the_same() {
        let mesh = crate::mesh::load("builtin:icosphere:3").unwrap();
        let tris = crate::accel::bench::corners(&mesh);
        let b = mesh.view_bounds();
        let rays = crate::accel::bench::rays(crate::accel::bench::RayKind::Incoherent, &b, 64, 32);
        let mut bvh = Bvh::build(&tris);
        let kernels: Vec<Kernel> = Kernel::ALL
            .into_iter()
            .filter(|k| k.is_supported())
            .collect();
        let answers: Vec<_> = kernels
            .iter()
            .map(|&k| {
                bvh.set_kernel(k).unwrap();
                assert_eq!(bvh.kernel(), k);
                let mut c = Counters::default();
                let hits: Vec<_> = rays
                    .iter()
                    .map(|r| {
                        let t = 0.5 + r.o.x.abs();
                        (
                            bvh.intersect(r, f32::INFINITY, &mut c),
                            bvh.occluded(r, t, &mut c),
                        )
                    })
                    .collect();
                (hits, c)
            })
            .collect();
        assert!(answers[0].0.iter().any(|h| h.0.is_some()));
        for a in &answers[1..] {
            assert_eq!(a, &answers[0]);
        }
        // The widest supported kernel is the one chosen.
        assert_eq!(Kernel::best(), *kernels.last().unwrap());
    }

    /// The AVX2 sorting network pushes what the baseline's sort pushes, in the same order,
    /// for every set of three or more hit slots, with distinct, tied and near distances.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_sorting_network_orders_children_as_the_baseline() {
        use std::arch::x86_64::*;
        if !Kernel::Avx2.is_supported() {
            return;
        }
        let node = Node {
            b: [[Vec4::ZERO; 2]; 6],
            child: [10, 11, 12, 13, 14, 15, 16, 17],
        };
        let mut rng = crate::accel::bench::SplitMix64(3);
        for mask in (0u32..256).filter(|m| m.count_ones() >= 3) {
            for round in 0..20 {
                let t: [f32; WIDTH] = std::array::from_fn(|_| match round % 3 {
                    0 => rng.next_f32() * 4.0,
                    // Ties and distances a few ulps apart.
                    1 => f32::from_bits(1.0f32.to_bits() + (rng.next_u64() % 12) as u32),
                    _ => (rng.next_u64() % 3) as f32,
                });
                let (mut ma, mut mb) = (StackMem::new(), StackMem::new());
                let (mut a, mut b) = (Stack::new(&mut ma), Stack::new(&mut mb));
                let next_a = a.descend(&node, mask, t);
                // SAFETY: AVX2 was detected above.
                let next_b = unsafe {
                    let hit: [u32; WIDTH] =
                        std::array::from_fn(|i| if mask >> i & 1 == 1 { !0 } else { 0 });
                    b.descend_sorted_avx2(
                        &node,
                        mask.count_ones() as usize,
                        _mm256_castsi256_ps(_mm256_loadu_si256(hit.as_ptr().cast())),
                        _mm256_loadu_ps(t.as_ptr()),
                    )
                };
                assert_eq!(next_a, Some(next_b), "{mask:b} {t:?}");
                assert_eq!(a.sp, b.sp);
                while let Some(x) = a.pop(f32::INFINITY) {
                    let (ta, tb) =
                        unsafe { (a.mem.ts[a.sp].assume_init(), b.mem.ts[a.sp].assume_init()) };
                    assert_eq!(
                        (x, ta),
                        (b.pop(f32::INFINITY).unwrap(), tb),
                        "{mask:b} {t:?}"
                    );
                }
            }
        }
    }

    /// The slab test reports every box that holds a point of the ray no farther than
    /// `t_max`, with `t_max` the point's own distance: boxes one f32 step around a point of
    /// the ray (computed in f64, exact to far below that step), at random distances and
    /// directions, some nearly parallel to a slab. Both kernels' tests give the same
    /// distances and masks bit for bit.
    #[test]
    fn the_slab_test_never_misses_a_box_the_ray_reaches() {
        let mut rng = crate::accel::bench::SplitMix64(11);
        let mut r = || rng.next_f32() * 2.0 - 1.0;
        let down = |q: f64| {
            let f = q as f32;
            if f64::from(f) > q {
                f.next_down()
            } else {
                f
            }
        };
        let up = |q: f64| {
            let f = q as f32;
            if f64::from(f) < q {
                f.next_up()
            } else {
                f
            }
        };
        for round in 0..20_000 {
            let o = Vec3A::new(r(), r(), r()) * 10.0;
            let mut d = Vec3A::new(r(), r(), r());
            if round % 3 == 0 {
                d.x *= 1e-6; // near-parallel to a slab
            }
            if d.cmpeq(Vec3A::ZERO).any() {
                continue;
            }
            let inv = Vec3A::ONE / d;
            let near = neg_of(inv);
            let near = [0, 1, 2].map(|a| 2 * a + near[a]);
            let t = (r().abs() * 100.0).max(1e-3);
            let q = [0, 1, 2].map(|a| f64::from(o[a]) + f64::from(t) * f64::from(d[a]));
            let (lo, hi) = (q.map(down), q.map(up));
            let mut b = [Vec4::ZERO; 6];
            for a in 0..3 {
                // Lanes: the tight box, and boxes grown by one below, above and both.
                b[2 * a] = Vec4::new(lo[a], lo[a] - 1.0, lo[a], lo[a] - 1.0);
                b[2 * a + 1] = Vec4::new(hi[a], hi[a], hi[a] + 1.0, hi[a] + 1.0);
            }
            let far = near.map(|p| p ^ 1);
            let s = Slabs4::new(o, inv, neg_of(inv));
            let t_max = Vec4::splat(t * WIDEN);
            let (_, mask) = slab(
                near.map(|p| b[p]),
                far.map(|p| b[p]),
                &s.o,
                &s.inv,
                &s.inv_far,
                t_max,
            );
            assert_eq!(mask, 15, "o {o} d {d} t {t} box {lo:?}..{hi:?}");
            #[cfg(target_arch = "x86_64")]
            if Kernel::Avx2.is_supported() {
                let node = Node {
                    b: b.map(|v| [v, glam::Vec4Swizzles::zyxw(v)]),
                    child: [0; WIDTH],
                };
                let (m4, t4) = s.test(&node, t);
                // SAFETY: AVX2 was detected just above.
                let (m8, t8) = unsafe { avx2_slab(o, inv, &node, t) };
                assert_eq!((m4, t4.map(f32::to_bits)), (m8, t8.map(f32::to_bits)));
            }
        }
    }

    /// The signs of `inv` as [`Slabs::new`] takes them.
    fn neg_of(inv: Vec3A) -> [usize; 3] {
        let neg = inv.cmplt(Vec3A::ZERO);
        [0, 1, 2].map(|a| neg.test(a) as usize)
    }

    /// [`Slabs8::slab`]'s mask and entry distances.
    ///
    /// # Safety
    /// The CPU must have AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn avx2_slab(o: Vec3A, inv: Vec3A, node: &Node, t_max: f32) -> (u32, [f32; WIDTH]) {
        use std::arch::x86_64::*;
        let (near, hit) = Slabs8::new(o, inv, neg_of(inv)).slab(node, t_max);
        let mut t = [0.0; WIDTH];
        _mm256_storeu_ps(t.as_mut_ptr(), near);
        (_mm256_movemask_ps(hit) as u32, t)
    }

    #[test]
    fn agrees_with_brute_force_on_a_grid() {
        // A 20 x 20 grid of unit triangles in z = 0, rays straight down through cells.
        let mut tris = Vec::new();
        for i in 0..20 {
            for j in 0..20 {
                let (x, y) = (i as f32, j as f32);
                tris.push([
                    Vec3::new(x, y, 0.0),
                    Vec3::new(x + 1.0, y, 0.0),
                    Vec3::new(x, y + 1.0, 0.0),
                ]);
            }
        }
        let bvh = Bvh::build(&tris);
        let brute = BruteForce::new(&tris);
        let mut c = Counters::default();
        for i in 0..40 {
            for j in 0..40 {
                let ray = Ray {
                    o: Vec3::new(i as f32 * 0.5 + 0.1, j as f32 * 0.5 + 0.1, 1.0),
                    d: Vec3::new(0.01, 0.02, -1.0),
                };
                let a = bvh.intersect(&ray, f32::INFINITY, &mut c);
                let b = brute.intersect(&ray, f32::INFINITY, &mut c);
                assert_eq!(a.map(|h| h.tri), b.map(|h| h.tri));
            }
        }
    }
}
