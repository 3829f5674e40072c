//! The smoothing methods. Each turns a [`PolyMesh`] into a [`Prepared`]: the triangles
//! the renderer traces and the shading-normal field it shades them with.
//!
//! One file per method; this module holds what they share: the triangle mesh, the
//! [`ShadingField`] trait the renderer is generic over, and the dispatch from [`Method`].

pub mod catmull_clark;
pub mod crease;
pub mod flat;
pub mod lagrange_curve;
pub mod lagrange_quadratic;
pub mod lagrange_surface;
pub mod loop_subdivision;
pub mod normals;
pub mod phong;
pub mod simple;
pub mod subdivision;

use std::borrow::Cow;
use std::time::Instant;

use glam::{Vec3, Vec3A};

use crate::error::Result;
use crate::mesh::topology::EdgeMap;
use crate::mesh::PolyMesh;
use crate::method::Method;
use crease::Creases;
pub use crease::SmoothAngle;
use phong::WideCorners;

/// Triangles ready for tracing: the polygons of a mesh fan-triangulated, degenerate
/// faces and triangles left out.
#[derive(Debug, Clone, Default)]
pub struct TriMesh {
    /// Vertex positions (shared with the polygon mesh's numbering).
    pub positions: Vec<Vec3>,
    /// Vertex indices per triangle.
    pub tris: Vec<[u32; 3]>,
    /// The polygon each triangle came from.
    pub tri_face: Vec<u32>,
    /// Unit normal of each polygon (Newell's), the flat shading normal; zero for the
    /// degenerate polygons, which have no triangles.
    pub face_normals: Vec<Vec3>,
    /// Material per polygon (empty: material 0).
    pub face_materials: Vec<u32>,
}

impl TriMesh {
    /// Fan-triangulate `mesh`, leaving out degenerate polygons and zero-area triangles.
    pub fn from_poly(mesh: &PolyMesh) -> TriMesh {
        let mut t = TriMesh {
            positions: mesh.positions.clone(),
            tris: Vec::with_capacity(mesh.triangle_count()),
            tri_face: Vec::with_capacity(mesh.triangle_count()),
            face_normals: normals::face_normals(mesh),
            face_materials: mesh.face_materials.clone(),
        };
        for f in 0..mesh.face_count() {
            if t.face_normals[f] == Vec3::ZERO {
                continue;
            }
            let face = mesh.face(f);
            if let [a, b, c] = *face {
                // A triangle that is not degenerate passes `triangle_normal` too: its cross
                // product is the Newell normal, and the product of two edge lengths is
                // below the sum of the squared edge lengths that `traced_area_normal`
                // compares with.
                t.tris.push([a, b, c]);
                t.tri_face.push(f as u32);
                continue;
            }
            for k in 1..face.len() - 1 {
                let tri = [face[0], face[k], face[k + 1]];
                let [a, b, c] = tri.map(|i| mesh.positions[i as usize]);
                if crate::geometry::triangle_normal(a, b, c).is_some() {
                    t.tris.push(tri);
                    t.tri_face.push(f as u32);
                }
            }
        }
        t
    }

    /// The three corner positions of triangle `tri`.
    #[inline]
    pub fn corners(&self, tri: u32) -> [Vec3; 3] {
        self.tris[tri as usize].map(|i| self.positions[i as usize])
    }

    /// Every triangle's [`Self::corners`], in triangle order: what a BVH is built over.
    pub fn all_corners(&self) -> Vec<[Vec3; 3]> {
        (0..self.tris.len() as u32)
            .map(|t| self.corners(t))
            .collect()
    }

    /// The flat (polygon) normal of triangle `tri`.
    #[inline]
    pub fn face_normal(&self, tri: u32) -> Vec3 {
        self.face_normals[self.tri_face[tri as usize] as usize]
    }

    /// The material of triangle `tri`.
    #[inline]
    pub fn material(&self, tri: u32) -> u32 {
        self.face_materials
            .get(self.tri_face[tri as usize] as usize)
            .copied()
            .unwrap_or(0)
    }

    /// The edge adjacency of the triangles (not of the polygons: a quad's diagonal is an
    /// edge here). `corner_edges[3 t + k]` is the edge from corner `k` to `k + 1` of
    /// triangle `t`, and an edge use's `face` is a triangle index.
    pub fn edge_map(&self) -> EdgeMap {
        let triangles = PolyMesh {
            face_starts: (0..=self.tris.len() as u32).map(|t| 3 * t).collect(),
            indices: self.tris.iter().flatten().copied().collect(),
            ..Default::default()
        };
        EdgeMap::new(&triangles)
    }
}

/// A hit on a triangle as a shading field sees it.
#[derive(Debug, Clone, Copy)]
pub struct SurfacePoint {
    /// Triangle index in the [`TriMesh`].
    pub tri: u32,
    /// Barycentric coordinates: `p = b.x p0 + b.y p1 + b.z p2`.
    pub b: Vec3,
    /// The hit point on the flat triangle.
    pub p: Vec3,
}

/// A hit on a triangle as the renderer has it when it asks for the shading: the
/// [`SurfacePoint`] in SIMD registers' layout, with the corners it was made from.
#[derive(Debug, Clone, Copy)]
pub struct LaneHit {
    /// Triangle index in the [`TriMesh`].
    pub tri: u32,
    /// Barycentric coordinates, as in [`SurfacePoint::b`] (the fourth lane anything
    /// finite).
    pub b: Vec3A,
    /// The hit point on the flat triangle (the fourth lane anything finite).
    pub p: Vec3A,
    /// The triangle's corner positions (the fourth lanes anything finite).
    pub corners: [Vec3A; 3],
    /// The corner indices as checked for whole-lane loads, where no corner is the last
    /// vertex: any per-vertex array as long as the positions reads at them without checks
    /// of its own.
    pub wide: Option<WideCorners>,
    /// Where the hit is made by code compiled for AVX2: the proof that the field's code
    /// inlined into it may use SSE4.1's instructions (see [`Sse41`]).
    pub sse41: Option<Sse41>,
}

pub use proof::Sse41;

/// [`Sse41`]'s own module, so that its field is private to the module alone: nothing else,
/// not even the rest of `smoothing`, can write `Sse41(())`, and the only way to one is the
/// `unsafe` [`Sse41::new_unchecked`].
mod proof {
    /// Proof that the CPU has SSE4.1, which every AVX2 CPU has. A hit made by the copy of the
    /// renderer's hit compiled for AVX2 carries one ([`LaneHit::sse41`](super::LaneHit::sse41)), so
    /// that the field's code inlined into that copy takes the instructions SSE2 lacks (a dot
    /// product in one `dpps`, 16-bit integers widened by one `pmovsxwd` from memory), while the
    /// baseline copy of the same code, whose hits carry none, takes SSE2's. The constant `Some` or
    /// `None` of each copy decides the branch at compile time. Each use gives the bits of the SSE2
    /// code it replaces (tests compare them), but for the terminator point's tangent-plane
    /// distances, whose zeros may differ in sign: the clamp after them makes every zero -0 in both
    /// forms, so the terminator point has the same bits. Only made on x86-64 (a hit made elsewhere
    /// carries none).
    #[derive(Debug, Clone, Copy)]
    pub struct Sse41(());

    impl Sse41 {
        /// The proof, unchecked.
        ///
        /// # Safety
        ///
        /// The CPU has SSE4.1.
        #[inline(always)]
        pub unsafe fn new_unchecked() -> Sse41 {
            Sse41(())
        }
    }
}

impl LaneHit {
    /// The [`SurfacePoint`] of the hit.
    #[inline(always)]
    pub fn point(&self) -> SurfacePoint {
        SurfacePoint {
            tri: self.tri,
            b: self.b.into(),
            p: self.p.into(),
        }
    }
}

/// A shading-normal field over a triangle mesh. The renderer is generic over it, so the
/// per-hit call is static and inlined.
pub trait ShadingField: Sync {
    /// The unit shading normal at `hit`, on the side the mesh's winding calls outside.
    fn shading_normal(&self, mesh: &TriMesh, hit: &SurfacePoint) -> Vec3;

    /// Where shadow rays from `hit` start. The flat hit point, unless the field implies a
    /// curved surface (the shadow-terminator fix of Hanika 2021). `back_facing`: the hit is
    /// seen from the side opposite the winding, where the curved surface is the one the
    /// negated normals imply (the normals as wound would move the point through the
    /// triangle, away from the viewer's side).
    #[inline]
    fn shadow_point(&self, _mesh: &TriMesh, hit: &SurfacePoint, _back_facing: bool) -> Vec3 {
        hit.p
    }

    /// The shading normal at `hit` and where its shadow rays start: the
    /// [`ShadingField::shadow_point`] on the side `back_facing` if `terminator`, else the
    /// hit point; both in SIMD registers' layout (the fourth lanes anything finite). What
    /// a renderer's hit asks for: one call, so that a field whose two read the same corner
    /// data can share the reads and their checks with the hit point's.
    #[inline(always)]
    fn normal_and_shadow_from(
        &self,
        mesh: &TriMesh,
        hit: &LaneHit,
        terminator: bool,
        back_facing: bool,
    ) -> (Vec3A, Vec3A) {
        normal_and_shadow_point(self, mesh, &hit.point(), terminator, back_facing)
    }
}

/// [`ShadingField::normal_and_shadow_from`] by the two calls: [`ShadingField::shading_normal`]
/// and, if `terminator`, [`ShadingField::shadow_point`], else `hit.p`.
#[inline(always)]
pub fn normal_and_shadow_point<F: ShadingField + ?Sized>(
    field: &F,
    mesh: &TriMesh,
    hit: &SurfacePoint,
    terminator: bool,
    back_facing: bool,
) -> (Vec3A, Vec3A) {
    let ns = field.shading_normal(mesh, hit);
    let from = if terminator {
        field.shadow_point(mesh, hit, back_facing)
    } else {
        hit.p
    };
    (ns.into(), from.into())
}

/// The shading field a method prepared, one variant per field type.
#[derive(Debug, Clone)]
pub enum Field {
    Flat(flat::FlatField),
    Phong(phong::PhongField),
    LagrangeCurve(lagrange_curve::LagrangeCurveField),
    LagrangeQuadratic(lagrange_quadratic::LagrangeQuadraticField),
    /// Curved patches, traced by `accel::patch` rather than as the flat triangles.
    LagrangeSurface(lagrange_surface::LagrangeSurfaceField),
}

/// Something to run with the concrete field type: how generic code (the renderer) gets a
/// monomorphic hot path from a [`Field`].
pub trait FieldVisitor {
    type Output;
    fn visit<F: ShadingField>(self, field: &F) -> Self::Output;
}

impl Field {
    /// Run `v` with the concrete field.
    pub fn visit<V: FieldVisitor>(&self, v: V) -> V::Output {
        match self {
            Field::Flat(f) => v.visit(f),
            Field::Phong(f) => v.visit(f),
            Field::LagrangeCurve(f) => v.visit(f),
            Field::LagrangeQuadratic(f) => v.visit(f),
            Field::LagrangeSurface(f) => v.visit(f),
        }
    }
}

/// What a method made: the triangles to trace, the field to shade them with, and what it
/// cost.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub method: Method,
    /// The smooth angle it was prepared with (off: the paper's rule).
    pub smooth_angle: SmoothAngle,
    pub mesh: TriMesh,
    pub field: Field,
    /// Polygons of the mesh as the method left it (after any subdivision).
    pub faces: usize,
    /// Vertices of the mesh as the method left it.
    pub vertices: usize,
    /// Wall time of the preparation, milliseconds.
    pub prepare_ms: f64,
}

impl Prepared {
    /// Triangles traced.
    pub fn triangles(&self) -> usize {
        self.mesh.tris.len()
    }
}

/// Prepare `mesh` for rendering with `method`, normals averaged across every edge (the
/// paper's rule).
pub fn prepare(mesh: &PolyMesh, method: Method) -> Result<Prepared> {
    prepare_with(mesh, method, SmoothAngle::OFF)
}

/// Prepare `mesh` for rendering with `method`, the edges sharper than `smooth_angle`
/// creases (see [`crease`]): split normals for the smooth modes, sharp edges for
/// subdivision.
pub fn prepare_with(
    mesh: &PolyMesh,
    method: Method,
    smooth_angle: SmoothAngle,
) -> Result<Prepared> {
    let start = Instant::now();
    let creases = if smooth_angle.is_off() {
        Creases::default()
    } else {
        Creases::by_angle(mesh, &EdgeMap::new(mesh), smooth_angle)
    };
    // Subdivision changes the mesh, then shades it like any other: flat, as the paper
    // does, or with `+phong` the vertex normals of the finer mesh.
    let (mut poly, creases, shading) = match method {
        Method::Subdivide {
            scheme,
            levels,
            smooth,
        } => {
            let (sub, creases) = subdivision::subdivide_creased(mesh, scheme, levels, creases)?;
            let shading = if smooth {
                Method::Phong(crate::method::NormalWeight::Mean)
            } else {
                Method::Flat
            };
            (Cow::Owned(sub), creases, shading)
        }
        m => (Cow::Borrowed(mesh), creases, m),
    };
    // Normals split along the creases; flat shading has no vertex normals to split.
    if shading != Method::Flat && !creases.is_empty() {
        poly = Cow::Owned(crease::split_at_creases(&poly, &creases).into_owned());
    }
    let tri = TriMesh::from_poly(&poly);
    let field = match shading {
        Method::Flat | Method::Subdivide { .. } => Field::Flat(flat::FlatField),
        Method::Phong(weight) => Field::Phong(phong::PhongField::of(&poly, &tri, weight)),
        Method::LagrangeCurve { samples, nodes } => Field::LagrangeCurve(
            lagrange_curve::LagrangeCurveField::new(&poly, &tri, samples, nodes),
        ),
        Method::LagrangeQuadratic(rule) => Field::LagrangeQuadratic(
            lagrange_quadratic::LagrangeQuadraticField::new(&poly, &tri, rule),
        ),
        Method::LagrangeSurface {
            alpha_milli,
            shading,
        } => Field::LagrangeSurface(lagrange_surface::LagrangeSurfaceField::new(
            &poly,
            &tri,
            Method::alpha(alpha_milli),
            shading,
        )),
    };
    Ok(Prepared {
        method,
        smooth_angle,
        faces: poly.face_count(),
        vertices: poly.positions.len(),
        mesh: tri,
        field,
        prepare_ms: start.elapsed().as_secs_f64() * 1e3,
    })
}
