//! The watertight ray-triangle test of Woop, Benthin and Wald (JCGT 2013), as pbrt-v4's
//! `IntersectTriangle` computes it: translate to the ray origin, permute so the ray's
//! largest direction component is z, shear the ray onto +z, and evaluate 2D edge
//! functions. A ray through a shared edge or vertex hits at least one of the triangles
//! that share it, because neighbours evaluate the same edge function with the same
//! operands (exactly negated); exact zeros are recomputed in f64.

use glam::{Vec3, Vec3A, Vec3Swizzles, Vec4};

use super::lanes::Lanes;
use super::Ray;
use crate::geometry::gamma;

/// What the range test on the scaled distance widens `t_max` by, so that it never rejects
/// a hit whose divided `t` is at most `t_max`; the divided `t` decides.
///
/// pbrt compares `t_scaled` with `t_max * det` and keeps the hit when it is not beyond:
/// two roundings (the product, and `t_scaled * (1 / det)` later) can put a hit whose
/// returned `t` equals or is below `t_max` on either side of that comparison. A closest
/// hit then depended on the order in which the triangles were met: of two hits an ulp
/// apart (rays through an edge, where every triangle around it is hit at nearly one `t`),
/// the one met second could be refused though it is nearer. The returned `t` is `t_scaled
/// (1 / det)` rounded twice, so `t <= t_max` implies `t_scaled / det <= t_max / (1 -
/// u)^2`; the widened product is at least `t_max (1 + 6 u) det (1 - u)^2`, which is more.
/// That holds for normal numbers only: where `t` is subnormal (a hit within about 1e-38
/// of the origin), `delta_t` can underflow to 0 and the widened product round back to
/// `t_max`, so such a hit at exactly `t_max` may be refused (a reviewer's random search:
/// 21,137 of 49,988 hits at subnormal distances). Only ties between such hits could then
/// depend on the order the triangles are met in.
const RANGE_WIDEN: f32 = 1.0 + 2.0 * gamma(3);

/// A triangle's corners transposed for SIMD: `x` holds the three corners' x coordinates
/// (lanes 0, 1, 2), and so on.
#[derive(Debug, Clone, Copy)]
pub struct TriSoa {
    pub x: Vec3A,
    pub y: Vec3A,
    pub z: Vec3A,
}

impl TriSoa {
    /// Transpose corners `p`.
    #[inline]
    pub fn new(p: &[Vec3; 3]) -> TriSoa {
        TriSoa {
            x: Vec3A::new(p[0].x, p[1].x, p[2].x),
            y: Vec3A::new(p[0].y, p[1].y, p[2].y),
            z: Vec3A::new(p[0].z, p[1].z, p[2].z),
        }
    }
}

/// The room of one packet of four triangles in the BVH's leaf storage: 160 bytes, the
/// packet's share of its leaf's triangle indices and corner rows as [`Leaf`] lays them out
/// (a leaf of one packet is one room, of two two).
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C, align(16))]
pub(super) struct Tri4 {
    /// The leaf's words: triangle indices, and the bits of the corners' coordinates.
    w: [u32; 40],
}

impl Tri4 {
    /// A room whose corners are all NaN and whose indices are `u32::MAX`: a leaf no ray
    /// hits, since a NaN corner makes its edge functions, determinant and `t` NaN, which
    /// the test refuses. The BVH's first room, which empty slots name ([`super::Bvh`]'s
    /// `leaf`).
    pub(super) const NO_HIT: Tri4 = {
        let mut w = [f32::NAN.to_bits(); 40];
        let mut lane = 0;
        while lane < 4 {
            w[lane] = u32::MAX;
            lane += 1;
        }
        Tri4 { w }
    };

    /// The rooms of a leaf of `tris` (one to eight triangles) whose indices are `ids`, in
    /// [`Leaf`]'s layout, and how many of the two are the leaf's (`tris.len().div_ceil(4)`).
    /// A leaf whose last packet has fewer than four triangles fills the spare lanes with
    /// its last triangle and index, which can only repeat that triangle's answer.
    pub(super) fn leaf(tris: &[[Vec3; 3]], ids: &[u32]) -> ([Tri4; 2], usize) {
        let n = tris.len().div_ceil(4);
        assert!((1..=2).contains(&n), "a leaf of {} triangles", tris.len());
        assert_eq!(ids.len(), tris.len());
        let mut w = [0u32; 80];
        for lane in 0..4 * n {
            let last = lane.min(tris.len() - 1);
            w[lane] = ids[last];
            for (k, corner) in tris[last].iter().enumerate() {
                for axis in 0..3 {
                    w[Leaf::row_start(n, axis * AXIS_BYTES, k) / 4 + lane] = corner[axis].to_bits();
                }
            }
        }
        let rooms = std::array::from_fn(|i| Tri4 {
            w: std::array::from_fn(|j| w[40 * i + j]),
        });
        (rooms, n)
    }
}

/// Bytes of one axis (three corners of four lanes) in a packet's rows.
const AXIS_BYTES: usize = 3 * std::mem::size_of::<Vec4>();

/// A leaf's triangles as the BVH stores them in its `n` rooms ([`Tri4`], one or two): the
/// `4 n` triangle indices of its lanes first (read once a hit is found, from the cache
/// line the leaf's test brought in), then for each axis `a` and corner `k` a row of that
/// corner's coordinate of every lane's triangle, contiguous at byte `16 n + n (48 a + 16
/// k)`. The eight-lane test of a leaf of two then reads each row with one load, where two
/// packets one after the other took two loads and an insert. One variant a packet count,
/// so that each test's row offsets are constants.
#[derive(Debug, Clone, Copy)]
pub(super) enum Leaf<'a> {
    One(&'a Tri4),
    Two(&'a [Tri4; 2]),
}

impl<'a> Leaf<'a> {
    /// The byte at which the row of corner `k` on the axis at byte offset `off` of a
    /// packet starts, in a leaf of `n` packets.
    #[inline(always)]
    const fn row_start(n: usize, off: usize, k: usize) -> usize {
        n * (16 + off + 16 * k)
    }

    /// The caller's index of lane `lane`'s triangle (`lane < 4 * packets`).
    #[inline(always)]
    pub(super) fn id(self, lane: usize) -> u32 {
        debug_assert!(lane < 4 * self.packets());
        match self {
            Leaf::One(p) => p.w[lane],
            Leaf::Two(p) => p[0].w[lane],
        }
    }

    /// The row of corner `k` on the axis at byte offset `off` (one of [`RayLanes`]'s) of
    /// a leaf's `N` packets `p`: that corner's coordinate of each of its triangles, one a
    /// lane.
    #[inline(always)]
    fn row<const N: usize>(p: &'a [Tri4; N], off: usize, k: usize) -> &'a [f32] {
        debug_assert!(off.is_multiple_of(AXIS_BYTES) && off < 3 * AXIS_BYTES && k < 3);
        // SAFETY: `Permutation::offsets` (through `RayLanes::new` and `RayLanes::splat`)
        // makes every offset that of an axis, `off <= 2 AXIS_BYTES`, and `k < 3`, so the
        // row's `16 N` bytes end by `N (16 + 2 AXIS_BYTES + 48)`, the size of `p`.
        unsafe {
            let row = p.as_ptr().cast::<u8>().add(Self::row_start(N, off, k));
            std::slice::from_raw_parts(row.cast::<f32>(), 4 * N)
        }
    }

    /// Lanes `first..first + L::LANES` of the rows of the three corners on the axis at
    /// byte offset `off`.
    #[inline(always)]
    fn rows<L: Lanes>(self, off: usize, first: usize) -> [L; 3] {
        // A macro, not a closure (see [`Lanes`]).
        macro_rules! rows {
            ($p:expr) => {
                [
                    L::from_slice(&Self::row($p, off, 0)[first..]),
                    L::from_slice(&Self::row($p, off, 1)[first..]),
                    L::from_slice(&Self::row($p, off, 2)[first..]),
                ]
            };
        }
        match self {
            Leaf::One(p) => rows!(std::array::from_ref(p)),
            Leaf::Two(p) => rows!(p),
        }
    }

    /// Triangle `tri`'s three corners on the axis at byte offset `off`, each in every
    /// lane.
    #[inline(always)]
    fn corners<L: Lanes>(self, off: usize, tri: usize) -> [L; 3] {
        // A macro, not a closure (see [`Lanes`]).
        macro_rules! corners {
            ($p:expr) => {
                [
                    L::splat(Self::row($p, off, 0)[tri]),
                    L::splat(Self::row($p, off, 1)[tri]),
                    L::splat(Self::row($p, off, 2)[tri]),
                ]
            };
        }
        match self {
            Leaf::One(p) => corners!(std::array::from_ref(p)),
            Leaf::Two(p) => corners!(p),
        }
    }

    /// How many packets.
    #[inline(always)]
    fn packets(self) -> usize {
        match self {
            Leaf::One(_) => 1,
            Leaf::Two(_) => 2,
        }
    }
}

/// Per-ray constants of the test, computed once per ray: pbrt's permutation, which makes
/// the direction's largest component z, and its shear.
#[derive(Debug, Clone, Copy)]
pub struct RayPre {
    k: Permutation,
    /// The origin's permuted coordinates, each splatted.
    o: [Vec3A; 3],
    /// pbrt's shear `(sx, sy, sz)`, each splatted.
    s: [Vec3A; 3],
}

impl RayPre {
    /// Precompute the permutation and shear of `ray`.
    #[inline]
    pub fn new(ray: &Ray) -> RayPre {
        let k = Permutation::of(ray.d);
        let [kx, ky, kz] = k.0;
        let (d, o) = (&ray.d.to_array(), &ray.o.to_array());
        // pbrt's three divisions as one vector division (each lane rounds as the scalar
        // division would).
        let s = Vec3A::new(-axis(d, kx), -axis(d, ky), 1.0) / Vec3A::splat(*axis(d, kz));
        RayPre {
            k,
            o: [*axis(o, kx), *axis(o, ky), *axis(o, kz)].map(Vec3A::splat),
            s: [s.x, s.y, s.z].map(Vec3A::splat),
        }
    }
}

/// pbrt's permutation of a direction: the axes that become x, y and z, z the axis of the
/// largest magnitude (x before y before z only when strictly larger), x and y following it
/// cyclically. Private, so every index is less than 3, which lets the tests pick
/// coordinates without bounds checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Permutation([usize; 3]);

impl Permutation {
    #[inline(always)]
    fn of(d: Vec3) -> Permutation {
        Permutation::of_largest(Permutation::largest_bit(d.into()).trailing_zeros() as usize)
    }

    /// `1 << kz`, `kz` the axis that becomes z for direction `d`: pbrt's `x > y ? (x > z ?
    /// 0 : 2) : (y > z ? 1 : 2)` on the magnitudes, its three comparisons made at once and
    /// looked up, with no branch (a packet ORs its rays' bits to see whether they share
    /// one).
    #[inline(always)]
    pub(super) fn largest_bit(d: Vec3A) -> u32 {
        // Indexed by the bits (x > y, x > z, y > z), lowest first.
        const KZ_BIT: [u8; 8] = [4, 4, 4, 1, 2, 4, 2, 1];
        let a = d.abs();
        KZ_BIT[a.xxy().cmpgt(a.yzz()).bitmask() as usize & 7] as u32
    }

    /// The permutation whose z is `kz`: x and y follow it cyclically.
    #[inline(always)]
    fn of_largest(kz: usize) -> Permutation {
        debug_assert!(kz < 3);
        let kx = if kz == 2 { 0 } else { kz + 1 };
        let ky = if kx == 2 { 0 } else { kx + 1 };
        Permutation([kx, ky, kz])
    }

    /// The permutation of rays whose [`Permutation::largest_bit`]s ORed are `bits`: `None`
    /// unless they name one axis.
    #[inline(always)]
    pub(super) fn of_largest_bits(bits: u32) -> Option<Permutation> {
        (bits.is_power_of_two() && bits < 8)
            .then(|| Permutation::of_largest(bits.trailing_zeros() as usize))
    }

    /// The permutation all of `rays` share, or `None` when two differ: ray by ray, the
    /// reference for a packet's [`Permutation::of_largest_bits`].
    #[cfg(test)]
    pub(super) fn shared(rays: &[Ray]) -> Option<Permutation> {
        let k = Permutation::of(rays.first()?.d);
        rays.iter().all(|r| Permutation::of(r.d) == k).then_some(k)
    }

    /// The axes as byte offsets in one packet's rows, which [`Leaf::row`] scales by a
    /// leaf's packets.
    #[inline(always)]
    fn offsets(self) -> [usize; 3] {
        self.0.map(|k| k * AXIS_BYTES)
    }
}

/// `v[k]` for an index of a [`Permutation`], which is always less than 3.
#[inline(always)]
fn axis<T>(v: &[T; 3], k: usize) -> &T {
    debug_assert!(k < 3);
    // SAFETY: `Permutation::of_largest` is the only maker of permutation indices, all less
    // than 3 (its callers pass the axis of a bit from `Permutation::largest_bit`'s table).
    unsafe { v.get_unchecked(k) }
}

/// True when the triangle has no area in f32 (repeated or collinear corners): pbrt's
/// test, which such a triangle could otherwise pass by rounding in the sheared frame.
#[inline]
pub fn is_degenerate(p: &[Vec3; 3]) -> bool {
    (p[2] - p[0]).cross(p[1] - p[0]) == Vec3::ZERO
}

/// Intersect a precomputed ray with the triangle `p`; returns `(t, barycentrics)` for a hit
/// with `0 < t <= t_max`, where `t > 0` is guaranteed conservatively despite rounding and
/// `t <= t_max` is decided on the returned `t` itself, so a hit at exactly the closest
/// distance so far is kept (for the traversals' tie rule, [`super::bvh::replaces`]) and no
/// hit nearer than `t_max` is refused. Degenerate triangles are never hit.
#[inline]
pub fn intersect(r: &RayPre, p: &[Vec3; 3], t_max: f32) -> Option<(f32, Vec3)> {
    if is_degenerate(p) {
        return None;
    }
    intersect_soa(r, &TriSoa::new(p), t_max)
}

/// [`intersect`] on a transposed triangle, which must not be degenerate (the BVH and
/// brute force leave degenerate triangles out when they are built).
#[inline]
pub fn intersect_soa(r: &RayPre, p: &TriSoa, t_max: f32) -> Option<(f32, Vec3)> {
    // Translate to the ray origin (lanes: the three corners), permute and shear so the
    // ray points down +z, as pbrt does.
    let [kx, ky, kz] = r.k.0;
    let p = [p.x, p.y, p.z];
    let (qx, qy, qz) = (
        *axis(&p, kx) - r.o[0],
        *axis(&p, ky) - r.o[1],
        *axis(&p, kz) - r.o[2],
    );
    let x = qx + r.s[0] * qz;
    let y = qy + r.s[1] * qz;
    // Edge functions: e_i = x_{i+1} y_{i+2} - y_{i+1} x_{i+2}.
    let e = x.yzx() * y.zxy() - y.yzx() * x.zxy();
    let zero = e.cmpeq(Vec3A::ZERO).bitmask();
    if zero == 0 && e.cmplt(Vec3A::ZERO).bitmask() != 0 && e.cmpgt(Vec3A::ZERO).bitmask() != 0 {
        // Edges of both signs and no zero to reconsider: the common miss, decided early.
        return None;
    }
    let mut e = e.to_array();
    if zero != 0 {
        // Exact zeros may be rounding: decide in f64.
        let (x, y) = (x.to_array().map(f64::from), y.to_array().map(f64::from));
        e[0] = (x[1] * y[2] - y[1] * x[2]) as f32;
        e[1] = (x[2] * y[0] - y[2] * x[0]) as f32;
        e[2] = (x[0] * y[1] - y[0] * x[1]) as f32;
    }
    let [e0, e1, e2] = e;
    if (e0 < 0.0 || e1 < 0.0 || e2 < 0.0) && (e0 > 0.0 || e1 > 0.0 || e2 > 0.0) {
        return None;
    }
    let det = e0 + e1 + e2;
    if det == 0.0 {
        return None;
    }
    // Scaled hit distance, compared against the widened range before dividing (the
    // common miss beyond it); the divided `t` is then compared with the range itself.
    let z = (r.s[2] * qz).to_array();
    let t_scaled = e0 * z[0] + e1 * z[1] + e2 * z[2];
    let range = t_max * RANGE_WIDEN * det;
    if det < 0.0 && (t_scaled >= 0.0 || t_scaled < range) {
        return None;
    }
    if det > 0.0 && (t_scaled <= 0.0 || t_scaled > range) {
        return None;
    }
    let inv_det = 1.0 / det;
    let t = t_scaled * inv_det;
    // Edge products that overflow give `inv_det` 0 and a NaN `t`, which `t > t_max`
    // alone would not refuse.
    if t.is_nan() || t > t_max {
        return None;
    }
    // Reject hits whose t could be <= 0 once rounding error is accounted for.
    let max_z = Vec3A::from_array(z).abs().max_element();
    let max_x = x.abs().max_element();
    let max_y = y.abs().max_element();
    let delta_z = gamma(3) * max_z;
    let delta_x = gamma(5) * (max_x + max_z);
    let delta_y = gamma(5) * (max_y + max_z);
    let delta_e = 2.0 * (gamma(2) * max_x * max_y + delta_y * max_x + delta_x * max_y);
    let max_e = e0.abs().max(e1.abs()).max(e2.abs());
    let delta_t =
        3.0 * (gamma(3) * max_e * max_z + delta_e * max_z + delta_z * max_e) * inv_det.abs();
    if t <= delta_t {
        return None;
    }
    Some((t, Vec3::new(e0 * inv_det, e1 * inv_det, e2 * inv_det)))
}

/// [`intersect_soa`] on `L::LANES` of `leaf`'s triangles at once, lanes `first..first +
/// L::LANES` of its rows (one packet in four lanes, or both of a leaf of two in eight), for
/// one ray (`r`, [`RayLanes::splat`]): the same operations in the same order, so each
/// lane's answer is bit for bit the one-triangle answer. Returns the lane (from `first`) of
/// the nearest hit with `0 < t <= t_max` (the lowest such lane on a tie), its `t` and
/// barycentrics.
///
/// In eight lanes, that is the answer of the two packets tested one after another, the
/// second with the range cut to the nearest hit of the first (a tie there keeps the
/// first): a lane's t-independent tests do not depend on `t_max`, and [`RANGE_WIDEN`] makes
/// the range test refuse no hit whose `t` is within range (for normal numbers: see there).
#[inline(always)]
pub(super) fn intersect_packets<L: Lanes>(
    r: &RayLanes<L>,
    leaf: Leaf,
    first: usize,
    t_max: f32,
) -> Option<(usize, f32, Vec3)> {
    debug_assert!(first + L::LANES as usize <= 4 * leaf.packets());
    let [kx, ky, kz] = r.off;
    let p = [
        leaf.rows(kx, first),
        leaf.rows(ky, first),
        leaf.rows(kz, first),
    ];
    watertight(&r.o, &r.s, &p, L::splat(t_max))?.nearest()
}

/// The [`RayPre`]s of up to `L::LANES` rays that share one permutation, one ray a lane,
/// for [`intersect_lanes`]: where a packet's rays share a leaf, one test of a triangle
/// serves them all. Spare lanes repeat the last ray. Or one ray's in every lane
/// ([`RayLanes::splat`]), for [`intersect_packets`]. Made only where `L`'s instructions run
/// (a [`super::lanes::Lanes16`] in the AVX-512 kernel, and so on).
#[derive(Clone, Copy)]
pub(super) struct RayLanes<L: Lanes> {
    /// The shared permutation as byte offsets of the axes in a [`Tri4`], so a test adds
    /// them (times the leaf's packets: [`Leaf::row`]) to the leaf's address with no
    /// arithmetic of its own (private: the
    /// constructors make each the offset of an axis that exists).
    off: [usize; 3],
    o: [L; 3],
    s: [L; 3],
}

impl RayLanes<Vec4> {
    /// One ray's [`RayPre`] in every lane, for [`intersect_packets`] and
    /// [`intersect_leaf`].
    #[inline]
    pub(super) fn splat(r: &RayPre) -> RayLanes<Vec4> {
        RayLanes {
            off: r.k.offsets(),
            o: [0, 1, 2].map(|a| Vec4::splat(r.o[a].x)),
            s: [0, 1, 2].map(|a| Vec4::splat(r.s[a].x)),
        }
    }
}

impl<L: Lanes> RayLanes<L> {
    /// One ray's set-up ([`RayLanes::splat`]) in `L`'s lanes: a broadcast from memory for
    /// each of its six values, made for each test wider than four lanes rather than kept
    /// beside it, so a ray set up but never tested that wide costs nothing more.
    #[inline(always)]
    pub(super) fn widen(r: &RayLanes<Vec4>) -> RayLanes<L> {
        RayLanes {
            off: r.off,
            o: [L::splat(r.o[0].x), L::splat(r.o[1].x), L::splat(r.o[2].x)],
            s: [L::splat(r.s[0].x), L::splat(r.s[1].x), L::splat(r.s[2].x)],
        }
    }

    /// Up to `L::LANES` rays, one a lane, from their origins `o`, directions `d` and
    /// inverse directions `inv = 1 / d` by axis (unpermuted): each lane its ray's
    /// [`RayPre`] bit for bit, where every lane's ray has permutation `k` (the caller's
    /// [`Permutation::of_largest_bits`]). The shear's `1 / d[kz]` is `inv`'s lane, the
    /// same division; `-d[kx] / d[kz]` is computed as `d[kx] / -d[kz]`: the same exact
    /// quotient, rounded once, so the same bits.
    #[inline(always)]
    pub(super) fn new(o: &[L; 3], d: &[L; 3], inv: &[L; 3], k: Permutation) -> RayLanes<L> {
        let [kx, ky, kz] = k.0;
        let neg_dz = -*axis(d, kz);
        RayLanes {
            off: k.offsets(),
            o: [*axis(o, kx), *axis(o, ky), *axis(o, kz)],
            s: [*axis(d, kx) / neg_dz, *axis(d, ky) / neg_dz, *axis(inv, kz)],
        }
    }
}

/// A leaf (one or two packets: [`super::bvh::MAX_LEAF`]) against one ray (`r`,
/// [`RayLanes::splat`]): a leaf of two in one test where the kernel has eight lanes (`H`:
/// the AVX2 and AVX-512 kernels), else one packet after the other, the second with the
/// range cut to the first's hit. Returns the lane of the leaf's nearest hit (packet `lane /
/// PACKET`), the lowest on a tie, which is the lowest triangle index (a leaf's packets hold
/// its triangles in index order), with its `t` and barycentrics. Only where `H`'s
/// instructions run.
#[inline(always)]
pub(super) fn intersect_leaf<H: Lanes>(
    r: &RayLanes<Vec4>,
    leaf: Leaf,
    t_max: f32,
) -> Option<(usize, f32, Vec3)> {
    const PACKET: usize = super::bvh::PACKET;
    match leaf {
        Leaf::One(_) => intersect_packets(r, leaf, 0, t_max),
        Leaf::Two(_) if H::LANES as usize == 2 * PACKET => {
            intersect_packets(&RayLanes::<H>::widen(r), leaf, 0, t_max)
        }
        Leaf::Two(_) => {
            let first = intersect_packets(r, leaf, 0, t_max);
            let cut = first.map_or(t_max, |(_, t, _)| t);
            match intersect_packets(r, leaf, PACKET, cut) {
                // A tie keeps the first packet's hit, of the lower index.
                Some((lane, t, b)) if first.is_none_or(|(_, t_first, _)| t < t_first) => {
                    Some((PACKET + lane, t, b))
                }
                _ => first,
            }
        }
    }
}

/// Triangle `tri` of `leaf` against each ray of `r`, each with its own `t_max`, one ray a
/// lane: Embree's packet leaf test, one triangle against many rays. Each lane's answer is
/// bit for bit the one-triangle test's ([`intersect_soa`]) for that ray and triangle; the
/// caller masks the lanes of rays that do not enter the leaf.
#[inline(always)]
pub(super) fn intersect_lanes<L: Lanes>(
    r: &RayLanes<L>,
    leaf: Leaf,
    tri: usize,
    t_max: L,
) -> Option<LaneHits<L>> {
    let [kx, ky, kz] = r.off;
    let p = [
        leaf.corners(kx, tri),
        leaf.corners(ky, tri),
        leaf.corners(kz, tri),
    ];
    watertight(&r.o, &r.s, &p, t_max)
}

/// The lanes a [`watertight`] test hit, with what the nearest needs.
pub(super) struct LaneHits<L: Lanes> {
    /// Bit `i` set where lane `i` hit.
    hits: u32,
    t: L::Array,
    /// Kept in lanes: only the nearest lane's are read.
    e: [L; 3],
    inv_det: L,
}

impl<L: Lanes> LaneHits<L> {
    /// The nearest hit among the lanes (one ray's triangles, a lane each), the lowest lane
    /// on a tie: its lane, `t` and barycentrics.
    #[inline(always)]
    fn nearest(&self) -> Option<(usize, f32, Vec3)> {
        let mut hits = self.hits;
        if hits == 0 {
            return None;
        }
        let t = self.t.as_ref();
        let mut best = hits.trailing_zeros() as usize;
        hits &= hits - 1;
        while hits != 0 {
            let i = hits.trailing_zeros() as usize;
            hits &= hits - 1;
            if t[i] < t[best] {
                best = i;
            }
        }
        Some((best, t[best], self.barycentrics(best)))
    }

    /// Bit `i` set where lane `i` hit.
    #[inline(always)]
    pub(super) fn mask(&self) -> u32 {
        self.hits
    }

    /// Lane `lane`'s `t` and barycentrics; the lane must be one of [`Self::mask`]'s.
    #[inline(always)]
    pub(super) fn hit(&self, lane: usize) -> (f32, Vec3) {
        (self.t.as_ref()[lane], self.barycentrics(lane))
    }

    #[inline(always)]
    fn barycentrics(&self, lane: usize) -> Vec3 {
        let inv = self.inv_det.lane(lane);
        let [e0, e1, e2] = self.e;
        Vec3::new(
            e0.lane(lane) * inv,
            e1.lane(lane) * inv,
            e2.lane(lane) * inv,
        )
    }
}

/// The watertight test in lanes, each lane one ray (origin `o` and shear `s`, permuted)
/// against one triangle (`p[axis][corner]`, permuted alike) with its own `t_max`: the
/// operations of [`intersect_soa`] in its order. `None` when no lane hits.
#[inline(always)]
fn watertight<L: Lanes>(o: &[L; 3], s: &[L; 3], p: &[[L; 3]; 3], t_max: L) -> Option<LaneHits<L>> {
    let all = (1u32 << L::LANES) - 1;
    let zero4 = L::splat(0.0);
    let mut x = [zero4; 3];
    let mut y = [zero4; 3];
    let mut z = [zero4; 3];
    let [px, py, pz] = p;
    for k in 0..3 {
        let (qx, qy, qz) = (px[k] - o[0], py[k] - o[1], pz[k] - o[2]);
        x[k] = qx + s[0] * qz;
        y[k] = qy + s[1] * qz;
        z[k] = s[2] * qz;
    }
    let mut e = [
        x[1] * y[2] - y[1] * x[2],
        x[2] * y[0] - y[2] * x[0],
        x[0] * y[1] - y[0] * x[1],
    ];
    let zero = L::bitmask(e[0].cmpeq(zero4) | e[1].cmpeq(zero4) | e[2].cmpeq(zero4));
    let mut miss = surely_both_signs(&e);
    if zero == 0 && miss == all {
        // Every lane has edges of both signs and no zero to reconsider: the common miss.
        return None;
    }
    if zero != 0 {
        // Exact zeros may be rounding: decide those lanes in f64, as the one-triangle test.
        let mut ea = to_arrays(&e);
        let (xa, ya) = (to_arrays(&x), to_arrays(&y));
        let mut m = zero;
        while m != 0 {
            let i = m.trailing_zeros() as usize;
            m &= m - 1;
            let xd = [xa[0].as_ref()[i], xa[1].as_ref()[i], xa[2].as_ref()[i]].map(f64::from);
            let yd = [ya[0].as_ref()[i], ya[1].as_ref()[i], ya[2].as_ref()[i]].map(f64::from);
            ea[0].as_mut()[i] = (xd[1] * yd[2] - yd[1] * xd[2]) as f32;
            ea[1].as_mut()[i] = (xd[2] * yd[0] - yd[2] * xd[0]) as f32;
            ea[2].as_mut()[i] = (xd[0] * yd[1] - yd[0] * xd[1]) as f32;
        }
        let [e0, e1, e2] = ea;
        e = [L::from_array(e0), L::from_array(e1), L::from_array(e2)];
        miss = surely_both_signs(&e);
    }
    let det = e[0] + e[1] + e[2];
    miss |= L::bitmask(det.cmpeq(zero4));
    let t_scaled = e[0] * z[0] + e[1] * z[1] + e[2] * z[2];
    let range = (t_max * L::splat(RANGE_WIDEN)) * det;
    miss |= L::bitmask(det.cmplt(zero4) & (t_scaled.cmpge(zero4) | t_scaled.cmplt(range)));
    miss |= L::bitmask(det.cmpgt(zero4) & (t_scaled.cmple(zero4) | t_scaled.cmpgt(range)));
    if miss == all {
        return None;
    }
    let inv_det = L::splat(1.0) / det;
    let t = t_scaled * inv_det;
    // A NaN `t` (overflowing edge products) is a miss, as in the one-triangle test.
    miss |= L::bitmask(t.cmple(t_max)) ^ all;
    // Reject hits whose t could be <= 0 once rounding error is accounted for.
    let max_z = z[0].abs().max(z[1].abs()).max(z[2].abs());
    let max_x = x[0].abs().max(x[1].abs()).max(x[2].abs());
    let max_y = y[0].abs().max(y[1].abs()).max(y[2].abs());
    let (g2, g3, g5) = (L::splat(gamma(2)), L::splat(gamma(3)), L::splat(gamma(5)));
    let delta_z = g3 * max_z;
    let delta_x = g5 * (max_x + max_z);
    let delta_y = g5 * (max_y + max_z);
    let delta_e = L::splat(2.0) * (g2 * max_x * max_y + delta_y * max_x + delta_x * max_y);
    let max_e = e[0].abs().max(e[1].abs()).max(e[2].abs());
    let delta_t =
        L::splat(3.0) * (g3 * max_e * max_z + delta_e * max_z + delta_z * max_e) * inv_det.abs();
    miss |= L::bitmask(t.cmple(delta_t));
    let hits = !miss & all;
    if hits == 0 {
        return None;
    }
    Some(LaneHits {
        hits,
        t: t.to_array(),
        e,
        inv_det,
    })
}

/// The lanes where edge functions `e` surely have both signs (a miss), by the least and
/// the greatest of them. Where no lane is NaN, these are the lanes with an edge function
/// below zero and one above. Where one is, `min` and `max` return their second operand, so
/// the NaN drops out or comes through: either can clear the lane, but neither sets it,
/// since a least or greatest that is not NaN is one of the `e` and NaN compares false. A
/// lane with a NaN edge function misses anyway: its determinant (their sum) is NaN, and so
/// is its `t`, which the range test refuses. So the early miss is taken only where the
/// lanes miss, and the miss mask of the whole test is that of pbrt's sign test.
#[inline(always)]
fn surely_both_signs<L: Lanes>(e: &[L; 3]) -> u32 {
    let zero = L::splat(0.0);
    let (lo, hi) = (e[0].min(e[1]).min(e[2]), e[0].max(e[1]).max(e[2]));
    L::bitmask(lo.cmplt(zero) & hi.cmpgt(zero))
}

/// Three vectors of lanes as arrays.
#[inline(always)]
fn to_arrays<L: Lanes>(v: &[L; 3]) -> [L::Array; 3] {
    [v[0].to_array(), v[1].to_array(), v[2].to_array()]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::accel::bench::SplitMix64;

    /// `tris` (one to eight) as a leaf's rooms, the triangles' indices their positions.
    fn packets_of(tris: &[[Vec3; 3]]) -> Vec<Tri4> {
        let ids: Vec<u32> = (0..tris.len() as u32).collect();
        let (packets, n) = Tri4::leaf(tris, &ids);
        packets[..n].to_vec()
    }

    /// The leaf of `packets` (one or two, as [`packets_of`] makes them).
    fn leaf_of(packets: &[Tri4]) -> Leaf<'_> {
        match packets {
            [one] => Leaf::One(one),
            _ => Leaf::Two(packets.try_into().expect("two packets")),
        }
    }

    /// `$check::<L>(&mut counts)` for every lane width `L` this CPU runs, each compiled
    /// for its instructions; returns the counts.
    macro_rules! at_every_width {
        ($check:ident) => {{
            let mut counts = [0; 3];
            $check::<Vec4>(&mut counts);
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                unsafe fn avx2(counts: &mut [usize; 3]) {
                    $check::<crate::accel::lanes::Lanes8>(counts);
                }
                #[target_feature(enable = "avx2,avx512f")]
                unsafe fn avx512(counts: &mut [usize; 3]) {
                    $check::<crate::accel::lanes::Lanes16>(counts);
                }
                // SAFETY: each only where the CPU has its instructions.
                unsafe {
                    if std::is_x86_feature_detected!("avx2") {
                        avx2(&mut counts);
                    }
                    if std::is_x86_feature_detected!("avx512f") {
                        avx512(&mut counts);
                    }
                }
            }
            counts
        }};
    }

    /// The permutation makes z the axis of the direction's largest magnitude, with pbrt's
    /// tie rule (x before y before z only when strictly larger), and x, y follow cyclically.
    #[test]
    fn the_permutation_picks_pbrts_axis() {
        let cases = [
            (Vec3::new(3.0, -1.0, 2.0), 0),
            (Vec3::new(1.0, -3.0, 2.0), 1),
            (Vec3::new(1.0, 2.0, -3.0), 2),
            (Vec3::new(2.0, 2.0, 1.0), 1),
            (Vec3::new(2.0, 1.0, 2.0), 2),
            (Vec3::new(1.0, 2.0, 2.0), 2),
            (Vec3::new(1.0, 1.0, 1.0), 2),
            (Vec3::new(0.0, 0.0, 1.0), 2),
            (Vec3::new(-1.0, 0.0, 0.0), 0),
            (Vec3::new(0.0, 1.0, 0.0), 1),
        ];
        for (d, kz) in cases {
            let r = RayPre::new(&Ray { o: Vec3::ZERO, d });
            assert_eq!(r.k.0, [(kz + 1) % 3, (kz + 2) % 3, kz], "{d}");
        }
    }

    /// The table of [`Permutation::largest_bit`] is pbrt's branches, on every ordering of
    /// three magnitudes with ties, signs, zeros of both signs, infinities and NaN; and a
    /// packet's ORed bits name a permutation only where its rays share one.
    #[test]
    fn the_permutation_table_is_pbrts_branches() {
        let pbrt = |d: Vec3| {
            let a = d.abs();
            if a.x > a.y {
                if a.x > a.z {
                    0
                } else {
                    2
                }
            } else if a.y > a.z {
                1
            } else {
                2
            }
        };
        let values = [0.0, -0.0, 1.0, -1.0, 2.0, -2.0, f32::INFINITY, f32::NAN];
        let mut dirs = Vec::new();
        for x in values {
            for y in values {
                for z in values {
                    dirs.push(Vec3::new(x, y, z));
                }
            }
        }
        for &d in &dirs {
            assert_eq!(Permutation::of(d).0[2], pbrt(d), "{d}");
            assert_eq!(Permutation::largest_bit(d.into()), 1 << pbrt(d), "{d}");
        }
        for &a in &dirs {
            for &b in &dirs {
                let bits = Permutation::largest_bit(a.into()) | Permutation::largest_bit(b.into());
                let rays = [a, b].map(|d| Ray { o: Vec3::ZERO, d });
                assert_eq!(
                    Permutation::of_largest_bits(bits),
                    Permutation::shared(&rays),
                    "{a} {b}"
                );
            }
        }
        assert_eq!(Permutation::of_largest_bits(0), None);
    }

    /// A hit is kept when the range ends at its own `t`, or one unit in the last place
    /// beyond, and refused one unit before it: the range is decided on the returned `t`,
    /// so a closest hit does not depend on the order the triangles are met in (before,
    /// the rounded product `t_max * det` refused some hits at or below `t_max`).
    #[test]
    fn a_hit_is_kept_up_to_its_own_t() {
        let mut rng = SplitMix64(11);
        let mut v = || Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 - 1.0;
        let mut hits = 0;
        for _ in 0..20_000 {
            let tri = [v(), v(), v()];
            let o = v() * 4.0;
            let target = tri[0] * 0.3 + tri[1] * 0.3 + tri[2] * 0.4;
            let ray = Ray { o, d: target - o };
            if is_degenerate(&tri) || ray.d == Vec3::ZERO {
                continue;
            }
            let pre = RayPre::new(&ray);
            let Some((t, _)) = intersect(&pre, &tri, f32::INFINITY) else {
                continue;
            };
            hits += 1;
            let ulp = |k: i32| f32::from_bits((t.to_bits() as i32 + k) as u32);
            assert_eq!(
                intersect(&pre, &tri, t).map(|h| h.0),
                Some(t),
                "{ray:?} {tri:?}"
            );
            assert_eq!(intersect(&pre, &tri, ulp(1)).map(|h| h.0), Some(t));
            assert_eq!(intersect(&pre, &tri, ulp(-1)), None, "{ray:?} {tri:?}");
            let packet = packets_of(&[tri]);
            let four = intersect_packets(&RayLanes::<Vec4>::splat(&pre), leaf_of(&packet), 0, t);
            assert_eq!(four.map(|h| h.1), Some(t));
        }
        assert!(hits > 10_000, "{hits} hits");
    }

    /// A finite triangle whose sheared edge products overflow for the ray from the origin
    /// along +z (corners near 3e19), and an ordinary one behind it at `z` = 2.
    fn overflow_case() -> ([Vec3; 3], [Vec3; 3]) {
        let big = [
            Vec3::new(3e19, -3e19, 1.0),
            Vec3::new(-3e19, -3e19, 1.0),
            Vec3::new(0.0, 3e19, 1.0),
        ];
        let small = [
            Vec3::new(1.0, -1.0, 2.0),
            Vec3::new(-1.0, -1.0, 2.0),
            Vec3::new(0.0, 1.0, 2.0),
        ];
        (big, small)
    }

    /// A finite ray and a finite triangle whose sheared edge products overflow to
    /// infinity (corners near 3e19) give `1 / det` 0 and a NaN `t`: every form of the test
    /// misses it rather than report a hit at NaN (a reviewer's case), and the BVH with it
    /// still finds the ordinary triangle behind.
    #[test]
    fn overflowing_edge_products_miss_and_never_hit_at_nan() {
        let (big, small) = overflow_case();
        let ray = Ray {
            o: Vec3::ZERO,
            d: Vec3::Z,
        };
        let pre = RayPre::new(&ray);
        assert!(!is_degenerate(&big));
        assert_eq!(intersect(&pre, &big, f32::INFINITY), None);
        let pre4 = RayLanes::<Vec4>::splat(&pre);
        let inf = f32::INFINITY;
        let alone = packets_of(&[big]);
        assert_eq!(intersect_packets(&pre4, leaf_of(&alone), 0, inf), None);
        let both = packets_of(&[big, small]);
        let four = intersect_packets(&pre4, leaf_of(&both), 0, inf);
        assert_eq!(four.map(|h| (h.0, h.1)), Some((1, 2.0)));
        let [_, _, widths] = at_every_width!(overflow_misses_in_lanes);
        assert!(widths >= 1);
        let mut bvh = crate::accel::Bvh::build(&[big, small]);
        for kernel in crate::accel::bvh::Kernel::ALL {
            if kernel.is_supported() {
                bvh.set_kernel(kernel).unwrap();
                let mut c = crate::accel::Counters::default();
                let hit = crate::accel::Intersect::intersect(&bvh, &ray, f32::INFINITY, &mut c);
                assert_eq!(hit.map(|h| (h.tri, h.t)), Some((1, 2.0)), "{kernel:?}");
            }
        }
    }

    /// A leaf's packets tested as a single ray's traversal tests them ([`intersect_leaf`],
    /// on every kernel's lanes this CPU runs: both packets in one test or one after the
    /// other) answer exactly as the one-triangle test of each triangle: the nearest and on
    /// a tie the lowest. Leaves of one to eight triangles (partial last packets), rays
    /// through the fan's shared vertex and edges (exact zeros), finite ranges, a range
    /// ending exactly at the nearest hit, and ties across the two packets (a triangle
    /// repeated in both).
    #[test]
    fn a_leaf_in_lanes_answers_bit_for_bit_as_one_triangle_each() {
        let mut counts = [0; 3];
        leaf_agrees::<Vec4>(&mut counts);
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            #[target_feature(enable = "avx2")]
            unsafe fn avx2(counts: &mut [usize; 3]) {
                leaf_agrees::<crate::accel::lanes::Lanes8>(counts);
            }
            // SAFETY: AVX2 was detected just above.
            unsafe { avx2(&mut counts) };
        }
        let [hits, ties, cases] = counts;
        assert!(hits > cases / 10, "{hits} hits of {cases}");
        assert!(ties > 100, "{ties} ties across packets");
    }

    /// [`a_leaf_in_lanes_answers_bit_for_bit_as_one_triangle_each`] at `H`'s width; counts
    /// hits, hits on a triangle repeated across the packets, and cases.
    #[inline(always)]
    fn leaf_agrees<H: Lanes>(counts: &mut [usize; 3]) {
        let bits = |h: Option<(u32, f32, Vec3)>| {
            h.map(|(i, t, b)| (i, t.to_bits(), b.to_array().map(f32::to_bits)))
        };
        let mut rng = SplitMix64(7);
        let mut v = || Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 - 1.0;
        for round in 0..4000 {
            // A fan of triangles about one vertex, so rays through it hit exact zeros.
            let n = 1 + round % 8;
            let c = v();
            let ring: Vec<Vec3> = (0..=n).map(|_| v()).collect();
            let mut tris: Vec<[Vec3; 3]> = (0..n).map(|i| [c, ring[i], ring[i + 1]]).collect();
            let repeated = n > 4 && round % 3 == 0;
            if repeated {
                tris[4] = tris[3];
            }
            if tris.iter().any(is_degenerate) {
                continue;
            }
            let leaf = packets_of(&tris);
            // Every lane names its triangle, the spare ones the last.
            for lane in 0..4 * leaf.len() {
                assert_eq!(leaf_of(&leaf).id(lane), lane.min(n - 1) as u32);
            }
            let o = v() * 3.0;
            let mid = tris[n / 2][0] * 0.2 + tris[n / 2][1] * 0.3 + tris[n / 2][2] * 0.5;
            for target in [c, (c + ring[1]) * 0.5, v(), mid] {
                let ray = Ray { o, d: target - o };
                if ray.d == Vec3::ZERO {
                    continue;
                }
                let pre = RayPre::new(&ray);
                let lanes = RayLanes::splat(&pre);
                let nearest = |t_max: f32| {
                    let mut best: Option<(u32, f32, Vec3)> = None;
                    for (i, tri) in tris.iter().enumerate() {
                        if let Some((t, b)) = intersect_soa(&pre, &TriSoa::new(tri), t_max) {
                            if best.is_none_or(|best| t < best.1) {
                                best = Some((i as u32, t, b));
                            }
                        }
                    }
                    best
                };
                let at = nearest(f32::INFINITY).map_or(1.0, |h| h.1);
                for t_max in [f32::INFINITY, 1.0, 0.5, at] {
                    // The traversal's leaf test (`Bvh::traverse_body`); spare lanes repeat
                    // the last triangle.
                    let view = leaf_of(&leaf);
                    let got = intersect_leaf::<H>(&lanes, view, t_max)
                        .map(|(lane, t, b)| (view.id(lane), t, b));
                    let want = nearest(t_max);
                    assert_eq!(bits(got), bits(want), "{ray:?} {tris:?} t_max {t_max}");
                    counts[0] += want.is_some() as usize;
                    counts[1] += (repeated && want.is_some_and(|w| w.0 == 3)) as usize;
                    counts[2] += 1;
                }
            }
        }
    }

    /// Rays in lanes answer for each triangle of a leaf (of one to eight, so of one packet
    /// or two) exactly as each ray's one-triangle test, bit for bit, at every width this
    /// CPU runs: rays from nearby origins aimed at a fan's shared vertex and edges'
    /// midpoints (exact zeros, decided in f64 lane by lane) and elsewhere, with ranges that
    /// differ between the rays and lanes left spare.
    #[test]
    fn ray_lanes_answer_bit_for_bit_as_each_ray_alone() {
        let [hits, aimed, cases] = at_every_width!(lanes_agree);
        assert!(hits > cases / 10, "{hits} hits of {cases}");
        assert!(
            aimed > cases / 3,
            "{aimed} rays aimed at a shared vertex or edge"
        );
    }

    /// [`RayLanes::new`] of `rays` (one to `L::LANES`, spare lanes repeating the last), as
    /// a packet's frame gives it their origins and directions.
    #[inline(always)]
    fn lanes_of<L: Lanes>(rays: &[Ray], k: Permutation) -> RayLanes<L> {
        let (mut o, mut d, mut inv) = (
            [L::Array::default(); 3],
            [L::Array::default(); 3],
            [L::Array::default(); 3],
        );
        for i in 0..L::LANES as usize {
            let r = &rays[i.min(rays.len() - 1)];
            for a in 0..3 {
                o[a].as_mut()[i] = r.o[a];
                d[a].as_mut()[i] = r.d[a];
                inv[a].as_mut()[i] = 1.0 / r.d[a];
            }
        }
        // A macro, not a closure (see [`Lanes`]).
        macro_rules! lanes {
            ($v:expr) => {
                [
                    L::from_array($v[0]),
                    L::from_array($v[1]),
                    L::from_array($v[2]),
                ]
            };
        }
        RayLanes::new(&lanes!(o), &lanes!(d), &lanes!(inv), k)
    }

    /// [`ray_lanes_answer_bit_for_bit_as_each_ray_alone`] at `L`'s width; counts hits,
    /// rays aimed at the fan's shared vertex or an edge's midpoint, and cases.
    #[inline(always)]
    fn lanes_agree<L: Lanes>(counts: &mut [usize; 3]) {
        let bits =
            |h: Option<(f32, Vec3)>| h.map(|(t, b)| (t.to_bits(), b.to_array().map(f32::to_bits)));
        let mut rng = SplitMix64(5);
        let mut v = || Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 - 1.0;
        for round in 0..1000 {
            let c = v();
            // Leaves of one to eight triangles: one packet, or two in rows of eight lanes.
            let ring: [Vec3; 9] = std::array::from_fn(|_| v());
            let n = 1 + round % 8;
            let tris: Vec<[Vec3; 3]> = (0..n).map(|i| [c, ring[i], ring[i + 1]]).collect();
            if tris.iter().any(is_degenerate) {
                continue;
            }
            let packets = packets_of(&tris);
            let o = v() * 3.0;
            // Each ray from its own origin, with what it was aimed at (0: the vertex, 1: an
            // edge's midpoint, 2: anywhere).
            let mut rays = Vec::new();
            for i in 0..L::LANES as usize {
                let kind = i % 3;
                let target = match kind {
                    0 => c,
                    1 => (c + ring[i % 5]) * 0.5,
                    _ => v(),
                };
                let o = o + v() * 0.01;
                if target != o {
                    rays.push((Ray { o, d: target - o }, kind));
                }
            }
            // The rays of the first one's permutation, some lanes spare.
            let k = Permutation::of(rays[0].0.d);
            rays.retain(|(r, _)| Permutation::of(r.d) == k);
            rays.truncate(L::LANES as usize - round % 3);
            let (kinds, rays): (Vec<usize>, Vec<Ray>) = rays.iter().map(|&(r, k)| (k, r)).unzip();
            let lanes = lanes_of::<L>(&rays, k);
            let ranges = [f32::INFINITY, 1.0, 0.5, 2.0];
            let mut t = L::Array::default();
            for (i, t) in t.as_mut().iter_mut().enumerate() {
                *t = ranges[i.min(rays.len() - 1) % 4];
            }
            for (lane, tri) in tris.iter().enumerate() {
                let got = intersect_lanes(&lanes, leaf_of(&packets), lane, L::from_array(t));
                for (i, ray) in rays.iter().enumerate() {
                    let want = intersect_soa(&RayPre::new(ray), &TriSoa::new(tri), t.as_ref()[i]);
                    let mut lane_hit = None;
                    if let Some(h) = &got {
                        if h.mask() & (1 << i) != 0 {
                            lane_hit = Some(h.hit(i));
                        }
                    }
                    assert_eq!(bits(lane_hit), bits(want), "{ray:?} {tri:?}");
                    counts[0] += want.is_some() as usize;
                    counts[1] += (kinds[i] < 2) as usize;
                    counts[2] += 1;
                }
            }
        }
    }

    /// The overflowing triangle of
    /// [`overflowing_edge_products_miss_and_never_hit_at_nan`] in lanes at `L`'s width: a
    /// miss, and the ordinary triangle behind it a hit at 2, in a leaf of one packet and in
    /// the second packet of a leaf of two.
    #[inline(always)]
    fn overflow_misses_in_lanes<L: Lanes>(counts: &mut [usize; 3]) {
        let (big, small) = overflow_case();
        let ray = Ray {
            o: Vec3::ZERO,
            d: Vec3::Z,
        };
        let lanes = lanes_of::<L>(&[ray], Permutation::of(ray.d));
        let t = L::splat(f32::INFINITY);
        let packet = packets_of(&[big, small]);
        let leaf = leaf_of(&packet);
        assert!(intersect_lanes(&lanes, leaf, 0, t).is_none());
        let mut behind = None;
        if let Some(h) = intersect_lanes(&lanes, leaf, 1, t) {
            behind = Some(h.hit(0).0);
        }
        assert_eq!(behind, Some(2.0));
        // The same in a leaf of two packets, the overflowing triangle in the second's
        // lanes: by rays in lanes and by the single ray's leaf test at this width.
        let two = packets_of(&[small, small, small, small, big, small]);
        let leaf = leaf_of(&two);
        assert!(intersect_lanes(&lanes, leaf, 4, t).is_none());
        assert_eq!(
            intersect_lanes(&lanes, leaf, 5, t).map(|h| h.hit(0).0),
            Some(2.0)
        );
        let alone = packets_of(&[big, big, big, big, big, small]);
        let pre = RayLanes::splat(&RayPre::new(&ray));
        let got = intersect_leaf::<L>(&pre, leaf_of(&alone), f32::INFINITY);
        assert_eq!(got.map(|h| (h.0, h.1)), Some((5, 2.0)));
        counts[2] += 1;
    }
}
