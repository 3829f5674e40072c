//! Phong shading: the barycentric interpolation of vertex normals, normalised. The
//! standard smooth shading of every renderer, which the paper does not compare against.

use glam::{Vec3, Vec3A};

use super::normals::{vertex_normals, vertex_normals_from};
use super::{ShadingField, Sse41, SurfacePoint, TriMesh};
use crate::mesh::PolyMesh;
use crate::method::NormalWeight;

/// Interpolated vertex normals, and the curved surface they imply for shadow rays.
#[derive(Debug, Clone)]
pub struct PhongField {
    /// Unit vertex normal per vertex; zero where the face normals cancel.
    pub vertex_normals: Vec<Vec3>,
}

impl PhongField {
    /// Vertex normals of `mesh` with the given weighting.
    pub fn new(mesh: &PolyMesh, weight: NormalWeight) -> Self {
        PhongField {
            vertex_normals: vertex_normals(mesh, weight),
        }
    }

    /// [`PhongField::new`] for `mesh` already triangulated as `tri`, reusing its face
    /// normals.
    pub fn of(mesh: &PolyMesh, tri: &TriMesh, weight: NormalWeight) -> Self {
        PhongField {
            vertex_normals: vertex_normals_from(mesh, &tri.face_normals, weight),
        }
    }

    /// The three corner normals of `tri`, a cancelled vertex normal replaced by the face
    /// normal.
    ///
    /// Written out rather than with `[T; 3]::map`: a map whose closure indexes (and so may
    /// panic) compiles to an out-of-line `try_map` call on the per-hit path.
    #[inline(always)]
    pub fn corner_normals(&self, mesh: &TriMesh, tri: u32) -> [Vec3; 3] {
        let face = mesh.face_normal(tri);
        let [a, b, c] = mesh.tris[tri as usize];
        let n = &self.vertex_normals;
        let or_face = |n: Vec3| if n == Vec3::ZERO { face } else { n };
        [
            or_face(n[a as usize]),
            or_face(n[b as usize]),
            or_face(n[c as usize]),
        ]
    }
}

/// Normalise an interpolated normal; where the corner normals cancel (opposite normals at
/// two corners) fall back to the face normal.
#[inline]
pub fn normalize_or(n: Vec3, fallback: Vec3) -> Vec3 {
    normalize_or_else(n.into(), || fallback).into()
}

/// [`normalize_or`] of a vector in SIMD registers' layout (the same operations, so the
/// same bits), with the fallback computed only when it is needed, so a hit that
/// normalises (almost every hit) does not load it. The result stays in the layout, so a
/// hit that stores it does not pack and unpack it on the way.
#[inline(always)]
pub fn normalize_or_else(n: Vec3A, fallback: impl FnOnce() -> Vec3) -> Vec3A {
    let len2 = n.length_squared();
    if len2 > 1e-12 && len2.is_finite() {
        n * len2.sqrt().recip()
    } else {
        fallback().into()
    }
}

/// [`normalize_or_else`], with `sse41` by one `dpps` that leaves the squared length in
/// every lane, whose square root and reciprocal are then made lane by lane: the same
/// operations, so the same bits (the product sum is `x x + y y`, then `+ (z z + 0)`, and
/// `z z + 0` is `z z`, never `-0`), 9 instructions where the SSE2 sum, the scalar root and
/// the reciprocal's broadcast are 14.
#[inline(always)]
pub fn normalize_lanes_or_else(
    n: Vec3A,
    sse41: Option<Sse41>,
    fallback: impl FnOnce() -> Vec3,
) -> Vec3A {
    #[cfg(target_arch = "x86_64")]
    if let Some(sse41) = sse41 {
        // SAFETY: the token says the CPU has SSE4.1.
        return unsafe { normalize_sse41(n, sse41, fallback) };
    }
    let _ = sse41;
    normalize_or_else(n, fallback)
}

/// [`normalize_lanes_or_else`] with SSE4.1.
///
/// # Safety
///
/// The CPU has SSE4.1 (which `_proof` says).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn normalize_sse41(n: Vec3A, _proof: Sse41, fallback: impl FnOnce() -> Vec3) -> Vec3A {
    use std::arch::x86_64::{_mm_cvtss_f32, _mm_div_ps, _mm_dp_ps, _mm_set1_ps, _mm_sqrt_ps};
    // SAFETY: the caller's CPU has SSE4.1.
    unsafe {
        let len2 = _mm_dp_ps::<0x7f>(n.into(), n.into());
        let l = _mm_cvtss_f32(len2);
        if l > 1e-12 && l.is_finite() {
            n * Vec3A::from(_mm_div_ps(_mm_set1_ps(1.0), _mm_sqrt_ps(len2)))
        } else {
            cold_fallback(fallback)
        }
    }
}

/// `fallback()` out of line and cold, so that the common path falls through past it
/// (what `fallback` borrows must be in memory for the call: it should capture values).
#[cold]
#[inline(never)]
fn cold_fallback(fallback: impl FnOnce() -> Vec3) -> Vec3A {
    fallback().into()
}

/// Hanika's shadow-terminator point ("Hacking the shadow terminator", Ray Tracing Gems
/// II, 2021): move the flat hit point onto the curved surface the vertex normals imply, by
/// projecting it onto each vertex's tangent plane where it lies below it and blending the
/// projections barycentrically.
#[inline]
pub fn terminator_point(corners: [Vec3; 3], normals: [Vec3; 3], b: Vec3, p: Vec3) -> Vec3 {
    let (c, n) = (corners.map(Vec3A::from), normals.map(Vec3A::from));
    terminator_point_a(c, n, b.into(), p.into(), false, None).into()
}

/// [`terminator_point`] in SIMD registers' layout, of the normals as wound or (`negated`)
/// negated, with the bits of the scalar code. The three corners' tangent-plane distances
/// are made side by side: `u_k = (c_k - p) . n_k`, the negated `(p - c_k) . n_k` of the
/// scalar code (a negated operand negates each product and so each sum exactly, rounding
/// being symmetric; where a sum is zero its sign may differ, which the clamp below
/// erases), which spares a copy of `p` a corner. Under SSE2 the products are transposed
/// into one vector a component, so that one pair of additions sums the three in the
/// scalar order (x + y, then + z); with `sse41` each is one `dpps` (x + y, then + (z +
/// 0), the same sum but for a zero's sign). The scalar code's clamp `d = min(-u, 0)` is
/// made as `e = max(u, -0) = -d` (the same bits for every `u`, zeros and NaN included:
/// both pick their second operand), so that no flip makes `-u`: the weighted offsets
/// `b_k e_k = -(b_k d_k)` are then added where the scalar code subtracts `b_k d_k`, the
/// same operation. The negated normals are one sign flip of `u` and one of the weighted
/// offsets, not three negated normals. The fourth lanes are never read into the first
/// three. (Where an input is NaN, the result's NaN may carry the other sign.)
#[inline(always)]
pub(super) fn terminator_point_a(
    corners: [Vec3A; 3],
    normals: [Vec3A; 3],
    b: Vec3A,
    p: Vec3A,
    negated: bool,
    sse41: Option<Sse41>,
) -> Vec3A {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{
            __m128, _mm_add_ps, _mm_max_ps, _mm_mul_ps, _mm_set1_ps, _mm_setzero_ps,
            _mm_shuffle_ps, _mm_xor_ps,
        };
        let v: [__m128; 3] = [
            (corners[0] - p).into(),
            (corners[1] - p).into(),
            (corners[2] - p).into(),
        ];
        let n: [__m128; 3] = [normals[0].into(), normals[1].into(), normals[2].into()];
        let u = match sse41 {
            // SAFETY: the token says the CPU has SSE4.1.
            Some(_) => unsafe { tangent_distances_sse41(v, n) },
            None => tangent_distances(v, n),
        };
        // SAFETY: SSE2 is part of x86-64.
        unsafe {
            let sign = _mm_set1_ps(if negated { -0.0 } else { 0.0 });
            let e = _mm_max_ps(_mm_xor_ps(u, sign), _mm_set1_ps(-0.0));
            let s = _mm_xor_ps(_mm_mul_ps(b.into(), e), sign);
            let mut offset = _mm_setzero_ps();
            offset = _mm_add_ps(offset, _mm_mul_ps(_mm_shuffle_ps::<0>(s, s), n[0]));
            offset = _mm_add_ps(
                offset,
                _mm_mul_ps(_mm_shuffle_ps::<0b01_01_01_01>(s, s), n[1]),
            );
            offset = _mm_add_ps(
                offset,
                _mm_mul_ps(_mm_shuffle_ps::<0b10_10_10_10>(s, s), n[2]),
            );
            p + Vec3A::from(offset)
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = sse41;
        let mut offset = Vec3A::ZERO;
        for k in 0..3 {
            let n = if negated { -normals[k] } else { normals[k] };
            let d = (p - corners[k]).dot(n).min(0.0);
            offset -= b[k] * d * n;
        }
        p + offset
    }
}

/// `v_k . n_k` for the three corners `k`, as lane `k`: the products transposed into one
/// vector a component (x0 x1 y0 y1 and z0 z1 w0 w1, then each component of the three),
/// summed x + y, then + z.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn tangent_distances(
    v: [std::arch::x86_64::__m128; 3],
    n: [std::arch::x86_64::__m128; 3],
) -> std::arch::x86_64::__m128 {
    use std::arch::x86_64::{
        _mm_add_ps, _mm_movelh_ps, _mm_mul_ps, _mm_shuffle_ps, _mm_unpackhi_ps, _mm_unpacklo_ps,
    };
    // SAFETY: SSE2 is part of x86-64.
    unsafe {
        let [v0, v1, v2] = [
            _mm_mul_ps(v[0], n[0]),
            _mm_mul_ps(v[1], n[1]),
            _mm_mul_ps(v[2], n[2]),
        ];
        let (xy, zw) = (_mm_unpacklo_ps(v0, v1), _mm_unpackhi_ps(v0, v1));
        let x = _mm_movelh_ps(xy, v2);
        let y = _mm_shuffle_ps::<0b11_01_11_10>(xy, v2);
        let z = _mm_shuffle_ps::<0b11_10_01_00>(zw, v2);
        _mm_add_ps(_mm_add_ps(x, y), z)
    }
}

/// [`tangent_distances`] by one `dpps` a corner, each writing its lane only (the others
/// `+0`, so their bitwise or is the three; the fourth lane is `+0`).
///
/// # Safety
///
/// The CPU has SSE4.1.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn tangent_distances_sse41(
    v: [std::arch::x86_64::__m128; 3],
    n: [std::arch::x86_64::__m128; 3],
) -> std::arch::x86_64::__m128 {
    use std::arch::x86_64::{_mm_dp_ps, _mm_or_ps};
    // SAFETY: the caller's CPU has SSE4.1.
    unsafe {
        _mm_or_ps(
            _mm_or_ps(_mm_dp_ps::<0x71>(v[0], n[0]), _mm_dp_ps::<0x72>(v[1], n[1])),
            _mm_dp_ps::<0x74>(v[2], n[2]),
        )
    }
}

/// [`ShadingField::shadow_point`] of a field whose curved surface is the one the corner
/// normals `normals` of `hit`'s triangle (whose corner positions are `corners`) imply, as
/// wound: phong's (and lagrange-quadratic's) where the corners cannot be loaded as
/// [`shadow_point_a`] takes them.
#[inline(always)]
pub fn shadow_point_from(
    corners: [Vec3; 3],
    hit: &SurfacePoint,
    normals: [Vec3; 3],
    back_facing: bool,
) -> Vec3 {
    let [c0, c1, c2] = corners;
    let [n0, n1, n2] = normals;
    shadow_point_a(
        [c0.into(), c1.into(), c2.into()],
        hit,
        [n0.into(), n1.into(), n2.into()],
        back_facing,
    )
}

/// [`shadow_point_from`] of corners and normals in SIMD registers' layout, whose fourth
/// lanes it never reads into the first three (so they may hold anything finite). The back
/// side's normals are the negated ones, exactly as the product by -1 before negated them
/// (see [`terminator_point_a`]).
#[inline(always)]
pub fn shadow_point_a(
    corners: [Vec3A; 3],
    hit: &SurfacePoint,
    normals: [Vec3A; 3],
    back_facing: bool,
) -> Vec3 {
    terminator_point_a(
        corners,
        normals,
        hit.b.into(),
        hit.p.into(),
        back_facing,
        None,
    )
    .into()
}

/// Corner indices checked once against a vertex count `len`: each is below `len - 1`, so
/// each entry of a per-vertex array at least that long can be read by one 16-byte load,
/// whose fourth lane is the next entry's first component. One load a corner where a
/// 12-byte `Vec3` takes two and their packing; the three comparisons, made once, stand
/// in for the bounds checks of every array read at the corners (the positions and the
/// vertex normals of a hit), and the entries' offsets (three floats a vertex) are made
/// once for all of them.
#[derive(Debug, Clone, Copy)]
pub struct WideCorners {
    /// The corners' offsets in floats, `3 t[k]`.
    offsets: [usize; 3],
    len: usize,
}

impl WideCorners {
    /// The corners `t` checked against `len`; `None` where one is the last vertex (or out
    /// of range).
    #[inline(always)]
    pub fn new(t: [u32; 3], len: usize) -> Option<WideCorners> {
        let below = len.saturating_sub(1);
        let [a, b, c] = t.map(|i| i as usize);
        (a < below && b < below && c < below).then_some(WideCorners {
            offsets: [3 * a, 3 * b, 3 * c],
            len,
        })
    }

    /// The count the corners were checked against.
    #[inline(always)]
    pub fn vertex_count(self) -> usize {
        self.len
    }

    /// The entries of `v` at the corners in SIMD registers' layout. Panics where `v` is
    /// shorter than the count the corners were checked against.
    #[inline(always)]
    pub fn load(self, v: &[Vec3]) -> [Vec3A; 3] {
        assert!(v.len() >= self.len, "fewer entries than vertices");
        // SAFETY: as just checked.
        unsafe { self.load_unchecked(v) }
    }

    /// [`Self::load`] without its check, for a caller that knows `v`'s length.
    ///
    /// # Safety
    ///
    /// `v` is at least as long as the count the corners were checked against
    /// ([`Self::vertex_count`]).
    #[inline(always)]
    pub unsafe fn load_unchecked(self, v: &[Vec3]) -> [Vec3A; 3] {
        let [a, b, c] = self.offsets;
        #[cfg(target_arch = "x86_64")]
        {
            let f = v.as_ptr().cast::<f32>();
            // SAFETY: the offset of an index below `self.len - 1 <= v.len() - 1` (the
            // caller's promise) has the 16 bytes from its entry inside `v` (its own 12 and
            // the first 4 of the next).
            let load = |o: usize| unsafe { std::arch::x86_64::_mm_loadu_ps(f.add(o)) };
            [load(a).into(), load(b).into(), load(c).into()]
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            [v[a / 3].into(), v[b / 3].into(), v[c / 3].into()]
        }
    }
}

/// The entries of `v` at corners `t` as [`WideCorners::load`] reads them, where every
/// corner has a next entry; `None` where one is `v`'s last (or out of range).
#[inline(always)]
pub fn wide_corners(v: &[Vec3], t: [u32; 3]) -> Option<[Vec3A; 3]> {
    Some(WideCorners::new(t, v.len())?.load(v))
}

impl ShadingField for PhongField {
    #[inline]
    fn shading_normal(&self, mesh: &TriMesh, hit: &SurfacePoint) -> Vec3 {
        let [n0, n1, n2] = self.corner_normals(mesh, hit.tri);
        normalize_or(
            n0 * hit.b.x + n1 * hit.b.y + n2 * hit.b.z,
            mesh.face_normal(hit.tri),
        )
    }

    /// The corners and vertex normals read as whole lanes where they can be (the normals
    /// through a slice as long as the positions, so their checks are the positions'); a
    /// cancelled vertex normal, whose face-normal fallback the lanes do not make, and a
    /// corner at the last vertex take [`PhongField::shadow_point_rest`].
    #[inline(always)]
    fn shadow_point(&self, mesh: &TriMesh, hit: &SurfacePoint, back_facing: bool) -> Vec3 {
        let t = mesh.tris[hit.tri as usize];
        let p = &mesh.positions;
        let n = &self.vertex_normals[..p.len()];
        if let (Some(corners), Some(normals)) = (wide_corners(p, t), wide_corners(n, t)) {
            if !normals.contains(&Vec3A::ZERO) {
                return shadow_point_a(corners, hit, normals, back_facing);
            }
        }
        self.shadow_point_rest(mesh, hit, back_facing)
    }
}

impl PhongField {
    /// [`ShadingField::shadow_point`] over [`PhongField::corner_normals`], where the
    /// corners cannot be read as whole lanes or a vertex normal cancelled: out of line and
    /// cold, so the common path inlined into the hit stays short.
    #[cold]
    #[inline(never)]
    pub(super) fn shadow_point_rest(
        &self,
        mesh: &TriMesh,
        hit: &SurfacePoint,
        back_facing: bool,
    ) -> Vec3 {
        let normals = self.corner_normals(mesh, hit.tri);
        shadow_point_from(mesh.corners(hit.tri), hit, normals, back_facing)
    }
}
