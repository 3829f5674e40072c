//! Rendering: camera, scene, the Whitted integrator, tiles in parallel, statistics.
//!
//! Knows nothing of terminals or CSV. The effect set is fixed from the scene before the
//! first ray and selects a monomorphic tile loop.

pub mod camera;
pub mod image_io;
pub mod integrator;
pub mod sampling;
pub mod scene;
pub mod surface;

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::time::Instant;

use glam::Vec3;
use rayon::prelude::*;

use integrator::{Integrator, RayCounts};
pub use integrator::{GROUND_FACE, NO_FACE};
pub use sampling::Spp;
pub use scene::{Scene, SceneFile};
pub use surface::{MeshSurface, Surface};

use crate::error::{Error, Result};

/// Tile edge in pixels: small enough to balance two to many threads, large enough that
/// the per-tile overhead (cancellation check, progress) vanishes.
pub const TILE: u32 = 16;

/// A rendered image: linear RGB, and the polygon seen at each pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    /// Linear RGB per pixel, row-major, top row first.
    pub rgb: Vec<Vec3>,
    /// Polygon id per pixel; [`NO_FACE`] for background, [`GROUND_FACE`] for the ground.
    pub face: Vec<u32>,
}

impl Frame {
    /// A frame of background.
    pub fn new(width: u32, height: u32, fill: Vec3) -> Frame {
        let n = (width * height) as usize;
        Frame {
            width,
            height,
            rgb: vec![fill; n],
            face: vec![NO_FACE; n],
        }
    }
}

/// What a render pass writes per pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Pass {
    /// The shaded image.
    #[default]
    Shaded,
    /// The shading normal (faced to the viewer), raw.
    Normal,
    /// The geometric normal (faced to the viewer), raw.
    GeometricNormal,
    /// Distance along the primary ray.
    Depth,
    /// The polygon id.
    FaceId,
}

impl std::str::FromStr for Pass {
    type Err = Error;
    fn from_str(s: &str) -> Result<Pass> {
        Ok(match s {
            "shaded" => Pass::Shaded,
            "normal" => Pass::Normal,
            "geometric-normal" => Pass::GeometricNormal,
            "depth" => Pass::Depth,
            "face-id" => Pass::FaceId,
            _ => {
                return Err(Error::new(format!(
                    "unknown pass '{s}' (expected normal, geometric-normal, depth or face-id)"
                )))
            }
        })
    }
}

/// Counts and timings of one render.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RenderStats {
    pub rays_primary: u64,
    pub rays_shadow: u64,
    pub rays_reflection: u64,
    pub triangle_tests: u64,
    pub box_tests: u64,
    /// Samples whose value was NaN or infinite, taken as black instead.
    pub nonfinite_samples: u64,
    pub render_ms: f64,
    pub threads: usize,
    /// Samples per pixel traced (one for every pass but the shaded one).
    pub spp: u32,
    /// True when the render stopped early on request.
    pub cancelled: bool,
}

/// Progress of a render, reported after each tile.
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    pub tiles_done: usize,
    pub tiles_total: usize,
    pub rays: u64,
}

/// Options of one render besides the scene.
pub struct RenderOptions<'a> {
    /// Worker threads; 0 means all cores.
    pub threads: usize,
    pub pass: Pass,
    /// Samples per pixel of the shaded pass (anti-aliasing). The other passes write raw
    /// values that do not average (ids, depths, the normals accuracy is measured on), so
    /// they always trace one ray through each pixel centre.
    pub spp: Spp,
    /// Called after every tile, from the worker that finished it.
    pub progress: Option<&'a (dyn Fn(Progress) + Sync)>,
    /// Checked before every tile; set it to stop the render early.
    pub cancel: Option<&'a AtomicBool>,
}

impl Default for RenderOptions<'_> {
    fn default() -> Self {
        RenderOptions {
            threads: 0,
            pass: Pass::Shaded,
            spp: Spp::ONE,
            progress: None,
            cancel: None,
        }
    }
}

/// Render `scene` over `surface`.
pub fn render<S: Surface>(
    surface: &S,
    scene: &Scene,
    opts: &RenderOptions,
) -> Result<(Frame, RenderStats)> {
    let fx = scene.effects();
    let integrator = Integrator {
        surface,
        scene,
        shadow_terminator: fx.shadow_terminator,
    };
    macro_rules! tiles {
        ($sh:literal, $sp:literal, $rf:literal) => {
            run_tiles(scene, opts, opts.spp, |ray, n| {
                integrator.trace::<$sh, $sp, $rf>(ray, 0, n)
            })
        };
    }
    match opts.pass {
        Pass::Shaded => match (fx.shadows, fx.specular, fx.reflections) {
            (false, false, false) => tiles!(false, false, false),
            (false, false, true) => tiles!(false, false, true),
            (false, true, false) => tiles!(false, true, false),
            (false, true, true) => tiles!(false, true, true),
            (true, false, false) => tiles!(true, false, false),
            (true, false, true) => tiles!(true, false, true),
            (true, true, false) => tiles!(true, true, false),
            (true, true, true) => tiles!(true, true, true),
        },
        pass => run_tiles(scene, opts, Spp::ONE, |ray, n| {
            let Some((h, _)) = integrator.closest(ray, n) else {
                return (Vec3::ZERO, NO_FACE);
            };
            let v = -ray.d;
            let ng = if h.ng.dot(v) < 0.0 { -h.ng } else { h.ng };
            let value = match pass {
                Pass::Normal => {
                    if h.ns.dot(ng) < 0.0 {
                        -h.ns
                    } else {
                        h.ns
                    }
                }
                Pass::GeometricNormal => ng,
                Pass::Depth => Vec3::splat(h.t),
                _ => Vec3::splat(h.face as f32),
            };
            (value, h.face)
        }),
    }
}

/// Run `shade` for `spp` samples of every pixel (its centre at one), tile by tile in
/// parallel. A pixel is the mean of its samples, each NaN or infinite one counted and
/// taken as black; its polygon is the one seen by the sample nearest its centre.
fn run_tiles<F>(
    scene: &Scene,
    opts: &RenderOptions,
    spp: Spp,
    shade: F,
) -> Result<(Frame, RenderStats)>
where
    F: Fn(&crate::accel::Ray, &mut RayCounts) -> (Vec3, u32) + Sync,
{
    let (w, h) = (scene.width, scene.height);
    let rays = scene.camera.rays(w, h);
    let sample = |x: f32, y: f32, n: &mut RayCounts, nonfinite: &mut u64| {
        n.primary += 1;
        let (c, id) = shade(&rays.ray(x, y), n);
        if c.is_finite() {
            (c, id)
        } else {
            *nonfinite += 1;
            (Vec3::ZERO, id)
        }
    };
    let pixel = |x: u32, y: u32, n: &mut RayCounts, nonfinite: &mut u64| {
        if spp == Spp::ONE {
            return sample(x as f32 + 0.5, y as f32 + 0.5, n, nonfinite);
        }
        let (mut sum, mut id, mut nearest) = (Vec3::ZERO, NO_FACE, f32::INFINITY);
        for (dx, dy) in sampling::pixel_offsets(spp, y as u64 * w as u64 + x as u64) {
            let (c, face) = sample(x as f32 + dx, y as f32 + dy, n, nonfinite);
            sum += c;
            let d = (dx - 0.5).powi(2) + (dy - 0.5).powi(2);
            if d < nearest {
                (id, nearest) = (face, d);
            }
        }
        (sum / spp.get() as f32, id)
    };
    let tiles_x = w.div_ceil(TILE);
    let tiles_total = (tiles_x * h.div_ceil(TILE)) as usize;
    let done = AtomicUsize::new(0);
    let rays_so_far = AtomicU64::new(0);
    let cancelled = AtomicBool::new(false);
    // Pixels are written straight into the frame, a band of TILE rows per task, so the
    // image is held once: the memory tables then measure the methods, not a copy of it.
    let mut frame = Frame::new(w, h, scene.background);
    let band = (w * TILE) as usize;
    let start = Instant::now();
    let work = |frame: &mut Frame| {
        frame
            .rgb
            .par_chunks_mut(band)
            .zip(frame.face.par_chunks_mut(band))
            .enumerate()
            .map(|(ty, (rgb, face))| {
                let mut n = RayCounts::default();
                let mut nonfinite = 0u64;
                let y0 = ty as u32 * TILE;
                for x0 in (0..tiles_x).map(|tx| tx * TILE) {
                    if opts.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
                        cancelled.store(true, Ordering::Relaxed);
                        break;
                    }
                    let before = n.primary + n.shadow + n.reflection;
                    let x1 = (x0 + TILE).min(w);
                    for y in y0..(y0 + TILE).min(h) {
                        for x in x0..x1 {
                            let (c, id) = pixel(x, y, &mut n, &mut nonfinite);
                            let i = ((y - y0) * w + x) as usize;
                            rgb[i] = c;
                            face[i] = id;
                        }
                    }
                    if let Some(p) = opts.progress {
                        let traced = n.primary + n.shadow + n.reflection - before;
                        p(Progress {
                            tiles_done: done.fetch_add(1, Ordering::Relaxed) + 1,
                            tiles_total,
                            rays: rays_so_far.fetch_add(traced, Ordering::Relaxed) + traced,
                        });
                    }
                }
                (n, nonfinite)
            })
            .collect::<Vec<_>>()
    };
    let threads = if opts.threads == 0 {
        rayon::current_num_threads()
    } else {
        opts.threads
    };
    let results = if opts.threads == 0 || opts.threads == rayon::current_num_threads() {
        work(&mut frame)
    } else {
        rayon::ThreadPoolBuilder::new()
            .num_threads(opts.threads)
            .build()
            .map_err(|e| Error::new(format!("cannot start {} threads: {e}", opts.threads)))?
            .install(|| work(&mut frame))
    };
    let mut stats = RenderStats {
        threads,
        spp: spp.get(),
        ..Default::default()
    };
    for (n, nonfinite) in results {
        stats.rays_primary += n.primary;
        stats.rays_shadow += n.shadow;
        stats.rays_reflection += n.reflection;
        stats.triangle_tests += n.accel.triangle_tests;
        stats.box_tests += n.accel.box_tests;
        stats.nonfinite_samples += nonfinite;
    }
    stats.render_ms = start.elapsed().as_secs_f64() * 1e3;
    stats.cancelled = cancelled.load(Ordering::Relaxed);
    Ok((frame, stats))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::accel::Bvh;
    use crate::method::Method;
    use crate::smoothing::phong::PhongField;
    use crate::smoothing::{self, Field};

    /// Run `f` with an icosphere shaded with phong and the default scene at `size x size`.
    fn with_sphere<R>(size: u32, f: impl FnOnce(&MeshSurface<Bvh, PhongField>, &Scene) -> R) -> R {
        let mesh = crate::mesh::primitives::icosphere(1);
        let p = smoothing::prepare(&mesh, Method::Phong(Default::default())).unwrap();
        let corners: Vec<_> = (0..p.mesh.tris.len() as u32)
            .map(|t| p.mesh.corners(t))
            .collect();
        let bvh = Bvh::build(&corners);
        let mut scene = SceneFile::default().resolve(&mesh.view_bounds(), mesh.origin, &[]);
        (scene.width, scene.height) = (size, size);
        let Field::Phong(field) = &p.field else {
            unreachable!("phong prepares a phong field")
        };
        let surface = MeshSurface {
            mesh: &p.mesh,
            accel: &bvh,
            field,
        };
        f(&surface, &scene)
    }

    fn render_sphere(size: u32, spp: u32, threads: usize) -> (Frame, RenderStats) {
        with_sphere(size, |surface, scene| {
            let opts = RenderOptions {
                threads,
                spp: Spp::new(spp).unwrap(),
                ..Default::default()
            };
            render(surface, scene, &opts).unwrap()
        })
    }

    #[test]
    fn one_sample_is_the_pixel_centre_ray() {
        let (frame, stats) = render_sphere(24, 1, 1);
        assert_eq!(stats.rays_primary, 24 * 24);
        assert_eq!(stats.spp, 1);
        with_sphere(24, |surface, scene| {
            let fx = scene.effects();
            assert!(fx.shadows && fx.specular && !fx.reflections);
            let integrator = Integrator {
                surface,
                scene,
                shadow_terminator: fx.shadow_terminator,
            };
            let rays = scene.camera.rays(24, 24);
            let mut n = RayCounts::default();
            for y in 0..24 {
                for x in 0..24 {
                    let ray = rays.ray(x as f32 + 0.5, y as f32 + 0.5);
                    let (c, id) = integrator.trace::<true, true, false>(&ray, 0, &mut n);
                    let i = (y * 24 + x) as usize;
                    let bits = |v: Vec3| v.to_array().map(f32::to_bits);
                    assert_eq!(bits(frame.rgb[i]), bits(c));
                    assert_eq!(frame.face[i], id);
                }
            }
        });
    }

    #[test]
    fn samples_smooth_the_silhouette_the_same_on_any_thread_count() {
        let (one, _) = render_sphere(32, 1, 1);
        let (aa, stats) = render_sphere(32, 16, 1);
        assert_eq!(stats.rays_primary, 16 * 32 * 32);
        assert_eq!(stats.nonfinite_samples, 0);
        assert_eq!(render_sphere(32, 16, 2).0, aa);
        // The mean brightness stays; the pixels that change are the silhouette's (a
        // 4-neighbour on the other side of it at one sample), where sphere and background mix.
        let mean = |f: &Frame| f.rgb.iter().sum::<Vec3>() / f.rgb.len() as f32;
        assert!((mean(&aa) - mean(&one)).length() < 0.02 * mean(&one).length());
        let hit = |x: i32, y: i32| {
            let (x, y) = (x.clamp(0, 31), y.clamp(0, 31));
            one.face[(y * 32 + x) as usize] != NO_FACE
        };
        let silhouette = |i: usize| {
            let (x, y) = ((i % 32) as i32, (i / 32) as i32);
            [(1, 0), (-1, 0), (0, 1), (0, -1)]
                .iter()
                .any(|(dx, dy)| hit(x + dx, y + dy) != hit(x, y))
        };
        let changed: Vec<usize> = (0..aa.rgb.len())
            .filter(|&i| (aa.rgb[i] - one.rgb[i]).length() > 0.05)
            .collect();
        let on_edge = changed.iter().filter(|&&i| silhouette(i)).count();
        assert!(
            on_edge * 5 >= changed.len() * 4,
            "{on_edge} of {}",
            changed.len()
        );
        let changed = changed.len();
        assert!(changed > 0 && changed < aa.rgb.len() / 4, "{changed}");
    }
}
