//! The quadratic Lagrange triangle ("lagrange-quadratic"): the closed form of the paper's
//! idea on a triangle, added by lagrt (`PAPER.md` section 4).
//!
//! The 6-node quadratic Lagrange element (P2) over the barycentrics `w` of a hit
//! interpolates three vertex normals `N_i` and three mid-edge normals `M_ij`:
//!
//! `N = sum_i w_i (2 w_i - 1) N_i + sum_{i<j} 4 w_i w_j M_ij`, normalised.
//!
//! Choices, where the spec leaves them open:
//! - Vertex normals follow the paper's rule (plain mean of the unit polygon normals,
//!   [`NormalWeight::Mean`]), as phong uses them; a cancelled vertex normal (both sides
//!   of a sheet) is replaced by the face normal at hit time, as phong does.
//! - Edges are those of the traced triangles, so the diagonal of a fan-triangulated quad
//!   has its own mid-edge normal too (both halves share it, like any other edge).
//! - One mid-edge normal per undirected edge, shared by every triangle on it, so the field
//!   is continuous across edges wherever the vertex normals are. Rules ([`MidEdgeRule`]):
//!   `average` is the normalised mean of the two vertex normals; `pn` is the PN-triangle
//!   rule of Vlachos et al. 2001, `normalise(N_i + N_j - v_ij (P_j - P_i))` with
//!   `v_ij = 2 (P_j - P_i).(N_i + N_j) / |P_j - P_i|^2` (symmetric in i and j); `faces` is
//!   the normalised mean of the polygon normals of every triangle on the edge (one on a
//!   boundary, all of them on a non-manifold edge).
//! - Robustness: for `average` and `pn` a cancelled vertex normal is replaced by the edge's
//!   `faces` normal; a mid-edge normal that still cancels (or a rule that degenerates) falls
//!   back along `pn` -> `average` -> `faces`, and where even the face normals cancel each
//!   triangle on the edge uses its own face normal there. An interpolated normal that
//!   vanishes falls back to the face normal. Results are always unit and finite.
//! - Memory and speed: the mid-edge normals are computed once per edge and copied into
//!   each triangle, quantised to three 16-bit snorm components each ([`encode_normal`]:
//!   18 bytes per triangle beyond phong's vertex normals, angular error under 0.002 degrees,
//!   far below the method's accuracy), so a hit reads them in one place with no
//!   indirection or branch. Decoding is an integer-to-float conversion: the snorm scale is
//!   folded into the P2 mid-edge weights, and the normalisation of the interpolated normal
//!   absorbs the quantised normals' length error (under 3e-5). O(1) per hit, no search.
//! - Shadow rays start from Hanika's terminator point over the vertex normals, as phong's.

use glam::{Vec3, Vec3A};

#[cfg(target_arch = "x86_64")]
use super::phong::WideCorners;
use super::phong::{
    normalize_lanes_or_else, normalize_or_else, shadow_point_a, terminator_point_a, wide_corners,
    PhongField,
};
use super::{normal_and_shadow_point, LaneHit, ShadingField, Sse41, SurfacePoint, TriMesh};
use crate::accel::bvh_pages::{whole_huge_pages, PageVec};
use crate::mesh::topology::EdgeMap;
use crate::mesh::PolyMesh;
use crate::method::{MidEdgeRule, NormalWeight};

/// Vertex normals, one mid-edge normal per edge and each triangle's three edges.
#[derive(Debug, Clone)]
pub struct LagrangeQuadraticField {
    /// The vertex normals (and the phong corner-normal fallback). Private, so that
    /// `lanes_len` stays true of them.
    phong: PhongField,
    /// Per triangle, the unit mid-edge normals of its edges from corner 0 to 1, 1 to 2 and
    /// 2 to 0, [`encode_normal`]d: the same value in every triangle on an edge, except where
    /// the face normals across it cancel and each triangle keeps its own. In memory offered
    /// for transparent huge pages: 18 bytes a triangle are 5.9 MB of fresh memory on 327,680
    /// triangles, whose first touches as 4 KB pages (1,440 page faults) were a measurable
    /// share of the preparation, as they were of the BVH build.
    pub(crate) mid_edge_normals: PageVec<[QNormal; 3]>,
    /// Whether a vertex normal of a traced triangle cancelled (is zero), so that a hit must
    /// check its corners for the face-normal fallback; where none did (every closed smooth
    /// mesh), a hit reads its three vertex normals as they are.
    cancelled: bool,
    /// The count of vertex normals where none cancelled, else 0: a mesh whose vertex count
    /// is at most this has a vertex normal a vertex, as they are, so one comparison of a
    /// hit's checked corners ([`WideCorners::vertex_count`]) against it stands for the
    /// check of `cancelled` and for [`WideCorners::load`]'s of the normals' length.
    ///
    /// [`WideCorners::vertex_count`]: super::phong::WideCorners::vertex_count
    /// [`WideCorners::load`]: super::phong::WideCorners::load
    lanes_len: usize,
}

/// A unit normal quantised to three 16-bit snorm components (`i16::MAX` is 1).
pub type QNormal = [i16; 3];

/// The snorm scale of a [`QNormal`] component.
const Q_SCALE: f32 = i16::MAX as f32;

/// Quantise a normal's direction to a [`QNormal`]: normalised first (robustly for tiny
/// inputs; a vector already unit to within 5e-7 is kept as it is), each component rounded
/// to the nearest snorm16 step (ties to even). Zero or non-finite input encodes `+Z`, so
/// every code decodes to a unit, finite normal.
pub fn encode_normal(v: Vec3) -> QNormal {
    let u = if (v.length_squared() - 1.0).abs() < 1e-6 {
        v
    } else {
        let a = v.abs().max_element();
        if a > 0.0 && a.is_finite() {
            (v / a).normalize()
        } else {
            Vec3::Z
        }
    };
    u.to_array().map(snorm16)
}

/// `c` in [-1, 1] (clamped) as the nearest snorm16 step, ties to even. Adding 1.5 * 2^23
/// to `c * i16::MAX` leaves the sum no fraction bits, so the addition rounds, and the low
/// 16 bits of the sum's mantissa are then the rounded value in two's complement (the
/// 2^22 the sum also holds is a multiple of 2^16). Where `f32::round` and a saturating
/// cast are a libm call and a few branches on baseline x86-64, this is an add and a move.
#[inline(always)]
fn snorm16(c: f32) -> i16 {
    (c.clamp(-1.0, 1.0) * Q_SCALE + SNORM_SHIFT).to_bits() as u16 as i16
}

/// 1.5 * 2^23, the shift that rounds a scaled component to its [`snorm16`] step.
const SNORM_SHIFT: f32 = 12_582_912.0;

/// The quantised components of `q` as floats, not yet scaled by `1 / i16::MAX`.
#[inline(always)]
fn raw(q: QNormal) -> Vec3A {
    Vec3A::new(q[0] as f32, q[1] as f32, q[2] as f32)
}

/// [`raw`] of a triangle's three mid-edge normals. Under SSE2 each is one load of whole
/// lanes (8 bytes at components 0 and 3 of the 18-byte record, 4 bytes and one 16-bit
/// insert at component 6, all inside the record), sign-extended and converted four lanes
/// at a time: 13 instructions where nine element loads and conversions and their packing
/// took 24. With `sse41` each load is sign-extended as it is made (`pmovsxwd`), the third
/// at component 5 and its lanes moved down by one, so that it too stays inside the
/// record: 7 instructions. The fourth lane holds the next component (or zero, or the
/// last one again), which the P2 sum and its normalisation never move into the first
/// three, so the result is [`raw`]'s bit for bit (a test compares them).
#[inline(always)]
fn raw3(q: &[QNormal; 3], sse41: Option<Sse41>) -> [Vec3A; 3] {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{
            _mm_cvtepi32_ps, _mm_insert_epi16, _mm_loadu_si32, _mm_loadu_si64, _mm_srai_epi32,
            _mm_unpacklo_epi16,
        };
        let c = q.as_ptr().cast::<i16>();
        if let Some(sse41) = sse41 {
            // SAFETY: the token says the CPU has SSE4.1; the loads read components 0-3,
            // 3-6 and 5-8 of the nine `i16`s that `q` borrows, through a pointer derived
            // from all of `q`.
            return unsafe { raw3_sse41(c, sse41) };
        }
        // SAFETY: SSE2 is part of x86-64; the loads read components 0-3, 3-6 and 6-7 of
        // the nine `i16`s that `q` borrows, through a pointer derived from all of `q`.
        unsafe {
            let widen = |v| {
                Vec3A::from(_mm_cvtepi32_ps(_mm_srai_epi32::<16>(_mm_unpacklo_epi16(
                    v, v,
                ))))
            };
            let m2 = _mm_insert_epi16::<2>(_mm_loadu_si32(c.add(6).cast()), i32::from(q[2][2]));
            [
                widen(_mm_loadu_si64(c.cast())),
                widen(_mm_loadu_si64(c.add(3).cast())),
                widen(m2),
            ]
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = sse41;
        q.map(raw)
    }
}

/// [`raw3`] of the nine components at `c` with SSE4.1.
///
/// # Safety
///
/// The CPU has SSE4.1 (which `_proof` says), and `c` reads nine `i16`s.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn raw3_sse41(c: *const i16, _proof: Sse41) -> [Vec3A; 3] {
    use std::arch::x86_64::{_mm_cvtepi32_ps, _mm_shuffle_ps};
    // SAFETY: the caller's CPU has SSE4.1 and `c` reads components 0-8, so the four
    // from 0, 3 and 5.
    unsafe {
        let m2 = _mm_cvtepi32_ps(widen4(c.add(5)));
        [
            _mm_cvtepi32_ps(widen4(c)).into(),
            _mm_cvtepi32_ps(widen4(c.add(3))).into(),
            _mm_shuffle_ps::<0b11_11_10_01>(m2, m2).into(),
        ]
    }
}

/// The four `i16`s at `c`, sign-extended into 32-bit lanes by SSE4.1's `pmovsxwd` (a
/// function, not a closure, so that it is compiled with its caller's target features).
///
/// # Safety
///
/// The CPU has SSE4.1, and `c` reads four `i16`s.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn widen4(c: *const i16) -> std::arch::x86_64::__m128i {
    use std::arch::x86_64::{_mm_cvtepi16_epi32, _mm_loadu_si64};
    // SAFETY: as the caller says.
    unsafe { _mm_cvtepi16_epi32(_mm_loadu_si64(c.cast())) }
}

/// Decode a [`QNormal`]: unit to within 3e-5 and within 0.002 degrees of the encoded
/// direction.
#[inline]
pub fn decode_normal(q: QNormal) -> Vec3 {
    (raw(q) * Q_SCALE.recip()).into()
}

impl LagrangeQuadraticField {
    /// The field of `tri` (the triangles of `poly`) with mid-edge normals by `rule`.
    ///
    /// Where an edge's rule needs only its two end points and their vertex normals (every
    /// edge of a closed smooth mesh under `pn` and `average`), each triangle computes the
    /// normal itself, from the end points in index order, so every triangle on the edge
    /// gets the same bits without an edge map. The edge map is built only when some edge
    /// needs the faces on it: the `faces` rule, a cancelled vertex normal, or a rule that
    /// degenerates. Triangles go four at a time through SSE or AVX2 lanes, with the scalar
    /// [`corner_normal`] for the rest and for any corner off the common path.
    pub fn new(poly: &PolyMesh, tri: &TriMesh, rule: MidEdgeRule) -> Self {
        let phong = PhongField::of(poly, tri, NormalWeight::Mean);
        let vn = &phong.vertex_normals;
        let mut mid_edge_normals = PageVec::new();
        mid_edge_normals.reserve(whole_huge_pages::<[QNormal; 3]>(tri.tris.len()));
        let mut needs_faces = Vec::new();
        let batched =
            batch_mid_edge_normals(tri, vn, rule, &mut mid_edge_normals, &mut needs_faces);
        for t in batched..tri.tris.len() {
            let out: [QNormal; 3] =
                std::array::from_fn(|k| corner_normal(tri, vn, t, k, rule, &mut needs_faces));
            mid_edge_normals.push(out);
        }
        // A cancelled vertex normal makes both edges of its triangle at that vertex need
        // their faces (in the lanes too: such a lane is not kept), so where none is pushed,
        // no traced triangle has one.
        let cancelled = !needs_faces.is_empty();
        if cancelled {
            let edges = tri.edge_map();
            for corner in needs_faces {
                let e = edges.corner_edges[corner] as usize;
                let m = mid_edge_normal(tri, vn, &edges, e, rule);
                let t = corner / 3;
                mid_edge_normals[t][corner % 3] = encode_normal(if m == Vec3::ZERO {
                    tri.face_normal(t as u32)
                } else {
                    m
                });
            }
        }
        LagrangeQuadraticField {
            lanes_len: if cancelled {
                0
            } else {
                phong.vertex_normals.len()
            },
            phong,
            mid_edge_normals,
            cancelled,
        }
    }

    /// The vertex normals and phong's field over them.
    pub fn phong(&self) -> &PhongField {
        &self.phong
    }

    /// [`PhongField::corner_normals`] of `tri`: the vertex normals as they are where none
    /// cancelled (the same values, without the face normal's load and three selects).
    ///
    /// The normals are indexed through a slice as long as `mesh`'s positions (one vertex
    /// normal a position, so the slice is all of them), which makes each index's bounds
    /// check the one that reading the corner positions of `tri` makes: where a hit has
    /// read them already (its hit point, the terminator point), the compiler drops the
    /// second check as the same comparison.
    #[inline(always)]
    fn corner_normals(&self, mesh: &TriMesh, tri: u32) -> [Vec3; 3] {
        if self.cancelled {
            return self.phong.corner_normals(mesh, tri);
        }
        let [a, b, c] = mesh.tris[tri as usize];
        let n = &self.phong.vertex_normals[..mesh.positions.len()];
        [n[a as usize], n[b as usize], n[c as usize]]
    }

    /// [`Self::corner_normals`] in SIMD registers' layout, each one 16-byte load where
    /// none cancelled and no corner is the last vertex ([`wide_corners`]; the fourth lanes
    /// hold the next normals' first components, which the P2 sum and its normalisation
    /// never move into the first three).
    #[inline(always)]
    fn corner_normals_a(&self, mesh: &TriMesh, tri: u32) -> [Vec3A; 3] {
        if !self.cancelled {
            let n = &self.phong.vertex_normals[..mesh.positions.len()];
            if let Some(n) = wide_corners(n, mesh.tris[tri as usize]) {
                return n;
            }
        }
        self.corner_normals(mesh, tri).map(Vec3A::from)
    }
}

/// The mid-edge normals of the first triangles of `tri`, [`BATCH_TRIS`] at a time through
/// [`EdgeLanes`], into `out` (which must be empty): how many triangles that is (a multiple of
/// [`BATCH_TRIS`]; none under the `faces` rule, which needs the edge map for every edge).
/// A corner off the lanes' common path takes [`corner_normal`], which pushes it onto
/// `needs_faces` where the end points are not enough.
#[cfg(target_arch = "x86_64")]
fn batch_mid_edge_normals(
    tri: &TriMesh,
    vn: &[Vec3],
    rule: MidEdgeRule,
    out: &mut PageVec<[QNormal; 3]>,
    needs_faces: &mut Vec<usize>,
) -> usize {
    let batched = match rule {
        MidEdgeRule::Faces => 0,
        _ => tri.tris.len() / BATCH_TRIS * BATCH_TRIS,
    };
    if batched == 0 {
        return 0;
    }
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        unsafe { batches_avx2(tri, vn, rule, batched, out, needs_faces) };
    } else {
        batches(tri, vn, rule, batched, out, needs_faces);
    }
    batched
}

/// [`batches`] compiled for AVX2: the same IEEE operations (no fused multiply-adds), so
/// the same bits, in VEX's three-operand forms, which spare the register copies that
/// SSE's two-operand ones need wherever an input lives on.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn batches_avx2(
    tri: &TriMesh,
    vn: &[Vec3],
    rule: MidEdgeRule,
    batched: usize,
    out: &mut PageVec<[QNormal; 3]>,
    needs_faces: &mut Vec<usize>,
) {
    batches(tri, vn, rule, batched, out, needs_faces)
}

/// The first `batched` triangles' mid-edge normals for [`batch_mid_edge_normals`].
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn batches(
    tri: &TriMesh,
    vn: &[Vec3],
    rule: MidEdgeRule,
    batched: usize,
    out: &mut PageVec<[QNormal; 3]>,
    needs_faces: &mut Vec<usize>,
) {
    debug_assert!(out.is_empty() && batched.is_multiple_of(BATCH_TRIS));
    let (p, n) = (&tri.positions[..], &vn[..tri.positions.len()]);
    for t0 in (0..batched).step_by(BATCH_TRIS) {
        // Placeholders, overwritten in place by the lanes' stores while in the cache: the
        // lanes write each triangle's 18 bytes from registers, with no copy between.
        out.resize(t0 + BATCH_TRIS, [[0; 3]; 3]);
        let batch: &mut [[QNormal; 3]; BATCH_TRIS] =
            (&mut out[t0..]).try_into().expect("a whole batch");
        // A batch with a corner at the last vertex (whose entries have no next one for a
        // whole-lane load) goes to the scalar code whole.
        let kept = match EdgeLanes::gather(tri, p, n, t0) {
            Some(lanes) => lanes.encode(rule, batch),
            None => [0; 3],
        };
        for (k, kept) in kept.into_iter().enumerate() {
            if kept == 0b1111 {
                continue;
            }
            for (t, m) in batch.iter_mut().enumerate() {
                if kept & (1 << t) == 0 {
                    m[k] = corner_normal(tri, vn, t0 + t, k, rule, needs_faces);
                }
            }
        }
    }
}

/// Without SSE lanes every triangle takes the scalar [`corner_normal`]: none batched.
#[cfg(not(target_arch = "x86_64"))]
fn batch_mid_edge_normals(
    _tri: &TriMesh,
    _vn: &[Vec3],
    _rule: MidEdgeRule,
    _out: &mut PageVec<[QNormal; 3]>,
    _needs_faces: &mut Vec<usize>,
) -> usize {
    0
}

/// The encoded mid-edge normal of corner `k` of triangle `t` (the edge from corner `k` to
/// `k + 1`) from the edge's end points in index order; where they are not enough, the
/// corner is pushed onto `needs_faces` and a placeholder returned.
fn corner_normal(
    tri: &TriMesh,
    vn: &[Vec3],
    t: usize,
    k: usize,
    rule: MidEdgeRule,
    needs_faces: &mut Vec<usize>,
) -> QNormal {
    let c = tri.tris[t];
    let (a, b) = (c[k], c[(k + 1) % 3]);
    let [lo, hi] = [a.min(b) as usize, a.max(b) as usize];
    let m = from_end_points(vn[lo], vn[hi], tri.positions[hi] - tri.positions[lo], rule);
    if m == Vec3::ZERO {
        needs_faces.push(3 * t + k);
    }
    encode_normal(m)
}

/// Triangles per [`EdgeLanes`] batch: one SSE vector a component.
#[cfg(target_arch = "x86_64")]
const BATCH_TRIS: usize = 4;

/// The corners of [`BATCH_TRIS`] consecutive triangles in SSE lanes, one vector a corner
/// and component (lane `t` of `n[c][axis]` is the vertex normal at corner `c` of triangle
/// `t`), so that [`from_end_points`] and [`encode_normal`] of each corner's edge run four
/// triangles an instruction, written out in intrinsics: the compiler's vectorisation of
/// eight-lane loops spilled most of its registers (425 instructions an edge and eight
/// triangles, 116 of them register copies and spills).
///
/// The lanes take an edge's end points in corner order, where the scalar code orders them
/// by vertex index so that both triangles on the edge compute the same bits. Swapping the
/// end points changes no bit of the codes: `N_i + N_j` commutes; the edge vector `d`
/// changes sign exactly where its coordinates differ (rounding to nearest is symmetric), so
/// `d.s` and `v` do too and `d.d` does not, and `v d` keeps its bits. Where two
/// coordinates are equal, `x - x` is `+0` in either order, so a zero component of `v d`
/// and of the normal may change sign; no code sees that (both zeros encode to 0, and the
/// unit-length test squares). The other operations are the scalar ones in the same order,
/// so every lane has the scalar codes (a test compares them).
#[cfg(target_arch = "x86_64")]
struct EdgeLanes {
    /// The corners' vertex normals.
    n: [[std::arch::x86_64::__m128; 3]; 3],
    /// The corners' positions.
    p: [[std::arch::x86_64::__m128; 3]; 3],
}

#[cfg(target_arch = "x86_64")]
impl EdgeLanes {
    /// The corners of triangles `t0 .. t0 + BATCH_TRIS`, their positions from `p` and
    /// vertex normals from `n` (as long as `p`): each corner's entry one 16-byte load
    /// ([`WideCorners`], under the triangle's one set of index checks), the four
    /// triangles' entries at a corner transposed in registers (three rows of a 4x4
    /// transpose; the fourth lanes, the next entries' first components, are dropped).
    /// `None` where a corner is the last vertex. Read from the arrays themselves, where a
    /// temporary 32-byte record a vertex (position and normal side by side) cost a pass
    /// over the vertices and 5.2 MB of fresh pages on icosphere:7.
    #[inline(always)]
    fn gather(tri: &TriMesh, p: &[Vec3], n: &[Vec3], t0: usize) -> Option<Self> {
        let t: &[[u32; 3]; BATCH_TRIS] = tri.tris[t0..t0 + BATCH_TRIS]
            .try_into()
            .expect("a whole batch");
        let len = p.len();
        let w = [
            WideCorners::new(t[0], len)?,
            WideCorners::new(t[1], len)?,
            WideCorners::new(t[2], len)?,
            WideCorners::new(t[3], len)?,
        ];
        let [p0, p1, p2, p3] = [w[0].load(p), w[1].load(p), w[2].load(p), w[3].load(p)];
        let [n0, n1, n2, n3] = [w[0].load(n), w[1].load(n), w[2].load(n), w[3].load(n)];
        Some(EdgeLanes {
            n: [
                transpose3([n0[0], n1[0], n2[0], n3[0]]),
                transpose3([n0[1], n1[1], n2[1], n3[1]]),
                transpose3([n0[2], n1[2], n2[2], n3[2]]),
            ],
            p: [
                transpose3([p0[0], p1[0], p2[0], p3[0]]),
                transpose3([p0[1], p1[1], p2[1], p3[1]]),
                transpose3([p0[2], p1[2], p2[2], p3[2]]),
            ],
        })
    }

    /// Every triangle's [`encode_normal`]`(`[`from_end_points`]`(..))` by `rule` (`Average`
    /// or `Pn`) for its edge from corner `k` to `k + 1`, as `out[t][k]`, and per corner the
    /// mask of the lanes that took the common path (bit `t` for triangle `t`): both vertex
    /// normals present, the mean not cancelled, the result unit to within
    /// [`encode_normal`]'s tolerance. A lane that did not holds a placeholder, which the
    /// caller replaces by the scalar code's result.
    ///
    /// Where the PN reflection `r = s - v d` is not finite (a zero-length edge), the scalar
    /// code takes the mean `s / |s|` instead; here `r / |s|` is not finite either, fails
    /// the unit test and so leaves the lane to the scalar code, which spares every lane
    /// the choice.
    #[inline(always)]
    fn encode(&self, rule: MidEdgeRule, out: &mut [[QNormal; 3]; BATCH_TRIS]) -> [i32; 3] {
        use std::arch::x86_64::{
            _mm_add_ps, _mm_and_ps, _mm_castps_si128, _mm_castsi128_ps, _mm_cmpgt_ps, _mm_cmplt_ps,
            _mm_div_ps, _mm_max_ps, _mm_min_ps, _mm_movemask_ps, _mm_mul_ps, _mm_set1_epi32,
            _mm_set1_ps, _mm_setzero_si128, _mm_sqrt_ps, _mm_sub_ps,
        };
        let present = [present(self.n[0]), present(self.n[1]), present(self.n[2])];
        let mut kept = [0; 3];
        // SAFETY: SSE2 is part of x86-64.
        let q = unsafe {
            let mut q = [[_mm_setzero_si128(); 3]; 3];
            let abs = _mm_castsi128_ps(_mm_set1_epi32(i32::MAX));
            for k in 0..3 {
                let (a, b) = (k, (k + 1) % 3);
                let (ni, nj, pi, pj) = (self.n[a], self.n[b], self.p[a], self.p[b]);
                let d = [
                    _mm_sub_ps(pj[0], pi[0]),
                    _mm_sub_ps(pj[1], pi[1]),
                    _mm_sub_ps(pj[2], pi[2]),
                ];
                let s = [
                    _mm_add_ps(ni[0], nj[0]),
                    _mm_add_ps(ni[1], nj[1]),
                    _mm_add_ps(ni[2], nj[2]),
                ];
                let len = _mm_sqrt_ps(dot3(s, s));
                let num = if rule == MidEdgeRule::Pn {
                    let v = _mm_div_ps(_mm_mul_ps(_mm_set1_ps(2.0), dot3(d, s)), dot3(d, d));
                    [
                        _mm_sub_ps(s[0], _mm_mul_ps(v, d[0])),
                        _mm_sub_ps(s[1], _mm_mul_ps(v, d[1])),
                        _mm_sub_ps(s[2], _mm_mul_ps(v, d[2])),
                    ]
                } else {
                    s
                };
                let m = [
                    _mm_div_ps(num[0], len),
                    _mm_div_ps(num[1], len),
                    _mm_div_ps(num[2], len),
                ];
                let off = _mm_and_ps(_mm_sub_ps(dot3(m, m), _mm_set1_ps(1.0)), abs);
                let unit = _mm_cmplt_ps(off, _mm_set1_ps(1e-6));
                let len_ok = _mm_and_ps(
                    _mm_cmpgt_ps(len, _mm_set1_ps(2e-4)),
                    _mm_cmplt_ps(len, _mm_set1_ps(f32::INFINITY)),
                );
                let fast = _mm_and_ps(_mm_and_ps(present[a], present[b]), _mm_and_ps(len_ok, unit));
                kept[k] = _mm_movemask_ps(fast);
                // `snorm16` lane by lane: clamped (the kept lanes are finite, where the
                // minimum and maximum are `f32::clamp`), scaled and shifted, the code in
                // each lane's low 16 bits.
                for c in 0..3 {
                    let clamped = _mm_min_ps(_mm_max_ps(m[c], _mm_set1_ps(-1.0)), _mm_set1_ps(1.0));
                    let shifted = _mm_add_ps(
                        _mm_mul_ps(clamped, _mm_set1_ps(Q_SCALE)),
                        _mm_set1_ps(SNORM_SHIFT),
                    );
                    q[k][c] = _mm_castps_si128(shifted);
                }
            }
            q
        };
        store_codes(q, out);
        kept
    }
}

/// Rows 0-2 of the 4x4 transpose of `v`: the first three components of four vectors, one
/// vector a component (the fourth lanes dropped).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn transpose3(v: [Vec3A; 4]) -> [std::arch::x86_64::__m128; 3] {
    use std::arch::x86_64::{_mm_movehl_ps, _mm_movelh_ps, _mm_unpackhi_ps, _mm_unpacklo_ps};
    let [a, b, c, d] = [v[0].into(), v[1].into(), v[2].into(), v[3].into()];
    // SAFETY: SSE2 is part of x86-64.
    unsafe {
        // a0 b0 a1 b1, c0 d0 c1 d1 and a2 b2 a3 b3, c2 d2 c3 d3.
        let (ab, cd) = (_mm_unpacklo_ps(a, b), _mm_unpacklo_ps(c, d));
        let (ab2, cd2) = (_mm_unpackhi_ps(a, b), _mm_unpackhi_ps(c, d));
        [
            _mm_movelh_ps(ab, cd),
            _mm_movehl_ps(cd, ab),
            _mm_movelh_ps(ab2, cd2),
        ]
    }
}

/// `(u0 v0 + u1 v1) + u2 v2` lane by lane: the scalar dot product's order.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn dot3(
    u: [std::arch::x86_64::__m128; 3],
    v: [std::arch::x86_64::__m128; 3],
) -> std::arch::x86_64::__m128 {
    use std::arch::x86_64::{_mm_add_ps, _mm_mul_ps};
    // SAFETY: SSE2 is part of x86-64.
    unsafe {
        _mm_add_ps(
            _mm_add_ps(_mm_mul_ps(u[0], v[0]), _mm_mul_ps(u[1], v[1])),
            _mm_mul_ps(u[2], v[2]),
        )
    }
}

/// The lanes where the vector `n` (one vector a component) is not zero: the scalar
/// `n != Vec3::ZERO` (a NaN component counts as present, a negative zero does not).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn present(n: [std::arch::x86_64::__m128; 3]) -> std::arch::x86_64::__m128 {
    use std::arch::x86_64::{_mm_cmpneq_ps, _mm_or_ps, _mm_setzero_ps};
    // SAFETY: SSE2 is part of x86-64.
    unsafe {
        let zero = _mm_setzero_ps();
        _mm_or_ps(
            _mm_or_ps(_mm_cmpneq_ps(n[0], zero), _mm_cmpneq_ps(n[1], zero)),
            _mm_cmpneq_ps(n[2], zero),
        )
    }
}

/// The codes `q[k][c]` (component `c` of corner `k`'s mid-edge normal, lane `t` for
/// triangle `t`, in each lane's low 16 bits) stored as `out[t][k][c]`. A triangle's nine
/// codes are 18 bytes: codes 0-7 paired into 32-bit words, the four words transposed into
/// one 16-byte row a triangle and stored whole, code 8 stored alone after it. Written one
/// code at a time, the stores were 36 extractions and 36 stores a batch.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn store_codes(q: [[std::arch::x86_64::__m128i; 3]; 3], out: &mut [[QNormal; 3]; BATCH_TRIS]) {
    use std::arch::x86_64::{
        __m128i, _mm_and_si128, _mm_extract_epi16, _mm_or_si128, _mm_set1_epi32, _mm_slli_epi32,
        _mm_storeu_si128, _mm_unpackhi_epi32, _mm_unpackhi_epi64, _mm_unpacklo_epi32,
        _mm_unpacklo_epi64,
    };
    // SAFETY: SSE2 is part of x86-64; the row of triangle `t` is stored at byte `18 t`, its
    // 16 bytes inside the 72 of `out` (the last row ends at byte 70).
    unsafe {
        let pair = |lo: __m128i, hi: __m128i| {
            _mm_or_si128(
                _mm_and_si128(lo, _mm_set1_epi32(0xffff)),
                _mm_slli_epi32::<16>(hi),
            )
        };
        let w = [
            pair(q[0][0], q[0][1]),
            pair(q[0][2], q[1][0]),
            pair(q[1][1], q[1][2]),
            pair(q[2][0], q[2][1]),
        ];
        let (lo01, lo23) = (
            _mm_unpacklo_epi32(w[0], w[1]),
            _mm_unpacklo_epi32(w[2], w[3]),
        );
        let (hi01, hi23) = (
            _mm_unpackhi_epi32(w[0], w[1]),
            _mm_unpackhi_epi32(w[2], w[3]),
        );
        let rows = [
            _mm_unpacklo_epi64(lo01, lo23),
            _mm_unpackhi_epi64(lo01, lo23),
            _mm_unpacklo_epi64(hi01, hi23),
            _mm_unpackhi_epi64(hi01, hi23),
        ];
        let bytes = out.as_mut_ptr().cast::<u8>();
        for (t, row) in rows.into_iter().enumerate() {
            _mm_storeu_si128(bytes.add(18 * t).cast(), row);
        }
        let last = q[2][2];
        out[0][2][2] = _mm_extract_epi16::<0>(last) as i16;
        out[1][2][2] = _mm_extract_epi16::<2>(last) as i16;
        out[2][2][2] = _mm_extract_epi16::<4>(last) as i16;
        out[3][2][2] = _mm_extract_epi16::<6>(last) as i16;
    }
}

/// The P2 interpolation of corner normals `n` and mid-edge normals `m` (`m[0]` on the edge
/// from corner 0 to 1, `m[1]` from 1 to 2, `m[2]` from 2 to 0) at barycentrics `w`, before
/// normalisation.
#[inline]
pub fn p2_interpolate(w: Vec3, n: [Vec3; 3], m: [Vec3; 3]) -> Vec3 {
    p2_scaled(w.into(), n.map(Vec3A::from), m.map(Vec3A::from), 4.0).into()
}

/// [`p2_interpolate`] with the mid-edge normals scaled by `mid / 4`, so quantised normals
/// are decoded by the weight itself. In SIMD registers' layout: the corner weights
/// `w_i (2 w_i - 1)` and the mid-edge weights `w_i w_j` are three lanes each, every
/// operation is the scalar one lane by lane, in the scalar order, so the bits are those of
/// the written-out scalar sum (a test compares them).
#[inline(always)]
fn p2_scaled(w: Vec3A, n: [Vec3A; 3], m: [Vec3A; 3], mid: f32) -> Vec3A {
    let corner = w * (2.0 * w - 1.0);
    let edge = w * yzx(w);
    n[0] * corner.x
        + n[1] * corner.y
        + n[2] * corner.z
        + (m[0] * edge.x + m[1] * edge.y + m[2] * edge.z) * mid
}

/// `v.yzx()` as one shuffle of `v`'s lanes (the fourth lane is `v`'s own). glam's swizzle
/// left the compiler rebuilding the vector from its scalar components for the shuffle, four
/// instructions more a hit.
#[inline(always)]
fn yzx(v: Vec3A) -> Vec3A {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::_mm_shuffle_ps;
        let v = v.into();
        // SAFETY: SSE2 is part of x86-64.
        Vec3A::from(unsafe { _mm_shuffle_ps::<0b11_00_10_01>(v, v) })
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        use glam::Vec3Swizzles;
        v.yzx()
    }
}

/// `v / |v|` when `v` is not negligible against `mass` (the summed lengths that made it);
/// zero where it cancels or is not finite.
fn unit_or_zero(v: Vec3, mass: f32) -> Vec3 {
    let len = v.length();
    if len.is_finite() && len > 1e-4 * mass && len > 0.0 {
        v / len
    } else {
        Vec3::ZERO
    }
}

/// The mid-edge normal by `rule` from the edge's end points alone: vertex normals `ni` at
/// the smaller vertex index and `nj` at the larger, and the edge vector `d` from the first
/// to the second. Zero where that is not enough: the `faces` rule, a cancelled vertex
/// normal, or a rule that degenerates (`pn` falls back to `average` first).
#[inline(always)]
fn from_end_points(ni: Vec3, nj: Vec3, d: Vec3, rule: MidEdgeRule) -> Vec3 {
    if ni == Vec3::ZERO || nj == Vec3::ZERO {
        return Vec3::ZERO;
    }
    let s = ni + nj;
    match rule {
        MidEdgeRule::Faces => Vec3::ZERO,
        MidEdgeRule::Average => unit_or_zero(s, 2.0),
        MidEdgeRule::Pn => {
            // `s - v d` is `s` reflected in the plane normal to the edge, which keeps its
            // length: so the PN normal is the reflected unit mean, one square root for both.
            let len = s.length();
            if !(len.is_finite() && len > 2e-4) {
                return Vec3::ZERO;
            }
            let v = 2.0 * d.dot(s) / d.length_squared();
            let pn = (s - v * d) / len;
            // A zero-length edge leaves no plane to reflect in: the mean.
            if pn.is_finite() {
                pn
            } else {
                s / len
            }
        }
    }
}

/// The mid-edge normal of edge `e` by `rule`, with the fallbacks the module documents:
/// cancelled vertex normals and degenerate rules are replaced by the mean of the polygon
/// normals of the triangles on the edge.
fn mid_edge_normal(
    tri: &TriMesh,
    vertex_normals: &[Vec3],
    edges: &EdgeMap,
    e: usize,
    rule: MidEdgeRule,
) -> Vec3 {
    let uses = edges.uses(e);
    let faces = unit_or_zero(
        uses.iter().map(|u| tri.face_normal(u.face)).sum(),
        uses.len() as f32,
    );
    let [a, b] = edges.edges[e].map(|v| v as usize);
    let or_faces = |n: Vec3| if n == Vec3::ZERO { faces } else { n };
    let (ni, nj) = (or_faces(vertex_normals[a]), or_faces(vertex_normals[b]));
    let d = tri.positions[b] - tri.positions[a];
    let m = from_end_points(ni, nj, d, rule);
    if m == Vec3::ZERO {
        faces
    } else {
        m
    }
}

impl ShadingField for LagrangeQuadraticField {
    #[inline(always)]
    fn shading_normal(&self, mesh: &TriMesh, hit: &SurfacePoint) -> Vec3 {
        let n = self.corner_normals_a(mesh, hit.tri);
        // One mid-edge record a triangle: through a slice as long as the triangles, the
        // index's check is that of reading the triangle's corners.
        let m = raw3(
            &self.mid_edge_normals[..mesh.tris.len()][hit.tri as usize],
            None,
        );
        normalize_or_else(p2_scaled(hit.b.into(), n, m, 4.0 / Q_SCALE), || {
            mesh.face_normal(hit.tri)
        })
        .into()
    }

    #[inline(always)]
    fn shadow_point(&self, mesh: &TriMesh, hit: &SurfacePoint, back_facing: bool) -> Vec3 {
        // The curved surface the vertex normals imply is phong's. The corners are read
        // as whole lanes where they can be; the vertex normals through a slice as long as
        // the positions, so their checks are the positions' (see `corner_normals`).
        let t = mesh.tris[hit.tri as usize];
        let p = &mesh.positions;
        if !self.cancelled {
            let n = &self.phong.vertex_normals[..p.len()];
            if let (Some(corners), Some(normals)) = (wide_corners(p, t), wide_corners(n, t)) {
                return shadow_point_a(corners, hit, normals, back_facing);
            }
        }
        // Where some vertex normal cancelled, the corner normals are phong's.
        self.phong.shadow_point_rest(mesh, hit, back_facing)
    }

    /// The vertex normals read as whole lanes at the corner indices the hit point's
    /// corners were checked and read at ([`LaneHit::wide`]), so the hit's one set of
    /// checks serves both; the terminator point from the corners already in registers,
    /// made before the shading normal so that the corners are dead by the P2 sum. The
    /// same operations as [`Self::shading_normal`] and [`Self::shadow_point`], so the same
    /// bits. A cancelled vertex normal or a corner at the last vertex takes
    /// [`Self::normal_and_shadow_from_rest`].
    #[inline(always)]
    fn normal_and_shadow_from(
        &self,
        mesh: &TriMesh,
        hit: &LaneHit,
        terminator: bool,
        back_facing: bool,
    ) -> (Vec3A, Vec3A) {
        if let Some(wide) = hit.wide.filter(|w| w.vertex_count() <= self.lanes_len) {
            // SAFETY: `lanes_len` is at most the count of vertex normals.
            let n = unsafe { wide.load_unchecked(&self.phong.vertex_normals) };
            let b = hit.b;
            let from = if terminator {
                terminator_point_a(hit.corners, n, b, hit.p, back_facing, hit.sse41)
            } else {
                hit.p
            };
            let m = raw3(&self.mid_edge_normals[hit.tri as usize], hit.sse41);
            // The fallback takes the triangle's index by value: out of line, a closure
            // borrowing the hit would have it stored to memory for the call.
            let tri = hit.tri;
            let ns =
                normalize_lanes_or_else(p2_scaled(b, n, m, 4.0 / Q_SCALE), hit.sse41, move || {
                    mesh.face_normal(tri)
                });
            return (ns, from);
        }
        self.normal_and_shadow_from_rest(mesh, hit.point(), terminator, back_facing)
    }
}

impl LagrangeQuadraticField {
    /// [`ShadingField::normal_and_shadow_from`] by the two calls, where the lanes cannot
    /// be read: out of line and cold, and the point taken by value, so the common path
    /// inlined into the hit neither calls nor stores it.
    #[cold]
    #[inline(never)]
    fn normal_and_shadow_from_rest(
        &self,
        mesh: &TriMesh,
        hit: SurfacePoint,
        terminator: bool,
        back_facing: bool,
    ) -> (Vec3A, Vec3A) {
        normal_and_shadow_point(self, mesh, &hit, terminator, back_facing)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::tests::uniform;
    use crate::mesh::primitives;
    use crate::smoothing::phong::{shadow_point_from, terminator_point, WideCorners};
    use crate::smoothing::prepare;
    use crate::smoothing::Field;

    /// The six P2 basis functions at `w` as the production code evaluates them (corners 0,
    /// 1, 2 then mid-edges 01, 12, 20): [`p2_interpolate`] of the data that is 1 at one
    /// node and 0 at the others, on the unquantised and on the quantised-scale path.
    fn basis(w: Vec3) -> [f32; 6] {
        std::array::from_fn(|k| {
            let mut v = [Vec3::ZERO; 6];
            v[k] = Vec3::ONE;
            let (n, m) = ([v[0], v[1], v[2]], [v[3], v[4], v[5]]);
            let plain = p2_interpolate(w, n, m).x;
            let scaled = p2_scaled(
                w.into(),
                n.map(Vec3A::from),
                m.map(|m| Vec3A::from(m) * Q_SCALE),
                4.0 / Q_SCALE,
            )
            .x;
            assert!((plain - scaled).abs() < 1e-5, "{w}, basis {k}");
            plain
        })
    }

    fn barycentrics() -> impl Iterator<Item = Vec3> {
        (0..=10).flat_map(|i| {
            (0..=10 - i).map(move |j| {
                let (u, v) = (i as f32 / 10.0, j as f32 / 10.0);
                Vec3::new(u, v, 1.0 - u - v)
            })
        })
    }

    /// The lanes' two forms: SSE2's, and SSE4.1's where the CPU has it.
    pub(crate) fn isas() -> Vec<Option<Sse41>> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("sse4.1") {
            // SAFETY: the CPU has SSE4.1.
            return vec![None, Some(unsafe { Sse41::new_unchecked() })];
        }
        vec![None]
    }

    /// `mesh` prepared as lagrange-quadratic by the `pn` rule.
    fn prepare_pn(mesh: &PolyMesh) -> crate::smoothing::Prepared {
        prepare(
            mesh,
            crate::method::Method::LagrangeQuadratic(MidEdgeRule::Pn),
        )
        .unwrap()
    }

    #[test]
    fn mid_edge_lanes_decode_to_the_scalar_floats() {
        // The extreme codes, zero, minus one, and random ones, in every position.
        let special = [i16::MIN, -i16::MAX, -1, 0, 1, i16::MAX];
        let mut next = uniform(0x6a09_e667_f3bc_c908);
        for k in 0..20_000 {
            let q: [QNormal; 3] = std::array::from_fn(|i| {
                std::array::from_fn(|j| match k {
                    0..6 => special[k],
                    6..3000 => special[(k + 3 * i + j) % special.len()],
                    _ => (next() * 32768.0) as i16,
                })
            });
            let want = q.map(|q| raw(q).to_array().map(f32::to_bits));
            for isa in isas() {
                assert_eq!(
                    raw3(&q, isa).map(|m| m.to_array().map(f32::to_bits)),
                    want,
                    "{q:?} {isa:?}"
                );
            }
        }
    }

    #[test]
    fn shadow_points_and_normals_from_whole_lanes_are_the_scalar_ones() {
        // Every triangle of closed meshes and of a double-sided sheet (whose vertex
        // normals all cancel) at random barycentrics, on both sides, lagrange-quadratic's
        // and phong's terminator point against the scalar one over phong's corner normals,
        // and lagrange-quadratic's shading normal against the one over those normals: the
        // triangles at the last vertex and the sheet's take the scalar path, the others
        // the lanes.
        let mut next = uniform(0xbb67_ae85_84ca_a73b);
        let mut lanes = 0;
        let sheet = PolyMesh::from_faces(
            "sheet",
            vec![Vec3::ZERO, Vec3::X, Vec3::Z, Vec3::ONE],
            &[vec![0, 1, 2], vec![0, 2, 1], vec![1, 3, 2], vec![1, 2, 3]],
        );
        for mesh in [
            primitives::uv_sphere(12, 8, Vec3::ONE),
            primitives::torus(9, 7),
            sheet,
        ] {
            let p = prepare_pn(&mesh);
            let Field::LagrangeQuadratic(f) = &p.field else {
                panic!("wrong field")
            };
            assert_eq!(f.cancelled, mesh.name == "sheet");
            let tm = &p.mesh;
            for t in 0..tm.tris.len() as u32 {
                let last = tm.tris[t as usize].contains(&(tm.positions.len() as u32 - 1));
                lanes += usize::from(!last && !f.cancelled);
                for _ in 0..8 {
                    let w = Vec3::new(next(), next(), next()).abs();
                    let b = w / (w.x + w.y + w.z);
                    let c = tm.corners(t);
                    let hit = SurfacePoint {
                        tri: t,
                        b,
                        p: c[0] * b.x + c[1] * b.y + c[2] * b.z,
                    };
                    for back in [false, true] {
                        let n = f.phong.corner_normals(tm, t);
                        let want = shadow_point_from(c, &hit, n, back).to_array();
                        let want = want.map(f32::to_bits);
                        let got = f.shadow_point(tm, &hit, back).to_array();
                        assert_eq!(got.map(f32::to_bits), want, "{} {t} {b}", mesh.name);
                        let phong = f.phong.shadow_point(tm, &hit, back).to_array();
                        assert_eq!(phong.map(f32::to_bits), want, "{} {t} {b}", mesh.name);
                    }
                    // The shading normal from whole lanes, against the one from phong's
                    // corner normals one by one.
                    let n = f.phong.corner_normals(tm, t).map(Vec3A::from);
                    let m = raw3(&f.mid_edge_normals[t as usize], None);
                    let want = normalize_or_else(p2_scaled(b.into(), n, m, 4.0 / Q_SCALE), || {
                        tm.face_normal(t)
                    });
                    let got = f.shading_normal(tm, &hit);
                    assert_eq!(
                        got.to_array().map(f32::to_bits),
                        want.to_array().map(f32::to_bits),
                        "{} {t} {b}",
                        mesh.name
                    );
                    // Both from the hit's lanes as the renderer makes them, against the
                    // two calls.
                    let bits = |v: Vec3A| Vec3::from(v).to_array().map(f32::to_bits);
                    for (terminator, back, sse41) in [(false, false), (true, false), (true, true)]
                        .into_iter()
                        .flat_map(|(t, b)| isas().into_iter().map(move |i| (t, b, i)))
                    {
                        let lane_hit = LaneHit {
                            tri: t,
                            b: b.into(),
                            p: hit.p.into(),
                            corners: c.map(Vec3A::from),
                            wide: WideCorners::new(tm.tris[t as usize], tm.positions.len()),
                            sse41,
                        };
                        let (ns, from) = f.normal_and_shadow_from(tm, &lane_hit, terminator, back);
                        let want_from = if terminator {
                            f.shadow_point(tm, &hit, back)
                        } else {
                            hit.p
                        };
                        assert_eq!(bits(ns), bits(got.into()), "{} {t} {b}", mesh.name);
                        assert_eq!(bits(from), bits(want_from.into()), "{} {t} {b}", mesh.name);
                    }
                }
            }
        }
        assert!(lanes > 0);
    }

    #[test]
    fn p2_lanes_and_terminator_lanes_have_the_scalar_bits() {
        // Random barycentrics and normals against the sums written out in scalar f32 in
        // the order of the SIMD code (the order of the code before it).
        let mut next = uniform(0x9e37_79b9_7f4a_7c15);
        let mut v = || Vec3::new(next(), next(), next());
        for _ in 0..10_000 {
            let (w, n, m) = (v().abs(), [v(), v(), v()], [v(), v(), v()]);
            let want = n[0] * (w.x * (2.0 * w.x - 1.0))
                + n[1] * (w.y * (2.0 * w.y - 1.0))
                + n[2] * (w.z * (2.0 * w.z - 1.0))
                + (m[0] * (w.x * w.y) + m[1] * (w.y * w.z) + m[2] * (w.z * w.x)) * 4.0;
            assert_eq!(p2_interpolate(w, n, m).to_array(), want.to_array());
            let (c, p) = ([v(), v(), v()], v());
            terminator_lanes_have_the_scalar_bits(c, n, w, p);
        }
        // Hit points at a corner and on a corner's tangent plane (distances of zero, of
        // either sign), normals with zero components of either sign, zero barycentrics.
        let (c, n) = (
            [Vec3::ZERO, Vec3::X, Vec3::new(0.0, -0.0, 1.0)],
            [
                Vec3::new(0.0, -0.0, 1.0),
                Vec3::new(-0.0, 1.0, 0.0),
                Vec3::Z,
            ],
        );
        for (p, w) in [
            (Vec3::ZERO, Vec3::X),
            (Vec3::new(-0.0, 0.0, -0.0), Vec3::new(1.0, 0.0, -0.0)),
            (Vec3::new(0.5, 0.5, 0.0), Vec3::new(0.5, 0.5, 0.0)),
            (Vec3::new(0.25, -0.0, 0.5), Vec3::new(0.25, 0.25, 0.5)),
            (Vec3::new(2.0, -3.0, 0.0), Vec3::new(0.0, 0.0, 1.0)),
        ] {
            terminator_lanes_have_the_scalar_bits(c, n, w, p);
        }
    }

    /// The terminator point of corners `c`, normals `n`, barycentrics `w` and hit point
    /// `p` by [`terminator_point_a`] in each lane form, on both sides, against the scalar
    /// code written out (the normals negated on the back), bit for bit.
    fn terminator_lanes_have_the_scalar_bits(c: [Vec3; 3], n: [Vec3; 3], w: Vec3, p: Vec3) {
        let lanes = |v: [Vec3; 3]| v.map(Vec3A::from);
        for back in [false, true] {
            let n = if back { n.map(|n| -n) } else { n };
            let mut offset = Vec3::ZERO;
            for k in 0..3 {
                let d = (p - c[k]).dot(n[k]).min(0.0);
                offset -= w[k] * d * n[k];
            }
            let want = (p + offset).to_array().map(f32::to_bits);
            if !back {
                let got = terminator_point(c, n, w, p).to_array();
                assert_eq!(got.map(f32::to_bits), want, "{c:?} {n:?} {w} {p}");
            }
            let n = if back { n.map(|n| -n) } else { n };
            for isa in isas() {
                let got = terminator_point_a(lanes(c), lanes(n), w.into(), p.into(), back, isa);
                let got = Vec3::from(got).to_array().map(f32::to_bits);
                assert_eq!(got, want, "{c:?} {n:?} {w} {p} {back} {isa:?}");
            }
        }
    }

    /// A tangent-plane distance that overflows to NaN stays out of the terminator point: the
    /// reviewer's case, where `c0 - p` overflows to -inf and its product with `n0`'s zero
    /// is NaN. The lanes' clamp `max(u, -0)` returns its second operand, -0, for a NaN `u`,
    /// so that corner adds no offset, as the scalar `min(d, 0)` (which drops a NaN) adds
    /// none; the clamp the other way round, `max(-0, u)`, would pass the NaN into the
    /// point. The point is finite, the same on both sides and in both lane forms (SSE2's
    /// sums and SSE4.1's `dpps`), and the scalar code's bit for bit: with the other corners
    /// on `p` it is `p` itself, and with one of them below `p` that corner's offset alone.
    #[test]
    fn an_overflowing_tangent_distance_leaves_the_terminator_point_finite() {
        let p = Vec3::new(3.4e38, 0.0, 0.0);
        let (n, w) = ([Vec3::Z, Vec3::Z, Vec3::X], Vec3::new(0.2, 0.3, 0.5));
        let lanes = |v: [Vec3; 3]| v.map(Vec3A::from);
        for (c1, want) in [(p, p), (p + Vec3::Z, p + 0.3 * Vec3::Z)] {
            let c = [Vec3::new(-3.4e38, 0.0, 0.0), c1, p];
            assert!((c[0] - p).dot(n[0]).is_nan());
            terminator_lanes_have_the_scalar_bits(c, n, w, p);
            for back in [false, true] {
                // On the back (the negated normals) no corner is below `p`.
                let want = if back { p } else { want };
                for isa in isas() {
                    let got = terminator_point_a(lanes(c), lanes(n), w.into(), p.into(), back, isa);
                    let got = Vec3::from(got);
                    assert!(got.is_finite(), "{c1} {back} {isa:?}: {got}");
                    assert_eq!(
                        got.to_array().map(f32::to_bits),
                        want.to_array().map(f32::to_bits),
                        "{c1} {back} {isa:?}"
                    );
                }
            }
        }
    }

    /// Where SSE2's sum of a tangent distance's products, `(x + y) + z`, is -0 and
    /// `dpps`'s, `(x + y) + (z + 0)`, is +0 (every product -0: a corner on the hit point,
    /// whose normal's components are all negative or -0), the terminator point has the same
    /// bits in both lane forms, on both sides, and the scalar code's: the guard of
    /// [`Sse41`]'s claim that such zeros never reach the point. The hit point's zeros are
    /// -0, so an offset of -0 would show (`-0 + -0` is -0, `-0 + +0` is +0). The test
    /// checks that the two sums do differ in sign for these inputs.
    #[test]
    fn dpps_zeros_of_the_other_sign_give_the_same_terminator_point() {
        let p = Vec3::splat(-0.0);
        let c = [Vec3::ZERO; 3];
        let n = [
            Vec3::new(-0.48, -0.6, -0.64),
            Vec3::new(-0.6, -0.0, -0.8),
            Vec3::new(-0.0, -1.0, -0.0),
        ];
        let w = Vec3::new(0.2, 0.3, 0.5);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("sse4.1") {
            /// `a . b` as [`terminator_point_a`]'s `dpps` makes it.
            #[target_feature(enable = "sse4.1")]
            fn dpps(a: Vec3A, b: Vec3A) -> f32 {
                use std::arch::x86_64::{_mm_cvtss_f32, _mm_dp_ps};
                _mm_cvtss_f32(_mm_dp_ps::<0x71>(a.into(), b.into()))
            }
            for (c, n) in c.iter().zip(n) {
                let (v, n) = (Vec3A::from(*c - p), Vec3A::from(n));
                let xyz = v * n;
                let sse2 = (xyz.x + xyz.y) + xyz.z;
                // SAFETY: the CPU has SSE4.1.
                let dpps = unsafe { dpps(v, n) };
                assert_eq!((sse2.to_bits(), dpps.to_bits()), ((-0.0f32).to_bits(), 0));
            }
        }
        terminator_lanes_have_the_scalar_bits(c, n, w, p);
        let lanes = |v: [Vec3; 3]| v.map(Vec3A::from);
        for back in [false, true] {
            let got: Vec<[u32; 3]> = isas()
                .into_iter()
                .map(|isa| {
                    let q = terminator_point_a(lanes(c), lanes(n), w.into(), p.into(), back, isa);
                    Vec3::from(q).to_array().map(f32::to_bits)
                })
                .collect();
            assert!(got.iter().all(|g| *g == [0; 3]), "{back} {got:?}");
        }
    }

    /// The hit's lanes path of [`ShadingField::normal_and_shadow_from`] is taken wherever
    /// the hit's checked vertex count is at most `lanes_len` (on a closed mesh, every hit
    /// off the last vertex, whose count is `lanes_len` exactly), and the scalar rest
    /// otherwise. The two give the same bits on a real hit, so the hit here carries corners
    /// moved off the mesh's, half a unit against their normals (so the hit point is above
    /// their tangent planes where it is below the real ones', and the other way round on
    /// the back): the lanes path makes the terminator point from the hit's corners, the
    /// rest from the mesh's, and the point tells which path ran.
    #[test]
    fn the_lanes_path_is_taken_up_to_lanes_len() {
        let mesh = primitives::uv_sphere(12, 8, Vec3::ONE);
        let p = prepare_pn(&mesh);
        let Field::LagrangeQuadratic(f) = &p.field else {
            panic!("wrong field")
        };
        let tm = &p.mesh;
        let len = tm.positions.len();
        assert_eq!(f.lanes_len, len);
        let bits = |v: Vec3A| Vec3::from(v).to_array().map(f32::to_bits);
        let mut tested = 0;
        for t in 0..tm.tris.len() as u32 {
            if tm.tris[t as usize].contains(&(len as u32 - 1)) {
                continue;
            }
            let b = Vec3::new(0.2, 0.3, 0.5);
            let c = tm.corners(t);
            let hit_p = c[0] * b.x + c[1] * b.y + c[2] * b.z;
            let n = f.phong.corner_normals(tm, t).map(Vec3A::from);
            let moved = [0, 1, 2].map(|k| Vec3A::from(c[k]) - 0.5 * n[k]);
            for (back, sse41) in [false, true]
                .into_iter()
                .flat_map(|b| isas().into_iter().map(move |i| (b, i)))
            {
                let lanes_want = terminator_point_a(moved, n, b.into(), hit_p.into(), back, sse41);
                let hit = SurfacePoint {
                    tri: t,
                    b,
                    p: hit_p,
                };
                let rest_want = f.shadow_point(tm, &hit, back);
                assert_ne!(bits(lanes_want), bits(rest_want.into()), "{t} {back}");
                // Checked against the vertex count (the lanes), and against one more (the
                // rest: the count is then above `lanes_len`).
                for (count, want) in [(len, lanes_want), (len + 1, rest_want.into())] {
                    let lane_hit = LaneHit {
                        tri: t,
                        b: b.into(),
                        p: hit_p.into(),
                        corners: moved,
                        wide: WideCorners::new(tm.tris[t as usize], count),
                        sse41,
                    };
                    let (_, from) = f.normal_and_shadow_from(tm, &lane_hit, true, back);
                    assert_eq!(bits(from), bits(want), "{t} {back} {count}");
                }
                tested += 1;
            }
        }
        assert!(tested > 100, "{tested}");
    }

    #[test]
    fn normalisation_lanes_have_the_scalar_bits() {
        // Random vectors at scales whose squared lengths are normal, near the fallback's
        // threshold, below it, denormal and overflowing, and the special vectors.
        let mut next = uniform(0x3c6e_f372_fe94_f82b);
        let mut cases: Vec<Vec3> = Vec::new();
        for _ in 0..5_000 {
            let v = Vec3::new(next(), next(), next());
            for s in [1.0, 1e-6, 1.1e-6, 7e-7, 1e-20, 1e19, 3e19, 1e30] {
                cases.push(v * s);
            }
        }
        cases.extend([
            Vec3::ZERO,
            Vec3::new(-0.0, 0.0, -0.0),
            Vec3::new(0.0, -0.0, 1.0),
            Vec3::new(-1e-6, 0.0, 0.0),
            Vec3::new(f32::NAN, 0.0, 1.0),
            Vec3::new(f32::INFINITY, 0.0, 1.0),
            Vec3::new(f32::MAX, 0.0, 0.0),
        ]);
        let fallback = Vec3::new(0.0, -0.0, -1.0);
        let (mut fallbacks, mut units) = (0, 0);
        for v in cases {
            let want = Vec3::from(normalize_or_else(v.into(), || fallback));
            if want.to_array().map(f32::to_bits) == fallback.to_array().map(f32::to_bits) {
                fallbacks += 1;
            } else {
                units += 1;
            }
            for isa in isas() {
                let got = Vec3::from(normalize_lanes_or_else(v.into(), isa, || fallback));
                assert_eq!(
                    got.to_array().map(f32::to_bits),
                    want.to_array().map(f32::to_bits),
                    "{v} {isa:?}"
                );
            }
        }
        assert!(fallbacks > 5_000 && units > 5_000, "{fallbacks} {units}");
    }

    #[test]
    fn basis_is_a_partition_of_unity() {
        for w in barycentrics() {
            let s: f32 = basis(w).iter().sum();
            assert!((s - 1.0).abs() < 1e-5, "{w}: {s}");
        }
    }

    #[test]
    fn basis_interpolates_at_its_six_nodes() {
        let nodes = [
            Vec3::X,
            Vec3::Y,
            Vec3::Z,
            Vec3::new(0.5, 0.5, 0.0),
            Vec3::new(0.0, 0.5, 0.5),
            Vec3::new(0.5, 0.0, 0.5),
        ];
        for (i, &w) in nodes.iter().enumerate() {
            for (j, &l) in basis(w).iter().enumerate() {
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((l - want).abs() < 1e-6, "node {i}, basis {j}: {l}");
            }
        }
    }

    #[test]
    fn p2_reproduces_quadratic_data_exactly() {
        // A quadratic vector field over the barycentric plane, sampled at the six nodes.
        let f = |w: Vec3| {
            Vec3::new(
                1.0 + 2.0 * w.x - w.y * w.y + 3.0 * w.x * w.z,
                w.y * w.z - 0.5 * w.x,
                0.25 + w.z * w.z,
            )
        };
        let n = [f(Vec3::X), f(Vec3::Y), f(Vec3::Z)];
        let m = [
            f(Vec3::new(0.5, 0.5, 0.0)),
            f(Vec3::new(0.0, 0.5, 0.5)),
            f(Vec3::new(0.5, 0.0, 0.5)),
        ];
        for w in barycentrics() {
            assert!((p2_interpolate(w, n, m) - f(w)).length() < 1e-5, "{w}");
        }
    }

    #[test]
    fn average_rule_on_linear_data_is_linear_interpolation() {
        // Mid-edge values by the average rule before normalisation: the edge mean.
        let n = [
            Vec3::new(0.3, 1.0, -0.2),
            Vec3::new(-0.5, 0.8, 0.1),
            Vec3::new(0.2, 0.4, 0.9),
        ];
        let m = [
            (n[0] + n[1]) * 0.5,
            (n[1] + n[2]) * 0.5,
            (n[2] + n[0]) * 0.5,
        ];
        for w in barycentrics() {
            let linear = n[0] * w.x + n[1] * w.y + n[2] * w.z;
            assert!((p2_interpolate(w, n, m) - linear).length() < 1e-5, "{w}");
        }
    }

    #[test]
    fn mid_edge_normals_are_shared_and_unit() {
        let mesh = primitives::torus(12, 8);
        for rule in [MidEdgeRule::Average, MidEdgeRule::Pn, MidEdgeRule::Faces] {
            let p = prepare(&mesh, crate::method::Method::LagrangeQuadratic(rule)).unwrap();
            let Field::LagrangeQuadratic(f) = &p.field else {
                panic!("wrong field")
            };
            // Closed mesh: each edge has two triangles, which hold the same unit normal.
            let edges = p.mesh.edge_map();
            for e in 0..edges.edge_count() {
                let held: Vec<Vec3> = edges
                    .uses(e)
                    .iter()
                    .map(|u| decode_normal(f.mid_edge_normals[u.face as usize][u.corner as usize]))
                    .collect();
                assert_eq!(held.len(), 2);
                assert_eq!(held[0], held[1], "edge {e}");
                assert!((held[0].length() - 1.0).abs() < 3e-5);
            }
        }
    }

    /// The mid-edge normals as one edge-map pass computes them: every edge by
    /// [`mid_edge_normal`], a zero replaced by the triangle's face normal.
    fn by_edge_map(tri: &TriMesh, vn: &[Vec3], rule: MidEdgeRule) -> Vec<[QNormal; 3]> {
        let edges = tri.edge_map();
        (0..tri.tris.len())
            .map(|t| {
                std::array::from_fn(|k| {
                    let e = edges.corner_edges[3 * t + k] as usize;
                    let m = mid_edge_normal(tri, vn, &edges, e, rule);
                    encode_normal(if m == Vec3::ZERO {
                        tri.face_normal(t as u32)
                    } else {
                        m
                    })
                })
            })
            .collect()
    }

    /// The meshes side by side as one, their vertices renumbered.
    fn concat(meshes: &[&PolyMesh]) -> PolyMesh {
        let (mut positions, mut faces) = (Vec::new(), Vec::new());
        for m in meshes {
            let base = positions.len() as u32;
            positions.extend_from_slice(&m.positions);
            faces.extend((0..m.face_count()).map(|f| m.face(f).iter().map(|v| v + base).collect()));
        }
        PolyMesh::from_faces("hard", positions, &faces)
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn simd_lanes_have_the_scalar_bits() {
        // Random triangles, the first 128 over twelve special vertices only (so their
        // edges repeat, in both orders): vertex normals that are zero, negative zero,
        // opposite (a cancelled mean), equal along an edge (a degenerate PN rule), and
        // vertices at one position (a zero-length edge).
        let mut next = uniform(0x2545_f491_4f6c_dd1d);
        let vertices = 1 << 14;
        let mut positions: Vec<Vec3> = (0..vertices)
            .map(|_| Vec3::new(next(), next(), next()))
            .collect();
        positions[1] = positions[0];
        let mut vn: Vec<Vec3> = (0..vertices)
            .map(|_| Vec3::new(next(), next(), next()).normalize())
            .collect();
        vn[2] = Vec3::ZERO;
        vn[3] = Vec3::new(-0.0, 0.0, -0.0);
        vn[5] = -vn[4];
        vn[7] = vn[6];
        positions[7] = positions[6] + vn[6] * 0.5;
        vn[9] = Vec3::new(0.0, -0.0, 1.0);
        vn[10] = Vec3::new(-0.0, 0.0, 1.0);
        // The first batches draw from the special vertices only; the rest from all, for
        // enough distinct edges that a one-ulp difference shows through the quantisation.
        let mut vertex = |special: bool| {
            let n = if special { 12 } else { vertices };
            ((next() + 1.0) * 0.5 * n as f32) as usize % n
        };
        let mut tris: Vec<[u32; 3]> = (0..16_384)
            .map(|t| std::array::from_fn(|_| vertex(t < 128) as u32))
            .collect();
        // A batch with a corner at the last vertex, and zero-length edges (vertices 0 and
        // 1) in both orders, whose PN reflection is not finite.
        tris[301][1] = vertices as u32 - 1;
        tris[9] = [0, 1, 4];
        tris[14] = [6, 1, 0];
        let tri = TriMesh {
            positions,
            tri_face: (0..tris.len() as u32).collect(),
            face_normals: vec![Vec3::Z; tris.len()],
            face_materials: Vec::new(),
            tris,
        };
        let (mut fast_lanes, mut whole_batches, mut means) = (0, 0, 0);
        for rule in [MidEdgeRule::Average, MidEdgeRule::Pn] {
            for t0 in (0..tri.tris.len()).step_by(BATCH_TRIS) {
                let mut out = [[[0; 3]; 3]; BATCH_TRIS];
                // A batch at the last vertex is the scalar code's whole.
                let Some(lanes) = EdgeLanes::gather(&tri, &tri.positions, &vn, t0) else {
                    let last = vertices as u32 - 1;
                    assert!(tri.tris[t0..t0 + BATCH_TRIS]
                        .iter()
                        .flatten()
                        .any(|&v| v == last));
                    whole_batches += 1;
                    continue;
                };
                let kept = lanes.encode(rule, &mut out);
                for (k, kept) in kept.into_iter().enumerate() {
                    for (t, out) in out.iter().enumerate() {
                        let mut needs_faces = Vec::new();
                        let want = corner_normal(&tri, &vn, t0 + t, k, rule, &mut needs_faces);
                        if kept & (1 << t) != 0 {
                            fast_lanes += 1;
                            assert!(needs_faces.is_empty(), "triangle {} corner {k}", t0 + t);
                            assert_eq!(out[k], want, "triangle {} corner {k} {rule:?}", t0 + t);
                        }
                        // A PN lane on a zero-length edge (the reflection not finite) is
                        // the scalar code's, which takes the mean.
                        let c = tri.tris[t0 + t];
                        let (a, b) = (c[k] as usize, c[(k + 1) % 3] as usize);
                        let sum = vn[a] + vn[b];
                        if rule == MidEdgeRule::Pn
                            && tri.positions[a] == tri.positions[b]
                            && vn[a] != Vec3::ZERO
                            && vn[b] != Vec3::ZERO
                            && sum.length() > 2e-4
                        {
                            means += 1;
                            assert_eq!(kept & (1 << t), 0, "triangle {} corner {k}", t0 + t);
                            assert!(needs_faces.is_empty(), "triangle {} corner {k}", t0 + t);
                            let mean = encode_normal(sum / sum.length());
                            assert_eq!(want, mean, "triangle {} corner {k}", t0 + t);
                        }
                    }
                }
            }
        }
        // The batch at the last vertex, both rules; the zero-length edges.
        assert!(whole_batches >= 2, "{whole_batches}");
        assert!(means >= 2, "{means}");
        // Most lanes take the SIMD path; the special vertices send some to the scalar one.
        let lanes = 2 * 3 * tri.tris.len();
        assert!(
            fast_lanes > lanes / 2 && fast_lanes < lanes,
            "{fast_lanes} of {lanes}"
        );
        // The batches compiled for AVX2 against the baseline ones, special vertices and
        // scalar fallbacks included.
        if std::arch::is_x86_feature_detected!("avx2") {
            let batched = tri.tris.len() / BATCH_TRIS * BATCH_TRIS;
            for rule in [MidEdgeRule::Average, MidEdgeRule::Pn] {
                let (mut baseline, mut avx2) = (PageVec::new(), PageVec::new());
                let (mut baseline_faces, mut avx2_faces) = (Vec::new(), Vec::new());
                batches(&tri, &vn, rule, batched, &mut baseline, &mut baseline_faces);
                // SAFETY: the CPU has AVX2.
                unsafe { batches_avx2(&tri, &vn, rule, batched, &mut avx2, &mut avx2_faces) };
                assert_eq!(avx2[..], baseline[..], "{rule:?}");
                assert_eq!(avx2_faces, baseline_faces, "{rule:?}");
            }
        }
    }

    #[test]
    fn per_triangle_construction_equals_the_edge_map_one() {
        // Closed meshes (no fallback), an open one (boundary edges), a double-sided sheet
        // (every vertex normal cancels, so every edge falls back to its faces), a fin (a
        // non-manifold edge) and a degenerate PN edge (equal normals along the edge).
        let sheet = PolyMesh::from_faces(
            "sheet",
            vec![Vec3::ZERO, Vec3::X, Vec3::Z],
            &[vec![0, 1, 2], vec![0, 2, 1]],
        );
        let fin = PolyMesh::from_faces(
            "fin",
            vec![Vec3::ZERO, Vec3::X, Vec3::Y, -Vec3::Y, Vec3::Z],
            &[vec![0, 1, 2], vec![1, 0, 3], vec![0, 1, 4]],
        );
        let along = PolyMesh::from_faces(
            "along",
            vec![Vec3::ZERO, Vec3::X, Vec3::new(2.0, 0.0, 1e-3), Vec3::Y],
            &[vec![0, 1, 3], vec![1, 2, 3]],
        );
        // The hard cases again, four times over in one mesh, so that they land in the
        // SIMD batches of four triangles too, not only in the scalar tail.
        let hard = concat(&[
            &sheet, &fin, &along, &sheet, &fin, &along, &sheet, &fin, &along, &along,
        ]);
        let mut unchecked_corners = 0;
        for mesh in [
            primitives::torus(12, 8),
            primitives::uv_sphere(8, 6, Vec3::ONE),
            primitives::plane(3),
            primitives::cylinder(12),
            sheet,
            fin,
            along,
            hard,
        ] {
            for rule in [MidEdgeRule::Average, MidEdgeRule::Pn, MidEdgeRule::Faces] {
                let tri = TriMesh::from_poly(&mesh);
                let f = LagrangeQuadraticField::new(&mesh, &tri, rule);
                let want = by_edge_map(&tri, &f.phong.vertex_normals, rule);
                assert_eq!(f.mid_edge_normals[..], want[..], "{} {rule:?}", mesh.name);
                // A hit's corner normals are phong's, with the fallback checked wherever
                // a vertex normal cancelled (the sheet's all do).
                let zero = f.phong.vertex_normals.contains(&Vec3::ZERO);
                assert!(f.cancelled || !zero, "{} {rule:?}", mesh.name);
                unchecked_corners += usize::from(!f.cancelled);
                for t in 0..tri.tris.len() as u32 {
                    assert_eq!(f.corner_normals(&tri, t), f.phong.corner_normals(&tri, t));
                }
            }
        }
        assert!(unchecked_corners > 0);
    }

    #[test]
    fn snorm16_is_the_rounded_saturated_step() {
        // Every step, the half-way points between steps (ties go to even), their float
        // neighbours, and values clamped at both ends.
        let mut steps: Vec<f32> = Vec::new();
        for k in -32768..=32768 {
            let x = k as f32 + 0.5;
            steps.extend([k as f32, x, x.next_up(), x.next_down()]);
        }
        for x in steps {
            let c = x / Q_SCALE;
            let want = (c.clamp(-1.0, 1.0) * Q_SCALE).round_ties_even() as i16;
            assert_eq!(snorm16(c), want, "{c}");
        }
        assert_eq!(snorm16(7.0), i16::MAX);
        assert_eq!(snorm16(-7.0), -i16::MAX);
    }

    #[test]
    fn pn_mid_edge_normal_of_a_circle_arc_is_the_arc_normal() {
        // Two points of the unit circle with their true normals: the PN rule reflects the
        // mean normal in the edge's perpendicular plane, which for an arc is the radial
        // direction at the arc's midpoint.
        let (a, b) = (0.3f32, 0.9f32);
        let pi = Vec3::new(a.cos(), a.sin(), 0.0);
        let pj = Vec3::new(b.cos(), b.sin(), 0.0);
        let mesh = PolyMesh::from_faces("arc", vec![pi, pj, Vec3::Z], &[vec![0, 1, 2]]);
        let tri = TriMesh::from_poly(&mesh);
        let edges = tri.edge_map();
        let e = (0..edges.edge_count())
            .find(|&e| edges.edges[e] == [0, 1])
            .unwrap();
        let n = mid_edge_normal(&tri, &[pi, pj, Vec3::Z], &edges, e, MidEdgeRule::Pn);
        let mid = 0.5 * (a + b);
        assert!(
            (n - Vec3::new(mid.cos(), mid.sin(), 0.0)).length() < 1e-5,
            "{n}"
        );
        // Equal normals on a tilted edge: the rule reflects the normal in the plane
        // perpendicular to the edge.
        let up = Vec3::Y;
        let n = mid_edge_normal(&tri, &[up, up, up], &edges, e, MidEdgeRule::Pn);
        let d = (pj - pi).normalize();
        assert!((n - (up - 2.0 * d.dot(up) * d)).length() < 1e-5, "{n}");
    }

    /// Angle in degrees between `a` and `b`, in f64 (atan2 of |a x b| and a.b stays
    /// accurate for tiny angles).
    fn angle_deg(a: Vec3, b: Vec3) -> f64 {
        let (a, b) = (a.as_dvec3(), b.as_dvec3());
        a.cross(b).length().atan2(a.dot(b)).to_degrees()
    }

    #[test]
    fn quantised_normals_decode_unit_finite_and_within_0_002_degrees() {
        // Directions: the six axes, near-axis and diagonal ones, a Fibonacci sphere, and
        // the same at tiny and huge scales.
        let mut dirs = vec![
            Vec3::X,
            -Vec3::X,
            Vec3::Y,
            -Vec3::Y,
            Vec3::Z,
            -Vec3::Z,
            Vec3::ONE,
            -Vec3::ONE,
            Vec3::new(1.0, 1e-6, -1e-6),
            Vec3::new(-1e-7, 1.0, 3e-5),
            Vec3::new(0.5, -0.5, 1e-4),
        ];
        let n = 20_000;
        for i in 0..n {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = i as f32 * 2.399_963;
            dirs.push(Vec3::new(r * phi.cos(), r * phi.sin(), z));
        }
        let mut worst = 0.0f64;
        for d in dirs {
            for s in [1.0, 1e-30, 1e-42, 3e30] {
                let v = d * s;
                let q = decode_normal(encode_normal(v));
                assert!(q.is_finite(), "{v}");
                assert!(
                    (q.length() - 1.0).abs() < 3e-5,
                    "{v}: |{q}| = {}",
                    q.length()
                );
                let a = angle_deg(q, v);
                assert!(a < 0.002, "{v}: {a} degrees");
                worst = worst.max(a);
            }
        }
        assert!(worst > 0.0);
        // Zero, not-finite and denormal-underflowing inputs decode to a unit normal too.
        for v in [
            Vec3::ZERO,
            -Vec3::ZERO,
            Vec3::splat(f32::NAN),
            Vec3::new(f32::INFINITY, 0.0, 0.0),
            Vec3::new(1e-45, 0.0, 0.0),
        ] {
            let q = decode_normal(encode_normal(v));
            assert!(q.is_finite() && (q.length() - 1.0).abs() < 3e-5, "{v}: {q}");
        }
    }

    #[test]
    fn hit_normal_matches_unquantised_p2_field() {
        // The per-hit evaluation (snorm scale folded into the weights) against the f32 P2
        // field over the decoded normals and over the exact ones.
        let mesh = primitives::torus(12, 8);
        let p = prepare_pn(&mesh);
        let Field::LagrangeQuadratic(f) = &p.field else {
            panic!("wrong field")
        };
        let edges = p.mesh.edge_map();
        let phong = PhongField::new(&mesh, NormalWeight::Mean);
        for t in 0..p.mesh.tris.len() as u32 {
            let c = &edges.corner_edges[3 * t as usize..3 * t as usize + 3];
            let exact = [0, 1, 2].map(|k| {
                mid_edge_normal(
                    &p.mesh,
                    &phong.vertex_normals,
                    &edges,
                    c[k] as usize,
                    MidEdgeRule::Pn,
                )
            });
            let decoded = f.mid_edge_normals[t as usize].map(decode_normal);
            let n = f.phong.corner_normals(&p.mesh, t);
            for w in barycentrics() {
                let hit = SurfacePoint {
                    tri: t,
                    b: w,
                    p: Vec3::ZERO,
                };
                let got = f.shading_normal(&p.mesh, &hit);
                assert!((got.length() - 1.0).abs() < 1e-5);
                let want = p2_interpolate(w, n, decoded).normalize();
                assert!(angle_deg(got, want) < 1e-3, "tri {t} {w}");
                let exact = p2_interpolate(w, n, exact).normalize();
                assert!(angle_deg(got, exact) < 0.003, "tri {t} {w}");
            }
        }
    }
}
