//! Phong shading: the barycentric interpolation of vertex normals, normalised. The
//! standard smooth shading of every renderer, which the paper does not compare against.

use glam::{Vec3, Vec3A};

use super::normals::{vertex_normals, vertex_normals_from};
use super::{ShadingField, SurfacePoint, TriMesh};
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

/// Hanika's shadow-terminator point ("Hacking the shadow terminator", Ray Tracing Gems
/// II, 2021): move the flat hit point onto the curved surface the vertex normals imply, by
/// projecting it onto each vertex's tangent plane where it lies below it and blending the
/// projections barycentrically.
#[inline]
pub fn terminator_point(corners: [Vec3; 3], normals: [Vec3; 3], b: Vec3, p: Vec3) -> Vec3 {
    let (c, n) = (corners.map(Vec3A::from), normals.map(Vec3A::from));
    terminator_point_a(c, n, b.into(), p.into(), false).into()
}

/// [`terminator_point`] in SIMD registers' layout, of the normals as wound or (`negated`)
/// negated, with the bits of the scalar code. The three corners' tangent-plane distances
/// are made side by side: the products `(c_k - p) n_k` transposed into one vector a
/// component, so that one pair of additions sums the three dot products in the scalar
/// order (x + y, then + z), one sign flip makes them the scalar code's `(p - c_k) . n_k`,
/// one minimum clamps them and one product weights them by `b`. A negated operand
/// negates each product and so each sum exactly (rounding is symmetric; where a sum is
/// zero its sign may differ, which the clamp's minimum with +0 erases): so `c_k - p`,
/// which spares a copy of `p` a corner, is one flip of the sums, and the negated normals
/// are one flip less of the sums and one flip of the weighted offsets, not three negated
/// normals. The fourth lanes are never read into the first three.
#[inline(always)]
pub(super) fn terminator_point_a(
    corners: [Vec3A; 3],
    normals: [Vec3A; 3],
    b: Vec3A,
    p: Vec3A,
    negated: bool,
) -> Vec3A {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{
            __m128, _mm_add_ps, _mm_min_ps, _mm_movelh_ps, _mm_mul_ps, _mm_set1_ps, _mm_setzero_ps,
            _mm_shuffle_ps, _mm_sub_ps, _mm_unpackhi_ps, _mm_unpacklo_ps, _mm_xor_ps,
        };
        let [v0, v1, v2]: [__m128; 3] = [
            ((corners[0] - p) * normals[0]).into(),
            ((corners[1] - p) * normals[1]).into(),
            ((corners[2] - p) * normals[2]).into(),
        ];
        // SAFETY: SSE2 is part of x86-64.
        unsafe {
            // x0 x1 y0 y1 and z0 z1 w0 w1, then each component of the three products.
            let (xy, zw) = (_mm_unpacklo_ps(v0, v1), _mm_unpackhi_ps(v0, v1));
            let x = _mm_movelh_ps(xy, v2);
            let y = _mm_shuffle_ps::<0b11_01_11_10>(xy, v2);
            let z = _mm_shuffle_ps::<0b11_10_01_00>(zw, v2);
            let sign = _mm_set1_ps(if negated { -0.0 } else { 0.0 });
            let flip = _mm_xor_ps(sign, _mm_set1_ps(-0.0));
            let dot = _mm_xor_ps(_mm_add_ps(_mm_add_ps(x, y), z), flip);
            let d = _mm_min_ps(dot, _mm_setzero_ps());
            let s = _mm_xor_ps(_mm_mul_ps(b.into(), d), sign);
            let mut offset = _mm_setzero_ps();
            offset = _mm_sub_ps(
                offset,
                _mm_mul_ps(_mm_shuffle_ps::<0>(s, s), normals[0].into()),
            );
            offset = _mm_sub_ps(
                offset,
                _mm_mul_ps(_mm_shuffle_ps::<0b01_01_01_01>(s, s), normals[1].into()),
            );
            offset = _mm_sub_ps(
                offset,
                _mm_mul_ps(_mm_shuffle_ps::<0b10_10_10_10>(s, s), normals[2].into()),
            );
            p + Vec3A::from(offset)
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let mut offset = Vec3A::ZERO;
        for k in 0..3 {
            let n = if negated { -normals[k] } else { normals[k] };
            let d = (p - corners[k]).dot(n).min(0.0);
            offset -= b[k] * d * n;
        }
        p + offset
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
    terminator_point_a(corners, normals, hit.b.into(), hit.p.into(), back_facing).into()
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

    /// The entries of `v` at the corners in SIMD registers' layout. Panics where `v` is
    /// shorter than the count the corners were checked against.
    #[inline(always)]
    pub fn load(self, v: &[Vec3]) -> [Vec3A; 3] {
        assert!(v.len() >= self.len, "fewer entries than vertices");
        let [a, b, c] = self.offsets;
        #[cfg(target_arch = "x86_64")]
        {
            let f = v.as_ptr().cast::<f32>();
            // SAFETY: the offset of an index below `self.len - 1 <= v.len() - 1` has the
            // 16 bytes from its entry inside `v` (its own 12 and the first 4 of the next).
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
