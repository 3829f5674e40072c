//! What the integrator traces: a surface that answers closest-hit and any-hit queries with
//! everything shading needs. A triangle mesh with a shading field is one; the analytic
//! surfaces of the accuracy experiments are another.

use glam::{Vec3, Vec3A};

use crate::accel::offset::hit_point_a;
use crate::accel::packet::PACKET_RAYS;
use crate::accel::patch::{self, PatchBvh};
use crate::accel::{Counters, Hit, Intersect, Ray};
use crate::geometry::triangle_normal_a;
use crate::smoothing::lagrange_surface::LagrangeSurfaceField;
use crate::smoothing::phong::WideCorners;
use crate::smoothing::{LaneHit, ShadingField, Sse41, SurfacePoint, TriMesh};

/// A shading-ready hit.
#[derive(Debug, Clone, Copy)]
pub struct SurfaceHit {
    pub t: f32,
    /// The hit point and a bound on its rounding error per axis.
    pub p: Vec3,
    pub p_error: Vec3,
    /// Unit geometric normal, faced to the ray that found the hit: negated where that ray
    /// sees the side opposite the winding ([`sees_back`]), decided once a hit, for its
    /// terminator point and for its shading's facing.
    pub ng: Vec3,
    /// Unit shading normal, as wound.
    pub ns: Vec3,
    /// Triangle index (or 0 for analytic surfaces) and barycentrics.
    pub tri: u32,
    pub b: Vec3,
    /// Polygon id for the face-id pass and masks.
    pub face: u32,
    pub material: u32,
    /// Where shadow rays from the hit start, before the offset off the surface: the
    /// terminator point where the query asked for it (`terminator`), else `p`. Made with
    /// the hit, where its triangle's corners and normals are at hand for the shading
    /// normal already, rather than read again when the first shadow ray is spawned.
    pub shadow_from: Vec3,
}

/// True when `ray` sees the side of geometric normal `ng` opposite the winding: the one
/// test that faces a hit's geometric normal ([`SurfaceHit::ng`]) and picks the side of its
/// terminator point, so the two agree.
///
/// `ng . d > 0` in SIMD registers' layout: the decision of `ng . -d < 0` (each product
/// and sum of that one is this one's negated, exactly; where a sum is zero, or NaN, both
/// are false), without the negation.
#[inline(always)]
pub fn sees_back(ng: Vec3A, ray: &Ray) -> bool {
    ng.dot(ray.d.into()) > 0.0
}

/// `v`, negated if `negate`: the lanes' sign bits flipped by a mask of `-0.0` or `+0.0`,
/// the mask `phong::terminator_point_a` makes from the same flag, so
/// that one mask serves both where they are inlined together. Negation is that flip, so
/// the bits are `-v`'s.
#[inline(always)]
fn flip_if(v: Vec3A, negate: bool) -> Vec3A {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_set1_ps, _mm_xor_ps};
        // SAFETY: SSE2 is part of x86-64.
        Vec3A::from(unsafe { _mm_xor_ps(v.into(), _mm_set1_ps(if negate { -0.0 } else { 0.0 })) })
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        if negate {
            -v
        } else {
            v
        }
    }
}

/// The geometric normal `ng`, as wound, faced to `ray` as [`SurfaceHit::ng`] is.
#[inline]
pub fn faced(ng: Vec3, ray: &Ray) -> Vec3 {
    if sees_back(ng.into(), ray) {
        -ng
    } else {
        ng
    }
}

/// A traceable, shadeable surface.
///
/// The closest-hit queries take `terminator`: the hit's shadow rays will start where the
/// surface the shading normals imply lies ([`SurfaceHit::shadow_from`], Hanika's
/// shadow-terminator point; `back_facing` there when the ray sees the side opposite the
/// winding), else at the hit point. Only a scene that traces shadow rays with the fix on
/// asks for it, so a hit that spawns none does not pay for it.
pub trait Surface: Sync {
    fn intersect(
        &self,
        ray: &Ray,
        t_max: f32,
        terminator: bool,
        c: &mut Counters,
    ) -> Option<SurfaceHit>;
    fn occluded(&self, ray: &Ray, t_max: f32, c: &mut Counters) -> bool;
    /// [`Surface::intersect`] of a ray spawned at `from`, a hit on this surface (a mirror
    /// ray): the same answer, which a surface may find faster knowing where the ray starts.
    fn intersect_from(
        &self,
        from: &SurfaceHit,
        ray: &Ray,
        t_max: f32,
        terminator: bool,
        c: &mut Counters,
    ) -> Option<SurfaceHit> {
        let _ = from;
        self.intersect(ray, t_max, terminator, c)
    }
    /// [`Surface::occluded`] of a ray spawned at `from`, a hit on this surface (a shadow
    /// ray), as [`Surface::intersect_from`].
    fn occluded_from(&self, from: &SurfaceHit, ray: &Ray, t_max: f32, c: &mut Counters) -> bool {
        let _ = from;
        self.occluded(ray, t_max, c)
    }
    /// [`Surface::intersect`] of each of `rays` (at most [`PACKET_RAYS`], a tile of primary
    /// rays) into `hits`, with the same answers bit for bit; one by one unless the surface
    /// traces packets.
    fn intersect_packet(
        &self,
        rays: &[Ray],
        t_max: f32,
        terminator: bool,
        hits: &mut [Option<SurfaceHit>],
        c: &mut Counters,
    ) {
        for (ray, hit) in rays.iter().zip(hits) {
            *hit = self.intersect(ray, t_max, terminator, c);
        }
    }
    /// Whether each of `rays` (at most [`PACKET_RAYS`], the shadow rays of a tile toward
    /// one light) is blocked within its range `t_max[i]`, into `occluded`: what
    /// [`Surface::occluded_from`] answers for a ray spawned at a hit of this surface
    /// (`from[i]`), else [`Surface::occluded`]; one by one unless the surface traces
    /// packets.
    fn occluded_packet(
        &self,
        from: &[Option<&SurfaceHit>],
        rays: &[Ray],
        t_max: &[f32],
        occluded: &mut [bool],
        c: &mut Counters,
    ) {
        for (((from, ray), &t), o) in from.iter().zip(rays).zip(t_max).zip(occluded) {
            *o = match from {
                Some(h) => self.occluded_from(h, ray, t, c),
                None => self.occluded(ray, t, c),
            };
        }
    }
}

/// A triangle mesh, its acceleration structure and its shading field.
pub struct MeshSurface<'a, A, F> {
    pub mesh: &'a TriMesh,
    pub accel: &'a A,
    pub field: &'a F,
}

impl<A: Intersect, F: ShadingField> MeshSurface<'_, A, F> {
    /// The shading-ready form of the triangle hit `h` along `ray`, put into `out`, with
    /// its terminator point if `terminator`; `sse41` where the caller is compiled for AVX2.
    /// The corners are read as whole lanes under one set of index checks
    /// ([`WideCorners`]), which the field's own per-vertex reads share, and the hit point,
    /// its error bound and the normals stay in that layout until stored. A corner at the
    /// last vertex, whose entry has no next one for a whole-lane load, takes
    /// [`Self::surface_hit_rest`], so that the field's code inlined here knows the corners'
    /// checks passed and has no branch of its own on them. Inlined into
    /// [`Self::surface_hit_avx2`] and [`Self::surface_hit_baseline`], so that it is
    /// compiled for each instruction set.
    #[inline(always)]
    fn surface_hit(
        &self,
        h: Hit,
        ray: &Ray,
        terminator: bool,
        sse41: Option<Sse41>,
        out: &mut Option<SurfaceHit>,
    ) {
        let mesh = self.mesh;
        match WideCorners::new(mesh.tris[h.tri as usize], mesh.positions.len()) {
            Some(w) => {
                let corners = w.load(&mesh.positions);
                self.hit_from(h, ray, terminator, corners, Some(w), sse41, out)
            }
            None => self.surface_hit_rest(h, ray, terminator, out),
        }
    }

    /// [`Self::surface_hit`] where a corner is the last vertex: the corners read one by
    /// one. Out of line and cold.
    #[cold]
    #[inline(never)]
    fn surface_hit_rest(&self, h: Hit, ray: &Ray, terminator: bool, out: &mut Option<SurfaceHit>) {
        let [a, b, c] = self.mesh.corners(h.tri);
        let corners = [a.into(), b.into(), c.into()];
        self.hit_from(h, ray, terminator, corners, None, None, out)
    }

    /// [`Self::surface_hit`] from the triangle's corners, read at the indices `wide`
    /// where they could be read as whole lanes.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn hit_from(
        &self,
        h: Hit,
        ray: &Ray,
        terminator: bool,
        corners: [Vec3A; 3],
        wide: Option<WideCorners>,
        sse41: Option<Sse41>,
        out: &mut Option<SurfaceHit>,
    ) {
        let mesh = self.mesh;
        let b = barycentrics_a(&h);
        let (p, p_error) = hit_point_a(&corners, b);
        let ng = triangle_normal_a(corners[0], corners[1], corners[2])
            .unwrap_or_else(|| mesh.face_normal(h.tri).into());
        let hit = LaneHit {
            tri: h.tri,
            b,
            p,
            corners,
            wide,
            sse41,
        };
        let back_facing = sees_back(ng, ray);
        // Faced here, before the field's work, so that the dot product that decided it
        // is dead by then (it was spilled across the field's code and read back); a sign
        // flip of the lanes by the mask the terminator point takes its side from, so the
        // two share it.
        let ng = flip_if(ng, back_facing);
        // Everything but the field's part written before the field's work, so that the
        // hit point's error bound, the geometric normal and the rest are not held in
        // registers (or spilled) across it.
        let out = out.insert(SurfaceHit {
            t: h.t,
            p: p.into(),
            p_error: p_error.into(),
            ng: ng.into(),
            ns: Vec3::ZERO,
            tri: h.tri,
            b: b.into(),
            face: mesh.tri_face[h.tri as usize],
            material: mesh.material(h.tri),
            shadow_from: Vec3::ZERO,
        });
        let (ns, shadow_from) =
            self.field
                .normal_and_shadow_from(mesh, &hit, terminator, back_facing);
        out.ns = ns.into();
        out.shadow_from = shadow_from.into();
    }
}

impl<A: Intersect, F: ShadingField> MeshSurface<'_, A, F> {
    /// [`Self::surface_hit`] of each of the triangle hits `found` along `rays`, into
    /// `hits`: compiled for AVX2 where the CPU has it (checked once a packet, or once a
    /// hit for single rays: a cached feature flag), else for the
    /// baseline. The operations are the same IEEE ones either way (no fused
    /// multiply-adds), so the bits are; AVX's three-operand forms spare the register copies
    /// that SSE's two-operand ones need before every shuffle and product whose inputs live
    /// on, which a smooth field's hit has more of than a flat one's (28 against 15 copies a
    /// hit in `surface_hit` on the uv-sphere, baseline). Each hit is its own call: inlined
    /// into the loop, the hit's values and the loop's competed for the registers.
    ///
    /// Each call writes its hit into its slot in place: [`Self::hit_from`] puts all but the
    /// field's part there by [`Option::insert`], then stores the shading normal and the
    /// shadow rays' start into it. Returned by value, or stored by the caller as `*slot =
    /// Some(..)`, the hit was built in a temporary by narrow stores (a `Vec3` is stored as
    /// 8 bytes and 4) and copied into the slot at once by 16-byte loads. A load that spans
    /// several stores cannot take its data from them, so every copy waited until the hit's
    /// stores had left for the cache: longest for a smooth field, whose shading normal ends
    /// the hit's longest chain of dependent operations.
    #[inline]
    fn make_hits(
        &self,
        found: &[Option<Hit>],
        rays: &[Ray],
        terminator: bool,
        hits: &mut [Option<SurfaceHit>],
    ) {
        debug_assert!(found.len() == rays.len() && hits.len() == rays.len());
        let slots = hits.iter_mut().zip(found).zip(rays);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            for ((slot, h), ray) in slots {
                match h {
                    // SAFETY: the CPU has AVX2.
                    Some(h) => unsafe { self.surface_hit_avx2(*h, ray, terminator, slot) },
                    None => *slot = None,
                }
            }
            return;
        }
        for ((slot, h), ray) in slots {
            match h {
                Some(h) => self.surface_hit_baseline(*h, ray, terminator, slot),
                None => *slot = None,
            }
        }
    }

    /// [`Self::surface_hit`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    #[inline(never)]
    fn surface_hit_avx2(&self, h: Hit, ray: &Ray, terminator: bool, out: &mut Option<SurfaceHit>) {
        // SAFETY: the CPU has AVX2 (this function's contract), so SSE4.1.
        let sse41 = Some(unsafe { Sse41::new_unchecked() });
        self.surface_hit(h, ray, terminator, sse41, out);
    }

    /// [`Self::surface_hit`] for the baseline instruction set, out of line as the AVX2
    /// one is.
    #[inline(never)]
    fn surface_hit_baseline(
        &self,
        h: Hit,
        ray: &Ray,
        terminator: bool,
        out: &mut Option<SurfaceHit>,
    ) {
        self.surface_hit(h, ray, terminator, None, out);
    }
}

/// The barycentrics of `h` in SIMD registers' layout (the fourth lane `b.z`): where the
/// field before them is 4 bytes wide with no padding between (as `Hit` is laid out now;
/// the test is a constant),
/// one 16-byte load of that field and them, inside `h`, and one shuffle, from which the
/// hit point's three broadcasts and the field's lanes are shuffles; else packed from the
/// components. Read one by one, they were two loads and two shuffles for the broadcasts
/// and two more to pack the lanes for a smooth field (three for `lagrange-quadratic`,
/// whose second use took a copy of its own).
#[inline(always)]
fn barycentrics_a(h: &Hit) -> Vec3A {
    #[cfg(target_arch = "x86_64")]
    if std::mem::size_of_val(&h.tri) == 4
        && std::mem::offset_of!(Hit, tri) + 4 == std::mem::offset_of!(Hit, b)
    {
        use std::arch::x86_64::{_mm_loadu_ps, _mm_shuffle_ps};
        use std::mem::offset_of;
        // SAFETY: SSE2 is part of x86-64; the 16 bytes from `tri` are `tri` and `b`, all
        // inside `h` and initialised (any 32 bits are an `f32`), read through a pointer
        // derived from all of `h`.
        unsafe {
            let v = _mm_loadu_ps(
                std::ptr::from_ref(h)
                    .cast::<u8>()
                    .add(offset_of!(Hit, tri))
                    .cast(),
            );
            return Vec3A::from(_mm_shuffle_ps::<0b11_11_10_01>(v, v));
        }
    }
    Vec3A::from(h.b)
}

impl<A: Intersect, F: ShadingField> Surface for MeshSurface<'_, A, F> {
    #[inline]
    fn intersect(
        &self,
        ray: &Ray,
        t_max: f32,
        terminator: bool,
        c: &mut Counters,
    ) -> Option<SurfaceHit> {
        let h = self.accel.intersect(ray, t_max, c)?;
        let mut hit = [None];
        self.make_hits(&[Some(h)], std::slice::from_ref(ray), terminator, &mut hit);
        hit[0]
    }

    #[inline]
    fn intersect_packet(
        &self,
        rays: &[Ray],
        t_max: f32,
        terminator: bool,
        hits: &mut [Option<SurfaceHit>],
        c: &mut Counters,
    ) {
        let mut found = [None; PACKET_RAYS];
        let found = &mut found[..rays.len()];
        self.accel.intersect_packet(rays, t_max, found, c);
        self.make_hits(found, rays, terminator, hits);
    }

    #[inline]
    fn occluded(&self, ray: &Ray, t_max: f32, c: &mut Counters) -> bool {
        self.accel.occluded(ray, t_max, c)
    }

    /// A mesh's shadow rays do not depend on where they start (`occluded_from` is
    /// `occluded`), so the rays of a tile are one packet for the acceleration structure.
    #[inline]
    fn occluded_packet(
        &self,
        _from: &[Option<&SurfaceHit>],
        rays: &[Ray],
        t_max: &[f32],
        occluded: &mut [bool],
        c: &mut Counters,
    ) {
        self.accel.occluded_packet(rays, t_max, occluded, c)
    }
}

/// The curved patches of `lagrange-surface`, traced as patches (not as their triangles).
pub struct PatchSurface<'a> {
    pub mesh: &'a TriMesh,
    pub accel: &'a PatchBvh,
    pub field: &'a LagrangeSurfaceField,
}

/// The patches' hits are on the curved surface already: their shadow rays start at the
/// hit, whatever `terminator` asks.
impl Surface for PatchSurface<'_> {
    #[inline]
    fn intersect(
        &self,
        ray: &Ray,
        t_max: f32,
        _terminator: bool,
        c: &mut Counters,
    ) -> Option<SurfaceHit> {
        self.intersect_skipping(ray, t_max, None, c)
    }

    #[inline]
    fn occluded(&self, ray: &Ray, t_max: f32, c: &mut Counters) -> bool {
        self.accel
            .occluded(&self.field.patches, ray, t_max, None, c)
    }

    /// The ray leaves the patch of `from`: that patch's test is skipped where it provably
    /// has no root ([`patch::curves_away`]), which spares most mirror rays the costliest
    /// patch test they would run.
    #[inline]
    fn intersect_from(
        &self,
        from: &SurfaceHit,
        ray: &Ray,
        t_max: f32,
        _terminator: bool,
        c: &mut Counters,
    ) -> Option<SurfaceHit> {
        self.intersect_skipping(ray, t_max, self.leaving(from, ray), c)
    }

    /// As [`Self::intersect_from`], for shadow rays.
    #[inline]
    fn occluded_from(&self, from: &SurfaceHit, ray: &Ray, t_max: f32, c: &mut Counters) -> bool {
        let skip = self.leaving(from, ray);
        self.accel
            .occluded(&self.field.patches, ray, t_max, skip, c)
    }
}

impl PatchSurface<'_> {
    /// The patch of `from` where `ray`, leaving it, provably meets it nowhere ahead.
    #[inline]
    fn leaving(&self, from: &SurfaceHit, ray: &Ray) -> Option<u32> {
        let net = self.field.patches.get(from.tri as usize)?;
        patch::curves_away(net, from.b, ray).then_some(from.tri)
    }

    /// [`Surface::intersect`], the patch `skip` not tested.
    #[inline]
    fn intersect_skipping(
        &self,
        ray: &Ray,
        t_max: f32,
        skip: Option<u32>,
        c: &mut Counters,
    ) -> Option<SurfaceHit> {
        let h = self
            .accel
            .intersect(&self.field.patches, ray, t_max, skip, c)?;
        let net = &self.field.patches[h.patch as usize];
        let sp = SurfacePoint {
            tri: h.patch,
            b: h.b,
            p: patch::eval(net, h.b),
        };
        let (ng, ns) = self.field.normals(self.mesh, &sp);
        Some(SurfaceHit {
            t: h.t,
            p: sp.p,
            p_error: patch::hit_error(net, h.b),
            ng: faced(ng, ray),
            ns,
            tri: h.patch,
            b: h.b,
            face: self.mesh.tri_face[h.patch as usize],
            material: self.mesh.material(h.patch),
            shadow_from: sp.p,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::tests::uniform;

    /// `mesh`'s triangles by their corners, and the BVH over them.
    fn corners_and_bvh(mesh: &TriMesh) -> (Vec<[Vec3; 3]>, crate::accel::bvh::Bvh) {
        let tris = mesh.all_corners();
        let bvh = crate::accel::bvh::Bvh::build(&tris);
        (tris, bvh)
    }

    /// Every field of `h` as bits: floats by `to_bits`, so that any two floats that
    /// differ (zeros' signs, NaNs' signs and payloads) differ here.
    #[cfg(target_arch = "x86_64")]
    fn bits(h: &SurfaceHit) -> Vec<u32> {
        let mut out = vec![h.t.to_bits(), h.tri, h.face, h.material];
        for v in [h.p, h.p_error, h.ng, h.ns, h.b, h.shadow_from] {
            out.extend(v.to_array().map(f32::to_bits));
        }
        out
    }

    /// What [`avx2_and_baseline_hits`] met: hits, and those on a triangle with a corner at
    /// the last vertex (the cold copy of the hit).
    #[cfg(target_arch = "x86_64")]
    #[derive(Debug, Default, PartialEq)]
    struct Met {
        hits: usize,
        last_vertex: usize,
    }

    /// Every hit of `rays` on `mesh` made by the AVX2 copy of the hit and by the baseline
    /// one, with and without terminator points: the same bits in every field.
    #[cfg(target_arch = "x86_64")]
    fn avx2_and_baseline_hits<F: ShadingField>(mesh: &TriMesh, field: &F, rays: &[Ray]) -> Met {
        let (_, bvh) = corners_and_bvh(mesh);
        let surface = MeshSurface {
            mesh,
            accel: &bvh,
            field,
        };
        let last = mesh.positions.len() as u32 - 1;
        let mut met = Met::default();
        for ray in rays {
            let Some(h) = bvh.intersect(ray, f32::INFINITY, &mut Counters::default()) else {
                continue;
            };
            met.hits += 1;
            met.last_vertex += usize::from(mesh.tris[h.tri as usize].contains(&last));
            for terminator in [false, true] {
                // The AVX2 slot starts as a hit no path makes and the baseline's as `None`,
                // so a slot either path leaves alone shows.
                let (mut baseline, mut avx2) = (None, Some(unwritten()));
                surface.surface_hit_baseline(h, ray, terminator, &mut baseline);
                // SAFETY: the caller checked that the CPU has AVX2.
                unsafe { surface.surface_hit_avx2(h, ray, terminator, &mut avx2) };
                assert_eq!(
                    bits(&avx2.expect("the AVX2 path puts a hit in its slot")),
                    bits(&baseline.expect("the baseline path puts a hit in its slot")),
                    "{} {ray:?}",
                    mesh.tris.len()
                );
            }
        }
        met
    }

    /// A hit of NaN and `u32::MAX` in every field, unlike any hit the paths write.
    fn unwritten() -> SurfaceHit {
        let nan = Vec3::splat(f32::NAN);
        SurfaceHit {
            t: f32::NAN,
            p: nan,
            p_error: nan,
            ng: nan,
            ns: nan,
            tri: u32::MAX,
            b: nan,
            face: u32::MAX,
            material: u32::MAX,
            shadow_from: nan,
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_hits_have_the_baseline_bits() {
        use crate::mesh::{primitives, PolyMesh};
        use crate::method::{MidEdgeRule, NormalWeight};
        use crate::smoothing::flat::FlatField;
        use crate::smoothing::lagrange_quadratic::LagrangeQuadraticField;
        use crate::smoothing::phong::PhongField;
        if !std::arch::is_x86_feature_detected!("avx2") {
            return;
        }
        // Rays from a sphere of radius 3 towards points in the unit box, so they meet the
        // meshes from every side, and every other ray from near the centre, so it meets
        // the sphere from inside (back-facing hits with real vertex normals); the sheet's
        // vertex normals all cancel.
        let mut next = uniform(0x510e_527f_ade6_82d1);
        let mut v = || Vec3::new(next(), next(), next());
        let rays: Vec<Ray> = (0..2_000)
            .map(|i| {
                let o = if i % 2 == 0 {
                    v().normalize_or(Vec3::X) * 3.0
                } else {
                    v() * 0.3
                };
                Ray {
                    o,
                    d: (v() - o).normalize(),
                }
            })
            .collect();
        let sheet = PolyMesh::from_faces(
            "sheet",
            vec![-Vec3::ONE, Vec3::X, Vec3::Z, Vec3::ONE],
            &[vec![0, 1, 2], vec![0, 2, 1], vec![1, 3, 2], vec![1, 2, 3]],
        );
        let mut total = Met::default();
        for poly in [
            primitives::uv_sphere(12, 8, Vec3::ONE),
            primitives::torus(9, 7),
            sheet,
        ] {
            let mesh = TriMesh::from_poly(&poly);
            let phong = PhongField::of(&poly, &mesh, NormalWeight::Mean);
            let lq = LagrangeQuadraticField::new(&poly, &mesh, MidEdgeRule::Pn);
            let met = [
                avx2_and_baseline_hits(&mesh, &FlatField, &rays),
                avx2_and_baseline_hits(&mesh, &phong, &rays),
                avx2_and_baseline_hits(&mesh, &lq, &rays),
            ];
            assert!(
                met.iter().all(|m| *m == met[0] && m.hits > 100),
                "{} {met:?}",
                poly.name
            );
            total.hits += met[0].hits;
            total.last_vertex += met[0].last_vertex;
        }
        // The cold copy of the hit was taken.
        assert!(total.last_vertex > 100, "{total:?}");
    }

    /// [`MeshSurface::make_hits`] over slots that all hold a stale hit: a slot whose ray
    /// found a triangle gets that hit (its distance, triangle and a unit shading normal),
    /// the others become `None`.
    #[test]
    fn hits_replace_every_slots_stale_value() {
        let mesh = TriMesh::from_poly(&crate::mesh::primitives::uv_sphere(12, 8, Vec3::ONE));
        let (_, bvh) = corners_and_bvh(&mesh);
        let field = crate::smoothing::flat::FlatField;
        let surface = MeshSurface {
            mesh: &mesh,
            accel: &bvh,
            field: &field,
        };
        let towards = |o: Vec3| Ray {
            o,
            d: -o.normalize(),
        };
        let rays = [
            towards(Vec3::new(0.0, 0.0, 3.0)),
            Ray {
                o: Vec3::new(0.0, 0.0, 3.0),
                d: Vec3::Z,
            },
            towards(Vec3::new(2.0, 1.0, -2.0)),
        ];
        let found: Vec<_> = rays
            .iter()
            .map(|r| bvh.intersect(r, f32::INFINITY, &mut Counters::default()))
            .collect();
        assert!(found[0].is_some() && found[1].is_none() && found[2].is_some());
        let mut slots = [Some(unwritten()); 3];
        surface.make_hits(&found, &rays, true, &mut slots);
        assert!(slots[1].is_none());
        for i in [0, 2] {
            let (got, want) = (slots[i].expect("a hit"), found[i].expect("a hit"));
            assert_eq!((got.t, got.tri), (want.t, want.tri));
            assert!((got.ns.length() - 1.0).abs() < 1e-6, "{got:?}");
            assert!(got.p.is_finite() && got.shadow_from.is_finite(), "{got:?}");
        }
    }

    /// [`barycentrics_a`] (one 16-byte load from `h.tri` and a shuffle, where `Hit`'s
    /// layout allows) gives `h.b`'s bits in its three lanes: for the hits of rays at every
    /// triangle of a sphere, the last triangle and those at the last vertex among them,
    /// and for hits whose barycentrics are zeros of either sign, a NaN with a payload, a
    /// subnormal and an infinity, whose bits a float conversion or a wrong lane would
    /// change.
    #[test]
    fn barycentrics_lanes_are_the_hits_barycentrics() {
        let mesh = TriMesh::from_poly(&crate::mesh::primitives::uv_sphere(12, 8, Vec3::ONE));
        let (tris, bvh) = corners_and_bvh(&mesh);
        let (last_tri, last_vertex) = (mesh.tris.len() as u32 - 1, mesh.positions.len() as u32 - 1);
        let bits = |v: Vec3| v.to_array().map(f32::to_bits);
        let mut hits: Vec<Hit> = Vec::new();
        // A ray at each triangle's centre along its normal, from outside, and one through
        // a point near a corner.
        for (t, c) in tris.iter().enumerate() {
            let n = mesh.face_normal(t as u32);
            for at in [
                (c[0] + c[1] + c[2]) / 3.0,
                c[0] * 0.9 + c[1] * 0.05 + c[2] * 0.05,
            ] {
                let ray = Ray {
                    o: at + n * 2.0,
                    d: -n,
                };
                hits.extend(bvh.intersect(&ray, f32::INFINITY, &mut Counters::default()));
            }
        }
        let (mut at_last_tri, mut at_last_vertex) = (0, 0);
        for h in &hits {
            assert_eq!(bits(barycentrics_a(h).into()), bits(h.b), "{h:?}");
            at_last_tri += usize::from(h.tri == last_tri);
            at_last_vertex += usize::from(mesh.tris[h.tri as usize].contains(&last_vertex));
        }
        assert!(hits.len() >= tris.len(), "{} hits", hits.len());
        assert!(
            at_last_tri > 0 && at_last_vertex > 0,
            "{at_last_tri} {at_last_vertex}"
        );
        let odd = [
            Vec3::new(-0.0, 0.0, -0.0),
            Vec3::new(
                f32::from_bits(0x7fc1_2345),
                f32::from_bits(0xffc0_0001),
                1.0,
            ),
            Vec3::new(
                f32::from_bits(1),
                f32::INFINITY,
                -f32::from_bits(0x007f_ffff),
            ),
        ];
        for (i, b) in odd.into_iter().enumerate() {
            let h = Hit {
                t: f32::from_bits(0x3f80_0001 + i as u32),
                tri: [0, last_tri, u32::MAX][i],
                b,
            };
            assert_eq!(bits(barycentrics_a(&h).into()), bits(b), "{h:?}");
        }
    }

    #[test]
    fn sees_back_is_the_negated_dot_products_decision() {
        // Random normals and directions, and ones whose dot product is exactly zero.
        let mut next = uniform(0xa54f_f53a_5f1d_36f1);
        let mut v = || Vec3::new(next(), next(), next());
        let mut cases: Vec<(Vec3, Vec3)> = (0..10_000).map(|_| (v(), v())).collect();
        cases.extend([
            (Vec3::X, Vec3::Y),
            (Vec3::new(1.0, 1.0, 0.0), Vec3::new(1.0, -1.0, 0.0)),
            (Vec3::new(-1.0, 1.0, 0.5), Vec3::new(1.0, 1.0, 0.0)),
            (Vec3::ZERO, Vec3::Z),
            (Vec3::new(f32::NAN, 0.0, 1.0), Vec3::Z),
        ]);
        for (ng, d) in cases {
            let ray = Ray { o: Vec3::ONE, d };
            assert_eq!(sees_back(ng.into(), &ray), ng.dot(-d) < 0.0, "{ng} {d}");
        }
    }
}
