//! The analytic reference: the true surface a built-in primitive approximates, traced by
//! the same renderer with the same scene, and the errors of a method against it.

use glam::{DVec3, Vec3};

use super::surface_error::{self, SurfaceError};
use crate::accel::{Counters, Ray};
use crate::error::{Error, Result};
use crate::flow::Session;
use crate::measure::metrics;
use crate::mesh::{Analytic, PolyMesh};
use crate::render::surface::{faced, SurfaceHit};
use crate::render::{self, Frame, Pass, RenderOptions, Scene, SceneFile, Surface};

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
    /// The hit is on the true surface: its shadow rays start there, whatever `terminator`
    /// asks.
    fn intersect(
        &self,
        ray: &Ray,
        t_max: f32,
        _terminator: bool,
        c: &mut Counters,
    ) -> Option<SurfaceHit> {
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
            ng: faced(n, ray),
            ns: n,
            tri: 0,
            b: Vec3::ZERO,
            face: 0,
            material: 0,
            shadow_from: p,
        })
    }

    fn occluded(&self, ray: &Ray, t_max: f32, c: &mut Counters) -> bool {
        c.triangle_tests += 1;
        self.hit(ray, t_max).is_some()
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

/// Surface samples of the camera-independent normal error.
pub const SURFACE_SAMPLES: usize = 20_000;

/// The errors of a method against the true surface: the three errors measured apart (see
/// [`surface_error`]) and the image error over the pixels both masks share.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Accuracy {
    pub pixels: SurfaceError,
    /// Mean closest-point normal error over area-uniform surface samples, degrees.
    pub normal_surface_deg: f64,
    /// RMSE and PSNR of display values over the pixels where both the mesh and the true
    /// surface are hit (`shared_px` of them): silhouette shifts are the silhouette error's.
    pub rmse: Option<f64>,
    pub psnr_db: Option<f64>,
    pub shared_px: usize,
}

/// Measure `session`'s errors against `reference`, the true surface `analytic` rendered
/// with the same resolved `scene`: one G-buffer pass of the session (one ray per pixel,
/// whatever the shaded image's samples) gives the shaded image, normals and depth.
pub fn compare(
    session: &Session,
    scene: &Scene,
    reference: &Reference,
    analytic: &Analytic,
) -> Result<Accuracy> {
    let (g, _) = session.gbuffer(scene, None, None)?;
    let rays = scene.camera.rays(scene.width, scene.height);
    let shaded = g.frame(Pass::Shaded);
    let pixels = surface_error::pixel_errors(
        &rays,
        &g.frame(Pass::Normal),
        &g.frame(Pass::Depth),
        &reference.normals,
        analytic,
        surface_error::bounding_radius(analytic),
    );
    let shared = metrics::rmse_shared(&shaded, &reference.shaded);
    Ok(Accuracy {
        pixels,
        normal_surface_deg: surface_error::surface_normal_error(
            session.prepared(),
            analytic,
            SURFACE_SAMPLES,
        ),
        rmse: shared.map(|s| s.0),
        psnr_db: shared.map(|s| metrics::psnr(s.0)),
        shared_px: shared.map_or(0, |s| s.1),
    })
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
            compare(&session, &resolved, &r, &m.analytic.unwrap()).unwrap()
        };
        let (flat, phong) = (err("flat"), err("phong"));
        let (fa, pa) = (flat.pixels.normal.unwrap(), phong.pixels.normal.unwrap());
        assert!(fa.mean_deg > 2.0 && fa.mean_deg < 15.0, "{fa:?}");
        assert!(pa.mean_deg < fa.mean_deg / 2.0, "{pa:?} vs {fa:?}");
        assert!(flat.rmse.unwrap() > phong.rmse.unwrap() && phong.rmse.unwrap() > 0.0);
        assert!(fa.pixels > 200 && fa.p95_deg >= fa.mean_deg && fa.max_deg >= fa.p95_deg);
        // The shared pixels are at most the mesh's hits, and the surface samples agree.
        assert!(flat.shared_px > 200 && flat.shared_px <= fa.pixels);
        assert!(flat.normal_surface_deg > 2.0 * phong.normal_surface_deg);
    }

    #[test]
    fn meshes_without_a_surface_are_refused() {
        let m = mesh::load("builtin:cube").unwrap();
        assert!(reference(&m, &SceneFile::default(), (8, 8), 1).is_err());
    }
}
