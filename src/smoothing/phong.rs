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
    normalize_or_else(n.into(), || fallback)
}

/// [`normalize_or`] of a vector in SIMD registers' layout (the same operations, so the
/// same bits), with the fallback computed only when it is needed, so a hit that
/// normalises (almost every hit) does not load it.
#[inline(always)]
pub fn normalize_or_else(n: Vec3A, fallback: impl FnOnce() -> Vec3) -> Vec3 {
    let len2 = n.length_squared();
    if len2 > 1e-12 && len2.is_finite() {
        (n * len2.sqrt().recip()).into()
    } else {
        fallback()
    }
}

/// Hanika's shadow-terminator point ("Hacking the shadow terminator", Ray Tracing Gems
/// II, 2021): move the flat hit point onto the curved surface the vertex normals imply, by
/// projecting it onto each vertex's tangent plane where it lies below it and blending the
/// projections barycentrically.
#[inline]
pub fn terminator_point(corners: [Vec3; 3], normals: [Vec3; 3], b: Vec3, p: Vec3) -> Vec3 {
    terminator_point_a(corners.map(Vec3A::from), normals.map(Vec3A::from), b, p)
}

/// [`terminator_point`] in SIMD registers' layout: each vector operation is the scalar
/// one lane by lane and the dot product adds in the scalar order, so the bits are the
/// scalar ones, in about half the instructions of a hit's shadow point.
#[inline(always)]
fn terminator_point_a(corners: [Vec3A; 3], normals: [Vec3A; 3], b: Vec3, p: Vec3) -> Vec3 {
    let p = Vec3A::from(p);
    let mut offset = Vec3A::ZERO;
    for k in 0..3 {
        let d = (p - corners[k]).dot(normals[k]).min(0.0);
        offset -= b[k] * d * normals[k];
    }
    (p + offset).into()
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
/// side's normals are negated, exactly as the product by -1 before negated them; the front
/// side's are used as they are, which the product by 1 before left bit for bit.
#[inline(always)]
pub fn shadow_point_a(
    corners: [Vec3A; 3],
    hit: &SurfacePoint,
    normals: [Vec3A; 3],
    back_facing: bool,
) -> Vec3 {
    let normals = if back_facing {
        normals.map(|n| -n)
    } else {
        normals
    };
    terminator_point_a(corners, normals, hit.b, hit.p)
}

/// The entries of `v` at corners `t` in SIMD registers' layout, each read by one 16-byte
/// load whose fourth lane is the next entry's first component, where every corner has a
/// next entry; `None` where one is `v`'s last (or out of range). One load a corner where
/// a 12-byte `Vec3` takes two and their packing; the three comparisons stand in for the
/// bounds checks.
#[inline(always)]
pub fn wide_corners(v: &[Vec3], t: [u32; 3]) -> Option<[Vec3A; 3]> {
    let below = v.len().saturating_sub(1);
    let [a, b, c] = t.map(|i| i as usize);
    if !(a < below && b < below && c < below) {
        return None;
    }
    #[cfg(target_arch = "x86_64")]
    {
        let f = v.as_ptr().cast::<f32>();
        // SAFETY: an index below `v.len() - 1` has the 16 bytes from its entry inside `v`
        // (its own 12 and the first 4 of the next entry).
        let load = |i: usize| unsafe { std::arch::x86_64::_mm_loadu_ps(f.add(3 * i)) };
        Some([load(a).into(), load(b).into(), load(c).into()])
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        Some([v[a].into(), v[b].into(), v[c].into()])
    }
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
