//! The analytic reference: the true surface a built-in primitive approximates, traced by
//! the same renderer with the same scene, and the errors of a method against it.

use glam::{DVec3, Vec3};

use crate::accel::{Counters, Ray};
use crate::error::{Error, Result};
use crate::measure::metrics::{self, AngularError};
use crate::mesh::{Analytic, PolyMesh};
use crate::render::surface::SurfaceHit;
use crate::render::{self, Frame, Pass, RenderOptions, SceneFile, Surface};

/// An analytic surface as something the renderer traces: the exact hit (in f64) and the
/// true normal as both geometric and shading normal.
#[derive(Debug, Clone, Copy)]
pub struct AnalyticSurface {
    pub analytic: Analytic,
}

impl AnalyticSurface {
    fn hit(&self, ray: &Ray, t_max: f32) -> Option<(f64, DVec3)> {
        let (t, n) = self
            .analytic
            .intersect(ray.o.as_dvec3(), ray.d.as_dvec3(), 0.0)?;
        (t < t_max as f64 && t.is_finite()).then_some((t, n))
    }
}

impl Surface for AnalyticSurface {
    fn intersect(&self, ray: &Ray, t_max: f32, c: &mut Counters) -> Option<SurfaceHit> {
        c.triangle_tests += 1;
        let (t, n) = self.hit(ray, t_max)?;
        let p64 = ray.o.as_dvec3() + ray.d.as_dvec3() * t;
        let p = p64.as_vec3();
        // The f32 point is the f64 one rounded: half an ulp per axis, doubled for margin.
        let p_error = p.abs() * f32::EPSILON + Vec3::splat(f32::MIN_POSITIVE);
        let n = n.as_vec3();
        Some(SurfaceHit {
            t: t as f32,
            p,
            p_error,
            ng: n,
            ns: n,
            tri: 0,
            b: Vec3::ZERO,
            face: 0,
            material: 0,
        })
    }

    fn occluded(&self, ray: &Ray, t_max: f32, c: &mut Counters) -> bool {
        c.triangle_tests += 1;
        self.hit(ray, t_max).is_some()
    }

    fn shadow_point(&self, hit: &SurfaceHit, _back_facing: bool) -> Vec3 {
        hit.p
    }
}

/// The analytic renders of one mesh's scene: the shaded image and the true normals.
#[derive(Debug, Clone)]
pub struct Reference {
    pub shaded: Frame,
    pub normals: Frame,
    /// The smoothness number of the true surface's image.
    pub smoothness: Option<f64>,
}

/// Render the analytic surface `mesh` approximates with the scene every method of the mesh
/// sees (resolved against the mesh, as [`crate::flow::run`] does).
pub fn reference(
    mesh: &PolyMesh,
    scene: &SceneFile,
    size: (u32, u32),
    threads: usize,
) -> Result<Reference> {
    let analytic = mesh.analytic.ok_or_else(|| {
        Error::new(format!(
            "{}: has no analytic surface to compare with",
            mesh.name
        ))
    })?;
    let mut scene = scene.resolve(&mesh.view_bounds(), mesh.origin, &mesh.materials)?;
    (scene.width, scene.height) = size;
    let surface = AnalyticSurface { analytic };
    let go = |pass| {
        let opts = RenderOptions {
            threads,
            pass,
            ..Default::default()
        };
        render::render(&surface, &scene, &opts).map(|(f, _)| f)
    };
    let shaded = go(Pass::Shaded)?;
    let normals = go(Pass::Normal)?;
    Ok(Reference {
        smoothness: metrics::smoothness(&shaded),
        shaded,
        normals,
    })
}

/// The errors of a method's frames against the reference.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Accuracy {
    pub angle: Option<AngularError>,
    pub rmse: Option<f64>,
    pub psnr_db: Option<f64>,
}

/// Compare a method's shaded frame and normal frame with the reference.
pub fn compare(shaded: &Frame, normals: &Frame, r: &Reference) -> Accuracy {
    let rmse = metrics::rmse(shaded, &r.shaded);
    Accuracy {
        angle: metrics::angular_error(normals, &r.normals),
        psnr_db: rmse.map(metrics::psnr),
        rmse,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh;

    #[test]
    fn the_reference_is_the_true_sphere_and_ranks_flat_below_phong() {
        let m = mesh::load("builtin:icosphere:2").unwrap();
        let scene = SceneFile::default();
        let r = reference(&m, &scene, (32, 32), 1).unwrap();
        let hits = r.normals.face.iter().filter(|&&f| f == 0).count();
        assert!(hits > 200, "{hits}");
        // The true normal of the unit sphere at the origin: unit length, and the hit point.
        let rays = {
            let mut s = scene
                .resolve(&m.view_bounds(), m.origin, &m.materials)
                .unwrap();
            (s.width, s.height) = (32, 32);
            s.camera.rays(32, 32)
        };
        let ray = rays.ray(16.5, 16.5);
        let (t, _) = m
            .analytic
            .unwrap()
            .intersect(ray.o.as_dvec3(), ray.d.as_dvec3(), 0.0)
            .unwrap();
        let p = (ray.o.as_dvec3() + ray.d.as_dvec3() * t).as_vec3();
        let n = r.normals.rgb[16 * 32 + 16];
        assert!(
            (n.length() - 1.0).abs() < 1e-5 && (n - p).length() < 1e-4,
            "{n} {p}"
        );
        // A method's error against it: flat facets are off by degrees, phong by less.
        let err = |method: &str| {
            let session = crate::flow::Session::new(
                &m,
                method.parse().unwrap(),
                crate::flow::AccelKind::Bvh,
                1,
            )
            .unwrap();
            let resolved = session.scene(&scene, Some((32, 32))).unwrap();
            let (g, _) = session.gbuffer(&resolved, None, None).unwrap();
            compare(&g.frame(Pass::Shaded), &g.frame(Pass::Normal), &r)
        };
        let (flat, phong) = (err("flat"), err("phong"));
        let (fa, pa) = (flat.angle.unwrap(), phong.angle.unwrap());
        assert!(fa.mean_deg > 2.0 && fa.mean_deg < 15.0, "{fa:?}");
        assert!(pa.mean_deg < fa.mean_deg / 2.0, "{pa:?} vs {fa:?}");
        assert!(flat.rmse.unwrap() > phong.rmse.unwrap() && phong.rmse.unwrap() > 0.0);
        assert!(fa.pixels > 200 && fa.p95_deg >= fa.mean_deg && fa.max_deg >= fa.p95_deg);
    }

    #[test]
    fn meshes_without_a_surface_are_refused() {
        let m = mesh::load("builtin:cube").unwrap();
        assert!(reference(&m, &SceneFile::default(), (8, 8), 1).is_err());
    }
}
