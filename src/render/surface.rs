//! What the integrator traces: a surface that answers closest-hit and any-hit queries with
//! everything shading needs. A triangle mesh with a shading field is one; the analytic
//! surfaces of the accuracy experiments are another.

use glam::Vec3;

use crate::accel::offset::hit_point;
use crate::accel::packet::PACKET_RAYS;
use crate::accel::patch::{self, PatchBvh};
use crate::accel::{Counters, Hit, Intersect, Ray};
use crate::geometry::triangle_normal;
use crate::smoothing::lagrange_surface::LagrangeSurfaceField;
use crate::smoothing::{ShadingField, SurfacePoint, TriMesh};

/// A shading-ready hit.
#[derive(Debug, Clone, Copy)]
pub struct SurfaceHit {
    pub t: f32,
    /// The hit point and a bound on its rounding error per axis.
    pub p: Vec3,
    pub p_error: Vec3,
    /// Unit geometric normal, as wound (not yet faced to the viewer).
    pub ng: Vec3,
    /// Unit shading normal, as wound.
    pub ns: Vec3,
    /// Triangle index (or 0 for analytic surfaces) and barycentrics.
    pub tri: u32,
    pub b: Vec3,
    /// Polygon id for the face-id pass and masks.
    pub face: u32,
    pub material: u32,
}

/// A traceable, shadeable surface.
pub trait Surface: Sync {
    fn intersect(&self, ray: &Ray, t_max: f32, c: &mut Counters) -> Option<SurfaceHit>;
    fn occluded(&self, ray: &Ray, t_max: f32, c: &mut Counters) -> bool;
    /// [`Surface::intersect`] of a ray spawned at `from`, a hit on this surface (a mirror
    /// ray): the same answer, which a surface may find faster knowing where the ray starts.
    fn intersect_from(
        &self,
        from: &SurfaceHit,
        ray: &Ray,
        t_max: f32,
        c: &mut Counters,
    ) -> Option<SurfaceHit> {
        let _ = from;
        self.intersect(ray, t_max, c)
    }
    /// [`Surface::occluded`] of a ray spawned at `from`, a hit on this surface (a shadow
    /// ray), as [`Surface::intersect_from`].
    fn occluded_from(&self, from: &SurfaceHit, ray: &Ray, t_max: f32, c: &mut Counters) -> bool {
        let _ = from;
        self.occluded(ray, t_max, c)
    }
    /// Where shadow rays from `hit` start (before the offset off the surface);
    /// `back_facing` when the viewer sees the side opposite the winding.
    fn shadow_point(&self, hit: &SurfaceHit, back_facing: bool) -> Vec3;
    /// [`Surface::intersect`] of each of `rays` (at most [`PACKET_RAYS`], a tile of primary
    /// rays) into `hits`, with the same answers bit for bit; one by one unless the surface
    /// traces packets.
    fn intersect_packet(
        &self,
        rays: &[Ray],
        t_max: f32,
        hits: &mut [Option<SurfaceHit>],
        c: &mut Counters,
    ) {
        for (ray, hit) in rays.iter().zip(hits) {
            *hit = self.intersect(ray, t_max, c);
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
    /// The shading-ready form of the triangle hit `h`.
    #[inline]
    fn surface_hit(&self, h: Hit) -> SurfaceHit {
        let corners = self.mesh.corners(h.tri);
        let (p, p_error) = hit_point(&corners, h.b);
        let ng = triangle_normal(corners[0], corners[1], corners[2])
            .unwrap_or_else(|| self.mesh.face_normal(h.tri));
        let sp = SurfacePoint {
            tri: h.tri,
            b: h.b,
            p,
        };
        SurfaceHit {
            t: h.t,
            p,
            p_error,
            ng,
            ns: self.field.shading_normal(self.mesh, &sp),
            tri: h.tri,
            b: h.b,
            face: self.mesh.tri_face[h.tri as usize],
            material: self.mesh.material(h.tri),
        }
    }
}

impl<A: Intersect, F: ShadingField> Surface for MeshSurface<'_, A, F> {
    #[inline]
    fn intersect(&self, ray: &Ray, t_max: f32, c: &mut Counters) -> Option<SurfaceHit> {
        let h = self.accel.intersect(ray, t_max, c)?;
        Some(self.surface_hit(h))
    }

    #[inline]
    fn intersect_packet(
        &self,
        rays: &[Ray],
        t_max: f32,
        hits: &mut [Option<SurfaceHit>],
        c: &mut Counters,
    ) {
        let mut found = [None; PACKET_RAYS];
        let found = &mut found[..rays.len()];
        self.accel.intersect_packet(rays, t_max, found, c);
        for (hit, h) in hits.iter_mut().zip(found) {
            *hit = h.map(|h| self.surface_hit(h));
        }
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

    #[inline]
    fn shadow_point(&self, hit: &SurfaceHit, back_facing: bool) -> Vec3 {
        let sp = SurfacePoint {
            tri: hit.tri,
            b: hit.b,
            p: hit.p,
        };
        self.field.shadow_point(self.mesh, &sp, back_facing)
    }
}

/// The curved patches of `lagrange-surface`, traced as patches (not as their triangles).
pub struct PatchSurface<'a> {
    pub mesh: &'a TriMesh,
    pub accel: &'a PatchBvh,
    pub field: &'a LagrangeSurfaceField,
}

impl Surface for PatchSurface<'_> {
    #[inline]
    fn intersect(&self, ray: &Ray, t_max: f32, c: &mut Counters) -> Option<SurfaceHit> {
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

    /// The hit itself: it is on the curved surface already.
    #[inline]
    fn shadow_point(&self, hit: &SurfaceHit, _back_facing: bool) -> Vec3 {
        hit.p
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
            ng,
            ns,
            tri: h.patch,
            b: h.b,
            face: self.mesh.tri_face[h.patch as usize],
            material: self.mesh.material(h.patch),
        })
    }
}
