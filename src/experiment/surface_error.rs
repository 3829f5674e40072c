//! The three errors of a method against the true surface, measured apart.
//!
//! Comparing a method's shading normal with the analytic normal at the analytic ray's own
//! hit mixes three errors: where the mesh and the true surface are hit at different places
//! along a ray, the two normals belong to different points (grazing rays on a coarse torus
//! pass the inscribed tube and meet the far side), and the pixel set differs per method.
//! So each is measured on its own:
//!
//! - *normal error*: at every pixel where the mesh is hit, the angle between the method's
//!   shading normal at the mesh hit point and the true normal at the **closest point of
//!   the true surface to that hit point** (as `tests/normal_accuracy.rs` samples it);
//! - *position error*: the distance from the mesh hit point to the true surface, in units of
//!   the true surface's bounding radius;
//! - *silhouette error*: the pixels where exactly one of the mesh and the true surface is
//!   hit (the symmetric difference of the two object masks), as a percentage of the true
//!   surface's pixels.
//!
//! Beside them, [`surface_normal_error`] samples the mesh uniformly by area, independent of
//! any camera.

use glam::Vec3;

use crate::accel::bench::SplitMix64;
use crate::measure::metrics::{self, angle_deg, AngularError};
use crate::mesh::Analytic;
use crate::render::camera::RayGen;
use crate::render::Frame;
use crate::smoothing::{Field, FieldVisitor, Prepared, ShadingField, SurfacePoint};

/// The radius of the smallest sphere about the surface's centre that holds it: the unit
/// of the position error, so errors of different sizes of one shape compare.
pub fn bounding_radius(a: &Analytic) -> f64 {
    match *a {
        Analytic::Sphere { radius, .. } => radius,
        Analytic::Torus { major, minor, .. } => major + minor,
        Analytic::Ellipsoid { radii, .. } => radii.max_element(),
    }
}

/// The pixel errors of one method's frames (see the module comment).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceError {
    /// Closest-point normal error over the pixels where the mesh is hit; `None` when it is
    /// hit nowhere.
    pub normal: Option<AngularError>,
    /// Mean distance of the mesh hit points from the true surface / bounding radius.
    pub position_mean: Option<f64>,
    /// Largest such distance.
    pub position_max: Option<f64>,
    /// Pixels where exactly one of the mesh and the true surface is hit.
    pub silhouette_px: u64,
    /// `silhouette_px` as a percentage of the true surface's pixels; `None` when the true
    /// surface covers no pixel.
    pub silhouette_pct: Option<f64>,
}

/// The errors of a method whose primary rays came from `rays`, whose shading-normal pass is
/// `normals` and depth pass is `depth` (distance along the unit primary ray through the
/// pixel centre), against the true surface `analytic` whose own render (any pass) is
/// `reference`. `radius` scales the position error (the true surface's bounding radius).
///
/// All frames must have one size; `None` fields mean no pixel qualified. Ground and
/// background pixels are not object pixels.
pub fn pixel_errors(
    rays: &RayGen,
    normals: &Frame,
    depth: &Frame,
    reference: &Frame,
    analytic: &Analytic,
    radius: f64,
) -> SurfaceError {
    assert!(
        normals.width == depth.width
            && normals.height == depth.height
            && normals.width == reference.width
            && normals.height == reference.height,
        "pixel_errors: frames of different sizes"
    );
    let w = normals.width;
    let mut angles = Vec::new();
    let (mut pos_sum, mut pos_max) = (0.0f64, 0.0f64);
    let (mut silhouette_px, mut truth_px) = (0u64, 0u64);
    for (i, (&face, &truth_face)) in normals.face.iter().zip(&reference.face).enumerate() {
        let hit = metrics::is_object(face);
        let truth = metrics::is_object(truth_face);
        truth_px += truth as u64;
        silhouette_px += (hit != truth) as u64;
        if !hit {
            continue;
        }
        let (angle, distance) = hit_error(rays, w, i, normals.rgb[i], depth.rgb[i].x, analytic);
        angles.push(angle);
        let d = distance / radius;
        pos_sum += d;
        pos_max = pos_max.max(d);
    }
    let hits = angles.len();
    SurfaceError {
        normal: AngularError::from_angles(angles),
        position_mean: (hits > 0).then(|| pos_sum / hits as f64),
        position_max: (hits > 0).then_some(pos_max),
        silhouette_px,
        silhouette_pct: (truth_px > 0).then(|| 100.0 * silhouette_px as f64 / truth_px as f64),
    }
}

/// The normal error (degrees) and position error (distance) of the mesh hit seen by pixel
/// `i` of an image `width` wide, whose primary ray came from `rays`, with shading normal
/// `normal` at distance `depth` along that ray: against the true surface's normal at, and
/// the distance to, the closest point of `analytic` to the hit (see the module comment).
pub fn hit_error(
    rays: &RayGen,
    width: u32,
    i: usize,
    normal: Vec3,
    depth: f32,
    analytic: &Analytic,
) -> (f64, f64) {
    let (x, y) = (
        (i as u32 % width) as f32 + 0.5,
        (i as u32 / width) as f32 + 0.5,
    );
    let ray = rays.ray(x, y);
    let p = ray.o.as_dvec3() + ray.d.as_dvec3() * depth as f64;
    let (q, n_true) = analytic.closest_point(p);
    (angle_deg(normal.as_dvec3(), n_true), (p - q).length())
}

/// The mean angle in degrees between `prepared`'s shading normal and the true normal at
/// the closest point of `analytic`, over `samples` points uniform by area on the traced
/// triangles (fixed seed): the normal error of the method without a camera. For curved
/// patches (`lagrange-surface`) the closest point is that of the patch's point at the
/// sample's barycentrics, where the patch normal belongs.
pub fn surface_normal_error(prepared: &Prepared, analytic: &Analytic, samples: usize) -> f64 {
    let mesh = &prepared.mesh;
    let mut cdf = Vec::with_capacity(mesh.tris.len());
    let mut total = 0.0f64;
    for t in 0..mesh.tris.len() as u32 {
        let [a, b, c] = mesh.corners(t);
        total += 0.5 * (b - a).cross(c - a).length() as f64;
        cdf.push(total);
    }
    if total == 0.0 || samples == 0 {
        return 0.0;
    }
    let mut rng = SplitMix64(0x5eed_1a9e);
    let mut uniform = move || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    let points: Vec<SurfacePoint> = (0..samples)
        .map(|_| {
            let x = uniform() * total;
            let tri = cdf.partition_point(|&c| c < x).min(cdf.len() - 1) as u32;
            // The square-root map: uniform barycentrics over the triangle.
            let s = uniform().sqrt();
            let (u, v) = (1.0 - s, s * (1.0 - uniform()));
            let b = Vec3::new(u as f32, v as f32, (1.0 - u - v) as f32);
            let [p0, p1, p2] = mesh.corners(tri);
            SurfacePoint {
                tri,
                b,
                p: p0 * b.x + p1 * b.y + p2 * b.z,
            }
        })
        .collect();
    // Where each sample lies on the traced surface: the patch point for curved patches.
    let on_surface: Vec<Vec3> = points
        .iter()
        .map(|h| match &prepared.field {
            Field::LagrangeSurface(f) => f.point(h.tri, h.b),
            _ => h.p,
        })
        .collect();
    struct Mean<'a> {
        prepared: &'a Prepared,
        analytic: &'a Analytic,
        points: &'a [SurfacePoint],
        on_surface: &'a [Vec3],
    }
    impl FieldVisitor for Mean<'_> {
        type Output = f64;
        fn visit<F: ShadingField>(self, f: &F) -> f64 {
            let sum: f64 = self
                .points
                .iter()
                .zip(self.on_surface)
                .map(|(h, p)| {
                    let n = f.shading_normal(&self.prepared.mesh, h).as_dvec3();
                    let (_, truth) = self.analytic.closest_point(p.as_dvec3());
                    angle_deg(n, truth)
                })
                .sum();
            sum / self.points.len() as f64
        }
    }
    prepared.field.visit(Mean {
        prepared,
        analytic,
        points: &points,
        on_surface: &on_surface,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flow::{self, RunConfig};
    use crate::mesh::{self, PolyMesh};
    use crate::render::{Pass, SceneFile};

    const SIZE: u32 = 64;

    /// A scene that views the mesh from the side, so rays graze the silhouette.
    const SIDE_VIEW: &str = "[camera]\neye = [0.0, 0.0, 3.2]\ntarget = [0.0, 0.0, 0.0]\n\
                             fov = 45\n[effects]\nshadows = false\n";

    fn frames(mesh: &PolyMesh, method: &str, pass: Pass) -> Frame {
        let cfg = RunConfig {
            method: Some(method.parse().unwrap()),
            scene: SceneFile::parse(SIDE_VIEW).unwrap(),
            size: Some((SIZE, SIZE)),
            threads: 1,
            pass,
            ..Default::default()
        };
        flow::run(mesh, &cfg, None, None).unwrap().frame
    }

    /// The analytic reference of `mesh` under [`SIDE_VIEW`] and that scene resolved.
    fn side_view(
        mesh: &PolyMesh,
    ) -> (crate::experiment::accuracy::Reference, crate::render::Scene) {
        let file = SceneFile::parse(SIDE_VIEW).unwrap();
        let reference =
            crate::experiment::accuracy::reference(mesh, &file, (SIZE, SIZE), 1).unwrap();
        let scene = file
            .resolve(&mesh.view_bounds(), mesh.origin, &mesh.materials)
            .unwrap();
        (reference, scene)
    }

    fn errors(source: &str, method: &str) -> SurfaceError {
        let mesh = mesh::load(source).unwrap();
        let analytic = mesh.analytic.unwrap();
        let (reference, scene) = side_view(&mesh);
        let rays = scene.camera.rays(SIZE, SIZE);
        let normals = frames(&mesh, method, Pass::Normal);
        let depth = frames(&mesh, method, Pass::Depth);
        pixel_errors(&rays, &normals, &depth, &reference.normals, &analytic, 1.0)
    }

    #[test]
    fn exact_radial_normals_have_no_normal_error_but_the_coarse_outline_has_silhouette_error() {
        // The mean face normals at an icosphere's vertices are radial, and on a sphere
        // about the origin normalize(sum b_i n_i) = normalize(sum b_i v_i) is the radial
        // direction of the flat hit point: phong's normal is the closest point's normal, so
        // its error is ~0 at every pixel, grazing ones included. The old rule (the true
        // normal at the analytic ray's own hit) reported degrees at the silhouette.
        let e = errors("builtin:icosphere:1", "phong");
        let n = e.normal.unwrap();
        assert!(n.max_deg < 1e-3, "{n:?}");
        assert!(e.silhouette_px > 0, "{e:?}");
        assert!(e.silhouette_pct.unwrap() > 0.5, "{e:?}");
        assert!(e.position_max.unwrap() > 0.0);
        assert!(e.position_max.unwrap() < 0.25, "{e:?}");
    }

    #[test]
    fn the_closest_point_rule_has_no_far_side_artefact_on_a_coarse_torus() {
        let e = errors("builtin:torus:12x6", "phong");
        assert!(e.normal.unwrap().max_deg < 30.0, "{e:?}");
    }

    #[test]
    fn a_fine_mesh_has_almost_no_silhouette_error() {
        // At 64x64 a 128x64 uv-sphere is its own sphere to the pixel, but for the odd pixel
        // whose centre lies within the chord sag of the outline.
        let e = errors("builtin:uv-sphere:128x64", "phong");
        assert!(e.silhouette_pct.unwrap() < 1.0, "{e:?}");
        let coarse = errors("builtin:uv-sphere:8x4", "phong");
        assert!(coarse.silhouette_pct.unwrap() > 5.0 * e.silhouette_pct.unwrap() + 1.0);
    }

    #[test]
    fn identical_masks_have_zero_silhouette_error() {
        let mesh = mesh::load("builtin:icosphere:2").unwrap();
        let (r, scene) = side_view(&mesh);
        let rays = scene.camera.rays(SIZE, SIZE);
        // The true surface judged against itself: its depth pass gives its own hit points.
        let depth = {
            let surface = crate::experiment::accuracy::AnalyticSurface {
                analytic: mesh.analytic.unwrap(),
            };
            let mut s = scene.clone();
            (s.width, s.height) = (SIZE, SIZE);
            let opts = crate::render::RenderOptions {
                threads: 1,
                pass: Pass::Depth,
                ..Default::default()
            };
            crate::render::render(&surface, &s, &opts).unwrap().0
        };
        let e = pixel_errors(
            &rays,
            &r.normals,
            &depth,
            &r.normals,
            &mesh.analytic.unwrap(),
            1.0,
        );
        assert_eq!(e.silhouette_px, 0);
        assert_eq!(e.silhouette_pct, Some(0.0));
        assert!(e.normal.unwrap().max_deg < 1e-3, "{e:?}");
        assert!(e.position_max.unwrap() < 1e-5, "{e:?}");
    }

    #[test]
    fn surface_error_ranks_flat_above_phong() {
        let mesh = mesh::load("builtin:icosphere:1").unwrap();
        let analytic = mesh.analytic.unwrap();
        let flat = crate::smoothing::prepare(&mesh, "flat".parse().unwrap()).unwrap();
        let phong = crate::smoothing::prepare(&mesh, "phong".parse().unwrap()).unwrap();
        let (ef, ep) = (
            surface_normal_error(&flat, &analytic, 4000),
            surface_normal_error(&phong, &analytic, 4000),
        );
        // An icosphere:1 face spans about 32 degrees: flat's mean error is near a quarter of it.
        assert!(ef > 5.0 && ef < 15.0, "{ef}");
        assert!(ep < 0.5 * ef, "{ep} vs {ef}");
    }
}
