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
pub use surface::{MeshSurface, Surface, SurfaceHit};

use crate::accel::packet::PACKET_RAYS;
use crate::accel::Ray;
use crate::error::{Error, Result};
use crate::measure::cpu_time;

/// Tile edge in pixels: small enough to balance two to many threads, large enough that
/// the per-tile overhead (cancellation check, progress) vanishes.
pub const TILE: u32 = 16;
/// Edge of the blocks of a tile whose primary rays are traced as one packet (4x4 =
/// [`PACKET_RAYS`]).
const BLOCK: u32 = 4;
const _: () = assert!((BLOCK * BLOCK) as usize == PACKET_RAYS && TILE.is_multiple_of(BLOCK));

/// The top-left corners of the `BLOCK x BLOCK` blocks covering `xs x ys`, row by row.
fn blocks(xs: std::ops::Range<u32>, ys: std::ops::Range<u32>) -> impl Iterator<Item = (u32, u32)> {
    ys.step_by(BLOCK as usize)
        .flat_map(move |y| xs.clone().step_by(BLOCK as usize).map(move |x| (x, y)))
}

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
    /// Pixels whose value was NaN or infinite, written as black instead.
    pub nonfinite_samples: u64,
    /// Wall time of the frame's work, from when every worker thread is awake (see
    /// [`run_tiles`]).
    pub render_ms: f64,
    pub threads: usize,
    /// Samples per pixel traced (one for every pass but the shaded one).
    pub spp: u32,
    /// True when the render stopped early on request.
    pub cancelled: bool,
    /// How the worker threads spent `render_ms`.
    pub thread_use: ThreadUse,
}

/// How a render's worker threads spent it: the wall time they were inside bands (the rest
/// of `threads * render_ms` they had no band to work on) and the CPU time they ran there.
/// A frame that two threads do not render in about half the time of one is short either
/// of work to share ([`Self::on_bands`] well below 1) or of CPUs ([`Self::on_cpu`] below
/// 1: the OS, or a virtual machine's host where the guest accounts its steal time, kept
/// the workers off every CPU, or they blocked); where both are near 1, each thread ran
/// slower than one alone (shared caches, memory, clocks). Not a column of the run record:
/// the `runs.csv` files already written fix its columns.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ThreadUse {
    /// Wall time on the bands, summed over bands.
    pub band_ms: f64,
    /// CPU time the workers ran on the bands, summed over bands; `None` where the OS does
    /// not tell a thread's CPU time.
    pub band_cpu_ms: Option<f64>,
}

impl ThreadUse {
    /// The share of the workers' time (`threads * render_ms`) they spent on bands; `None`
    /// for an empty render.
    pub fn on_bands(&self, threads: usize, render_ms: f64) -> Option<f64> {
        let span = threads as f64 * render_ms;
        (span > 0.0).then(|| self.band_ms / span)
    }

    /// The share of the time on bands that the workers ran on a CPU.
    pub fn on_cpu(&self) -> Option<f64> {
        self.band_cpu_ms
            .filter(|_| self.band_ms > 0.0)
            .map(|c| c / self.band_ms)
    }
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
    /// Samples per pixel of the shaded pass of [`render`] (anti-aliasing). The other
    /// passes and the G-buffer write raw values that do not average (ids, depths, the
    /// normals accuracy is measured on), so they trace one ray through each pixel centre.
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

/// `$tiles!(SHADOWS, SPECULAR, REFLECT)` for the effect set `$fx`: one monomorphic tile
/// loop per combination.
macro_rules! per_effects {
    ($fx:expr, $tiles:ident) => {
        match ($fx.shadows, $fx.specular, $fx.reflections) {
            (false, false, false) => $tiles!(false, false, false),
            (false, false, true) => $tiles!(false, false, true),
            (false, true, false) => $tiles!(false, true, false),
            (false, true, true) => $tiles!(false, true, true),
            (true, false, false) => $tiles!(true, false, false),
            (true, false, true) => $tiles!(true, false, true),
            (true, true, false) => $tiles!(true, true, false),
            (true, true, true) => $tiles!(true, true, true),
        }
    };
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
        // The passes other than the shaded image trace no shadow rays: their hits need
        // no terminator point.
        shadow_terminator: fx.shadow_terminator && fx.shadows && opts.pass == Pass::Shaded,
    };
    // Pixels are written straight into the frame, a band of TILE rows per task, so the
    // image is held once: the memory tables then measure the methods, not a copy of it.
    let mut frame = Frame::new(scene.width, scene.height, scene.background);
    let band = (scene.width * TILE) as usize;
    let bands = frame
        .rgb
        .par_chunks_mut(band)
        .zip(frame.face.par_chunks_mut(band));
    let closest = |rays: &[_], hits: &mut [_], n: &mut _| integrator.closest_packet(rays, hits, n);
    macro_rules! tiles {
        ($sh:literal, $sp:literal, $rf:literal) => {
            run_tiles(
                scene,
                opts,
                opts.spp,
                bands,
                closest,
                |rays, hits, out, n| integrator.shade_packet::<$sh, $sp, $rf>(rays, hits, out, n),
            )
        };
    }
    let stats = match opts.pass {
        Pass::Shaded => per_effects!(fx, tiles),
        pass => run_tiles(
            scene,
            opts,
            Spp::ONE,
            bands,
            closest,
            |rays, hits, out, _| {
                for ((ray, hit), o) in rays.iter().zip(hits).zip(out) {
                    *o = match hit {
                        None => (Vec3::ZERO, NO_FACE),
                        Some((h, _)) => {
                            let (ns, ng) = faced_normals(h, ray);
                            let value = match pass {
                                Pass::Normal => ns,
                                Pass::GeometricNormal => ng,
                                Pass::Depth => Vec3::splat(h.t),
                                _ => Vec3::splat(h.face as f32),
                            };
                            (value, h.face)
                        }
                    };
                }
            },
        ),
    }?;
    Ok((frame, stats))
}

/// The shading and geometric normals of `h` faced to the viewer of `ray`, as the normal
/// passes write them.
fn faced_normals(h: &SurfaceHit, ray: &crate::accel::Ray) -> (Vec3, Vec3) {
    let f = integrator::Facing::of(ray, h);
    (f.ns, f.ng)
}

/// Every per-pixel output of one primary ray, from one pass: the shaded colour, the
/// shading and geometric normals (faced to the viewer), the depth and the polygon id.
/// Each channel holds exactly what the separate pass of the same name writes.
#[derive(Debug, Clone, PartialEq)]
pub struct GBuffer {
    pub width: u32,
    pub height: u32,
    pub shaded: Vec<Vec3>,
    pub normal: Vec<Vec3>,
    pub geometric_normal: Vec<Vec3>,
    /// Distance along the primary ray; 0 where it hits nothing.
    pub depth: Vec<f32>,
    pub face: Vec<u32>,
}

impl GBuffer {
    fn new(width: u32, height: u32, background: Vec3) -> GBuffer {
        let n = (width * height) as usize;
        GBuffer {
            width,
            height,
            shaded: vec![background; n],
            normal: vec![Vec3::ZERO; n],
            geometric_normal: vec![Vec3::ZERO; n],
            depth: vec![0.0; n],
            face: vec![NO_FACE; n],
        }
    }

    /// The frame the separate `pass` writes, bit for bit.
    pub fn frame(&self, pass: Pass) -> Frame {
        let rgb = match pass {
            Pass::Shaded => self.shaded.clone(),
            Pass::Normal => self.normal.clone(),
            Pass::GeometricNormal => self.geometric_normal.clone(),
            Pass::Depth => self.depth.iter().map(|&t| Vec3::splat(t)).collect(),
            Pass::FaceId => self
                .face
                .iter()
                .map(|&f| {
                    if f == NO_FACE {
                        Vec3::ZERO
                    } else {
                        Vec3::splat(f as f32)
                    }
                })
                .collect(),
        };
        Frame {
            width: self.width,
            height: self.height,
            rgb,
            face: self.face.clone(),
        }
    }
}

/// One pixel of a [`GBuffer`].
#[derive(Debug, Clone, Copy, Default)]
struct GPixel {
    shaded: Vec3,
    normal: Vec3,
    geometric_normal: Vec3,
    depth: f32,
    face: u32,
}

/// Render every pass of `scene` over `surface` at once: one intersection per primary ray
/// gives the shaded colour (shadow and mirror rays as [`render`] traces them) and the
/// normals, depth and polygon id of that hit.
pub fn render_gbuffer<S: Surface>(
    surface: &S,
    scene: &Scene,
    opts: &RenderOptions,
) -> Result<(GBuffer, RenderStats)> {
    let fx = scene.effects();
    let integrator = Integrator {
        surface,
        scene,
        shadow_terminator: fx.shadow_terminator && fx.shadows,
    };
    let mut g = GBuffer::new(scene.width, scene.height, scene.background);
    let band = (scene.width * TILE) as usize;
    let bands = g
        .shaded
        .par_chunks_mut(band)
        .zip(g.normal.par_chunks_mut(band))
        .zip(g.geometric_normal.par_chunks_mut(band))
        .zip(g.depth.par_chunks_mut(band))
        .zip(g.face.par_chunks_mut(band));
    let closest = |rays: &[_], hits: &mut [_], n: &mut _| integrator.closest_packet(rays, hits, n);
    macro_rules! tiles {
        ($sh:literal, $sp:literal, $rf:literal) => {
            run_tiles(
                scene,
                opts,
                Spp::ONE,
                bands,
                closest,
                |rays, hits, out, n| {
                    let mut shaded = [(Vec3::ZERO, NO_FACE); PACKET_RAYS];
                    let shaded = &mut shaded[..rays.len()];
                    integrator.shade_packet::<$sh, $sp, $rf>(rays, hits, shaded, n);
                    for (((ray, hit), o), &(colour, face)) in
                        rays.iter().zip(hits).zip(out).zip(&*shaded)
                    {
                        let (normal, geometric_normal, depth) = match hit {
                            None => (Vec3::ZERO, Vec3::ZERO, 0.0),
                            Some((h, _)) => {
                                let (ns, ng) = faced_normals(h, ray);
                                (ns, ng, h.t)
                            }
                        };
                        *o = GPixel {
                            shaded: colour,
                            normal,
                            geometric_normal,
                            depth,
                            face,
                        };
                    }
                },
            )
        };
    }
    let stats = per_effects!(fx, tiles)?;
    Ok((g, stats))
}

/// A band of TILE rows of an output image, written pixel by pixel by [`run_tiles`].
trait Band: Send {
    type Pixel: Sample + Copy + Default;
    /// Write pixel `i` of the band; false when a value was NaN or infinite and was
    /// written as 0 instead.
    fn set(&mut self, i: usize, p: Self::Pixel) -> bool;
}

/// A pixel value anti-aliasing can combine from several samples.
trait Sample: Sized {
    /// The pixel of `samples` (at least one), each with its squared distance from the
    /// pixel centre.
    fn combine(samples: impl Iterator<Item = (Self, f32)>) -> Self;
}

/// A shaded colour and polygon: the mean colour (a NaN or infinite sample taken as
/// black), the polygon of the sample nearest the pixel centre.
impl Sample for (Vec3, u32) {
    fn combine(samples: impl Iterator<Item = (Self, f32)>) -> Self {
        let (mut sum, mut count, mut id, mut nearest) = (Vec3::ZERO, 0u32, NO_FACE, f32::INFINITY);
        for ((c, face), d) in samples {
            if c.is_finite() {
                sum += c;
            }
            count += 1;
            if d < nearest {
                (id, nearest) = (face, d);
            }
        }
        (sum / count.max(1) as f32, id)
    }
}

/// G-buffer channels do not average: the sample nearest the centre.
impl Sample for GPixel {
    fn combine(samples: impl Iterator<Item = (Self, f32)>) -> Self {
        samples
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(p, _)| p)
            .expect("at least one sample")
    }
}

/// A value as written, or 0 when it is NaN or infinite (then `ok` turns false).
fn finite(v: Vec3, ok: &mut bool) -> Vec3 {
    if v.is_finite() {
        v
    } else {
        *ok = false;
        Vec3::ZERO
    }
}

impl Band for (&mut [Vec3], &mut [u32]) {
    type Pixel = (Vec3, u32);
    #[inline]
    fn set(&mut self, i: usize, (c, id): (Vec3, u32)) -> bool {
        let mut ok = true;
        self.0[i] = finite(c, &mut ok);
        self.1[i] = id;
        ok
    }
}

type GBand<'a> = (
    (
        ((&'a mut [Vec3], &'a mut [Vec3]), &'a mut [Vec3]),
        &'a mut [f32],
    ),
    &'a mut [u32],
);

impl Band for GBand<'_> {
    type Pixel = GPixel;
    #[inline]
    fn set(&mut self, i: usize, p: GPixel) -> bool {
        let ((((shaded, normal), geometric), depth), face) = self;
        let mut ok = true;
        shaded[i] = finite(p.shaded, &mut ok);
        normal[i] = finite(p.normal, &mut ok);
        geometric[i] = finite(p.geometric_normal, &mut ok);
        depth[i] = finite(Vec3::splat(p.depth), &mut ok).x;
        face[i] = p.face;
        ok
    }
}

/// Run `shade` for every pixel centre (or `spp` stratified samples of every pixel,
/// combined by [`Sample`]), tile by tile in parallel, writing each band of `bands` (TILE
/// rows each, top first) in place. `shade` gets rays with their closest hits from
/// `closest` and writes their pixels: the pixel centres of each 4x4 block of a tile
/// together (a packet), every sample of several per pixel alone.
fn run_tiles<B, I, H, C, F>(
    scene: &Scene,
    opts: &RenderOptions,
    spp: Spp,
    bands: I,
    closest: C,
    shade: F,
) -> Result<RenderStats>
where
    B: Band,
    I: IndexedParallelIterator<Item = B>,
    H: Copy,
    C: Fn(&[Ray], &mut [Option<H>], &mut RayCounts) + Sync,
    F: Fn(&[Ray], &[Option<H>], &mut [B::Pixel], &mut RayCounts) + Sync,
{
    let (w, h) = (scene.width, scene.height);
    let rays = scene.camera.rays(w, h);
    let tiles_x = w.div_ceil(TILE);
    let tiles_total = (tiles_x * h.div_ceil(TILE)) as usize;
    let done = AtomicUsize::new(0);
    let rays_so_far = AtomicU64::new(0);
    let cancelled = AtomicBool::new(false);
    let (closest, shade) = (&closest, &shade);
    let (done, rays_so_far, cancelled_ref) = (&done, &rays_so_far, &cancelled);
    let work = move || {
        // Every worker is woken before the clock starts. A worker asleep when the frame
        // began was woken inside it, which a one-thread frame run on its pool's worker (as
        // a session's is) never waits for: on this session's virtual machine the workers
        // of two-thread 512x512 frames were idle up to 18 % of the frame before (README,
        // "Speed"). So the frame's time is its work's, whatever the number of threads. (A
        // worker whose wake-up took long enough for it to fall asleep again before the
        // first band reaches it is still woken inside the clock; the workers do not wait
        // for each other here, since frames broadcasting into one pool at once would then
        // each hold workers the other waits for.)
        rayon::broadcast(|_| ());
        let start = Instant::now();
        // One band per task. Rayon otherwise halves the range only log2(threads) + 1 times
        // unless a piece is stolen, so with two threads a piece not stolen held a quarter of
        // the bands (8 of a 512-pixel frame's 32); bands differ in cost (sky, ground, the
        // mesh), and the other thread waited idle while the last such piece finished.
        let results = bands
            .enumerate()
            .with_max_len(1)
            .map(|(ty, mut band)| {
                let (wall0, cpu0) = (Instant::now(), cpu_time::thread_ns());
                let mut n = RayCounts::default();
                let mut nonfinite = 0u64;
                let y0 = ty as u32 * TILE;
                for x0 in (0..tiles_x).map(|tx| tx * TILE) {
                    if opts.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
                        cancelled_ref.store(true, Ordering::Relaxed);
                        break;
                    }
                    let before = n.primary + n.shadow + n.reflection;
                    let (x1, y1) = ((x0 + TILE).min(w), (y0 + TILE).min(h));
                    let mut set = |x: u32, y: u32, p| {
                        if !band.set(((y - y0) * w + x) as usize, p) {
                            nonfinite += 1;
                        }
                    };
                    if spp == Spp::ONE {
                        for (bx, by) in blocks(x0..x1, y0..y1) {
                            let block = || {
                                (by..(by + BLOCK).min(y1))
                                    .flat_map(|y| (bx..(bx + BLOCK).min(x1)).map(move |x| (x, y)))
                            };
                            let mut batch = [Ray::default(); PACKET_RAYS];
                            let mut count = 0;
                            for ((x, y), ray) in block().zip(&mut batch) {
                                *ray = rays.ray(x as f32 + 0.5, y as f32 + 0.5);
                                count += 1;
                            }
                            let mut hits = [None; PACKET_RAYS];
                            closest(&batch[..count], &mut hits[..count], &mut n);
                            n.primary += count as u64;
                            let mut pixels = [B::Pixel::default(); PACKET_RAYS];
                            shade(
                                &batch[..count],
                                &hits[..count],
                                &mut pixels[..count],
                                &mut n,
                            );
                            for ((x, y), p) in block().zip(pixels) {
                                set(x, y, p);
                            }
                        }
                    } else {
                        for y in y0..y1 {
                            for x in x0..x1 {
                                let pixel = y as u64 * w as u64 + x as u64;
                                let n = &mut n;
                                let p = B::Pixel::combine(sampling::pixel_offsets(spp, pixel).map(
                                    |(dx, dy)| {
                                        n.primary += 1;
                                        let ray = rays.ray(x as f32 + dx, y as f32 + dy);
                                        let d = (dx - 0.5).powi(2) + (dy - 0.5).powi(2);
                                        let (ray, mut hit) = ([ray], [None]);
                                        closest(&ray, &mut hit, n);
                                        let mut p = [B::Pixel::default()];
                                        shade(&ray, &hit, &mut p, n);
                                        (p[0], d)
                                    },
                                ));
                                set(x, y, p);
                            }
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
                // The CPU time read first, so that its interval lies inside the wall
                // time's.
                let cpu1 = cpu_time::thread_ns();
                let band_use = ThreadUse {
                    band_ms: wall0.elapsed().as_secs_f64() * 1e3,
                    band_cpu_ms: cpu0
                        .zip(cpu1)
                        .map(|(a, b)| b.saturating_sub(a) as f64 * 1e-6),
                };
                (n, nonfinite, band_use)
            })
            .collect::<Vec<_>>();
        (results, start.elapsed())
    };
    let threads = if opts.threads == 0 {
        rayon::current_num_threads()
    } else {
        opts.threads
    };
    let (results, elapsed) = if opts.threads == 0 || opts.threads == rayon::current_num_threads() {
        work()
    } else {
        rayon::ThreadPoolBuilder::new()
            .num_threads(opts.threads)
            .build()
            .map_err(|e| Error::new(format!("cannot start {} threads: {e}", opts.threads)))?
            .install(work)
    };
    let mut stats = RenderStats {
        threads,
        spp: spp.get(),
        ..Default::default()
    };
    // The CPU time is known only if every band's is.
    stats.thread_use.band_cpu_ms = Some(0.0);
    for (n, nonfinite, band_use) in results {
        stats.thread_use.band_ms += band_use.band_ms;
        stats.thread_use.band_cpu_ms = stats
            .thread_use
            .band_cpu_ms
            .zip(band_use.band_cpu_ms)
            .map(|(a, b)| a + b);
        stats.rays_primary += n.primary;
        stats.rays_shadow += n.shadow;
        stats.rays_reflection += n.reflection;
        stats.triangle_tests += n.accel.triangle_tests;
        stats.box_tests += n.accel.box_tests;
        stats.nonfinite_samples += nonfinite;
    }
    stats.render_ms = elapsed.as_secs_f64() * 1e3;
    stats.cancelled = cancelled.load(Ordering::Relaxed);
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use glam::DVec3;

    use super::*;
    use crate::accel::{Bvh, Counters, Hit, Intersect};
    use crate::smoothing::{phong::PhongField, TriMesh};

    /// The BVH with its packets hidden: the default one-by-one `intersect_packet`.
    struct SingleRays<'a>(&'a Bvh);

    impl Intersect for SingleRays<'_> {
        fn intersect(&self, ray: &Ray, t_max: f32, c: &mut Counters) -> Option<Hit> {
            self.0.intersect(ray, t_max, c)
        }
        fn occluded(&self, ray: &Ray, t_max: f32, c: &mut Counters) -> bool {
            self.0.occluded(ray, t_max, c)
        }
    }

    /// What a [`MeshSurface`] of `m` with the phong field holds: its triangles, the field
    /// and the BVH.
    fn phong_parts(m: &crate::mesh::PolyMesh) -> (TriMesh, PhongField, Bvh) {
        let tm = TriMesh::from_poly(m);
        let field = PhongField::new(m, Default::default());
        let bvh = Bvh::build(&tm.all_corners());
        (tm, field, bvh)
    }

    /// Primary rays traced as 4x4 packets, and their shadow rays as packets toward each
    /// light, give the frame of single rays bit for bit: every pass, the G-buffer, one and
    /// several samples a pixel, sizes that leave partial blocks.
    #[test]
    fn packets_render_the_frame_of_single_rays() {
        for name in ["builtin:icosphere:3", "assets/meshes/bunny.obj"] {
            let m = crate::mesh::load(name).unwrap();
            let (tm, field, bvh) = phong_parts(&m);
            let packets = MeshSurface {
                mesh: &tm,
                accel: &bvh,
                field: &field,
            };
            let single = MeshSurface {
                mesh: &tm,
                accel: &SingleRays(&bvh),
                field: &field,
            };
            let scene = SceneFile::parse("width = 70\nheight = 45\n[ground]\n")
                .unwrap()
                .resolve(&m.view_bounds(), DVec3::ZERO, &[])
                .unwrap();
            let bits = |f: &Frame| -> Vec<[u32; 3]> {
                f.rgb
                    .iter()
                    .map(|c| c.to_array().map(f32::to_bits))
                    .collect()
            };
            for (pass, spp) in [
                (Pass::Shaded, Spp::ONE),
                (Pass::Normal, Spp::ONE),
                (Pass::FaceId, Spp::ONE),
                (Pass::Shaded, Spp::new(4).unwrap()),
            ] {
                let opts = RenderOptions {
                    threads: 1,
                    pass,
                    spp,
                    ..Default::default()
                };
                let (a, sa) = render(&packets, &scene, &opts).unwrap();
                let (b, sb) = render(&single, &scene, &opts).unwrap();
                assert_eq!(bits(&a), bits(&b), "{name} {pass:?}");
                assert_eq!(a.face, b.face, "{name} {pass:?}");
                assert!(a.face.iter().any(|&f| f != NO_FACE && f != GROUND_FACE));
                // The packets ran: they count their node tests per packet.
                assert_eq!(sa.box_tests != sb.box_tests, spp == Spp::ONE, "{name}");
            }
            let opts = RenderOptions {
                threads: 1,
                ..Default::default()
            };
            let (a, _) = render_gbuffer(&packets, &scene, &opts).unwrap();
            let (b, _) = render_gbuffer(&single, &scene, &opts).unwrap();
            assert_eq!(a, b, "{name}");
        }
    }

    /// Frames rendered at once on one pool (the global one, as tests and library callers
    /// use it), each broadcasting to its workers first, all finish, and alike.
    #[test]
    fn frames_rendered_at_once_on_one_pool_finish() {
        let m = crate::mesh::load("builtin:icosphere:2").unwrap();
        let (tm, field, bvh) = phong_parts(&m);
        let surface = MeshSurface {
            mesh: &tm,
            accel: &bvh,
            field: &field,
        };
        let scene = SceneFile::parse("width = 48\nheight = 48\n")
            .unwrap()
            .resolve(&m.view_bounds(), DVec3::ZERO, &[])
            .unwrap();
        let opts = RenderOptions::default();
        let (first, _) = render(&surface, &scene, &opts).unwrap();
        std::thread::scope(|s| {
            for _ in 0..3 {
                s.spawn(|| {
                    for _ in 0..20 {
                        let (f, _) = render(&surface, &scene, &opts).unwrap();
                        assert_eq!(f, first);
                    }
                });
            }
        });
    }
}
