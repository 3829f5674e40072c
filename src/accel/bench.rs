//! `lagrt bench`: closest-hit throughput of the BVH, without shading.
//!
//! Two ray sets, both fixed so that runs compare: *coherent* rays, one per pixel centre in
//! scanline order from the fitted camera ([`Camera::fit`]: 40 degree fov, seen from
//! normalise(0.35, 0.45, 1), +y up); and *incoherent* rays, from points uniform on a sphere
//! of radius 2r about the bounding-box centre to points uniform in the bounding box, from a
//! fixed seed. *Packet* traces the coherent set in 4x4 tiles as ray packets
//! ([`Intersect::intersect_packet`](super::Intersect::intersect_packet)). Or any rays, read from a file ([`parse_rays`]), so other tracers can be
//! compared on identical rays. Throughput is the median of five timed passes after one
//! warm-up pass.

use std::path::PathBuf;
use std::time::Instant;

use glam::Vec3;
use rayon::prelude::*;
use serde::Serialize;

use super::bvh::Kernel;
use super::packet::PACKET_RAYS;
use super::{Bvh, Counters, Hit, Intersect, Ray};
use crate::error::{Error, Result};
use crate::geometry::Bounds;
use crate::measure::cpu_time::process_ns;
use crate::measure::median;
use crate::mesh::PolyMesh;
use crate::render::camera::{Camera, DEFAULT_FOV_DEGREES, DEFAULT_VIEW_DIRECTION};
use crate::smoothing::TriMesh;

/// Timed passes (after one warm-up) whose median is reported.
pub const RUNS: usize = 5;
/// Rays per parallel work item: contiguous scanline runs keep coherent rays coherent.
const CHUNK: usize = 4096;
/// Seed of the incoherent ray set.
const SEED: u64 = 0x1a9_2024;

/// Which ray set to trace.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RayKind {
    /// One ray per pixel centre of the fitted camera, scanline order.
    #[default]
    Coherent,
    /// Sphere-to-box rays in random order.
    Incoherent,
    /// The coherent set, traced as packets of 4x4 tiles.
    Packet,
}

impl RayKind {
    /// The name `--rays` takes.
    pub fn name(self) -> &'static str {
        match self {
            RayKind::Coherent => "coherent",
            RayKind::Incoherent => "incoherent",
            RayKind::Packet => "packet",
        }
    }
}

impl std::str::FromStr for RayKind {
    type Err = Error;
    fn from_str(s: &str) -> Result<RayKind> {
        match s {
            "coherent" => Ok(RayKind::Coherent),
            "incoherent" => Ok(RayKind::Incoherent),
            "packet" => Ok(RayKind::Packet),
            _ => Err(Error::new(format!(
                "unknown ray set '{s}' (expected coherent, incoherent or packet)"
            ))),
        }
    }
}

/// Where the rays come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RaySource {
    /// A generated set of `width * height` rays.
    Set(RayKind),
    /// Rays read from a file by [`parse_rays`].
    File(PathBuf),
}

/// What to measure.
#[derive(Debug, Clone)]
pub struct BenchConfig {
    pub rays: RaySource,
    /// Size of a generated ray set (unused for a file).
    pub width: u32,
    pub height: u32,
    /// Worker threads; 0 means all cores.
    pub threads: usize,
    /// The traversal kernel; `None`: the widest this CPU runs ([`Kernel::best`]).
    pub kernel: Option<Kernel>,
}

impl Default for BenchConfig {
    fn default() -> Self {
        BenchConfig {
            rays: RaySource::Set(RayKind::Coherent),
            width: 1024,
            height: 1024,
            threads: 1,
            kernel: None,
        }
    }
}

/// The measurements of one bench (the `--stats json` object).
#[derive(Debug, Clone, Serialize)]
pub struct BenchRecord {
    pub mesh: String,
    pub triangles: usize,
    /// `coherent`, `incoherent`, or `file`.
    pub ray_set: String,
    /// The ray file, for `file`.
    pub rays_file: Option<String>,
    /// Size of a generated ray set; absent for a file.
    pub width: Option<u32>,
    pub height: Option<u32>,
    pub threads: usize,
    /// Rays per pass.
    pub rays: u64,
    /// Rays of one pass that hit a triangle.
    pub hits: u64,
    /// Median throughput of the timed passes, million rays per second.
    pub mrays_per_s: f64,
    /// Throughput of every timed pass.
    pub runs_mrays_per_s: Vec<f64>,
    /// Median throughput per CPU-second of the process's threads (rays / CPU time summed
    /// over threads): what one thread would reach on an idle machine, so on a shared
    /// machine `threads * mrays_per_cpu_s` is the idle-machine figure. 0 when unknown.
    pub mrays_per_cpu_s: f64,
    /// Median wall time of building the BVH (of [`RUNS`] builds), milliseconds.
    pub bvh_build_ms: f64,
    /// Median CPU time of a build summed over threads, milliseconds (0 when unknown).
    pub bvh_build_cpu_ms: f64,
    pub bvh_nodes: usize,
    /// The tree's SAH cost ([`Bvh::sah_cost`]): what a change to the build must not raise.
    pub bvh_sah_cost: f64,
    /// The traversal kernel the CPU runs (`baseline`, `avx2` or `avx512`).
    pub kernel: String,
    /// Box and triangle tests per ray.
    pub box_tests_per_ray: f64,
    pub triangle_tests_per_ray: f64,
}

/// A small, fast, deterministic generator (SplitMix64), for reproducible ray sets.
#[derive(Debug, Clone)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    /// The next 64 random bits.
    #[inline]
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    #[inline]
    pub fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
    }
}

/// The triangle corners of `mesh` as the renderer traces them (fan-triangulated,
/// degenerate faces left out).
pub fn corners(mesh: &PolyMesh) -> Vec<[Vec3; 3]> {
    TriMesh::from_poly(mesh).all_corners()
}

/// The ray set `kind` for a mesh with bounds `bounds`, `width * height` rays.
pub fn rays(kind: RayKind, bounds: &Bounds, width: u32, height: u32) -> Vec<Ray> {
    match kind {
        RayKind::Coherent | RayKind::Packet => {
            let cam = Camera::fit(bounds, DEFAULT_VIEW_DIRECTION, DEFAULT_FOV_DEGREES);
            let gen = cam.rays(width, height);
            (0..height)
                .flat_map(|y| (0..width).map(move |x| gen.ray(x as f32 + 0.5, y as f32 + 0.5)))
                .collect()
        }
        RayKind::Incoherent => {
            let bounds = &bounds.aabb;
            let c = bounds.centre();
            let r = bounds.bounding_radius().max(f32::MIN_POSITIVE);
            let ext = bounds.extent();
            let mut rng = SplitMix64(SEED);
            (0..width as usize * height as usize)
                .map(|_| {
                    let z = 1.0 - 2.0 * rng.next_f32();
                    let phi = std::f32::consts::TAU * rng.next_f32();
                    let s = (1.0 - z * z).max(0.0).sqrt();
                    let o = c + Vec3::new(s * phi.cos(), s * phi.sin(), z) * (2.0 * r);
                    let target = bounds.min
                        + ext * Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32());
                    Ray {
                        o,
                        d: (target - o).normalize(),
                    }
                })
                .collect()
        }
    }
}

/// File rays, written in the OBJ's own coordinates as any other tracer reads them, moved to
/// the mesh's recentred frame (`world = origin + local`), the subtraction in f64 as the
/// loader's.
fn to_local(mut rays: Vec<Ray>, mesh: &PolyMesh) -> Vec<Ray> {
    if mesh.origin != glam::DVec3::ZERO {
        for r in &mut rays {
            r.o = (r.o.as_dvec3() - mesh.origin).as_vec3();
        }
    }
    rays
}

/// Bytes per ray in a ray file: origin xyz then direction xyz, little-endian f32.
pub const RAY_BYTES: usize = 24;

/// Parse a ray file: `N x 6` little-endian f32 values, origin xyz then direction xyz per
/// ray (as `side_by_side.py` writes them). Rejects a size that is not a multiple of
/// [`RAY_BYTES`], an empty file, and any ray with a non-finite value or a zero direction,
/// naming the ray's index; the caller adds the file name.
pub fn parse_rays(bytes: &[u8]) -> Result<Vec<Ray>> {
    if !bytes.len().is_multiple_of(RAY_BYTES) {
        return Err(Error::new(format!(
            "{} bytes is not a multiple of {RAY_BYTES} (6 little-endian f32 per ray)",
            bytes.len()
        )));
    }
    if bytes.is_empty() {
        return Err(Error::new("no rays (empty file)"));
    }
    bytes
        .chunks_exact(RAY_BYTES)
        .enumerate()
        .map(|(i, chunk)| {
            let mut v = [0f32; 6];
            for (x, b) in v.iter_mut().zip(chunk.chunks_exact(4)) {
                *x = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            }
            if let Some(k) = v.iter().position(|x| !x.is_finite()) {
                let what = if k < 3 { "origin" } else { "direction" };
                return Err(Error::new(format!(
                    "ray {i}: {what} has a non-finite value ({})",
                    v[k]
                )));
            }
            let ray = Ray {
                o: Vec3::new(v[0], v[1], v[2]),
                d: Vec3::new(v[3], v[4], v[5]),
            };
            if ray.d == Vec3::ZERO {
                return Err(Error::new(format!("ray {i}: zero direction")));
            }
            Ok(ray)
        })
        .collect()
}

/// The largest ray file read: one ray per pixel of the largest image a scene may have.
pub const MAX_RAYS_BYTES: u64 = crate::render::scene::MAX_IMAGE_PIXELS * RAY_BYTES as u64;

/// Read and parse a ray file; errors name the file.
pub fn read_rays(path: &std::path::Path) -> Result<Vec<Ray>> {
    let bytes = crate::render::scene::read_capped(path, MAX_RAYS_BYTES)?;
    parse_rays(&bytes).map_err(|e| Error::new(format!("{}: {e}", path.display())))
}

/// The 4x4 tiles of a `width x height` scanline image, in scanline order of tiles
/// (partial at the right and bottom edges), each as the indices of its rays.
pub fn tiles(width: u32, height: u32) -> impl Iterator<Item = impl Iterator<Item = usize>> {
    let (w, h) = (width as usize, height as usize);
    (0..h.div_ceil(4)).flat_map(move |ty| {
        (0..w.div_ceil(4)).map(move |tx| {
            (4 * ty..(4 * ty + 4).min(h))
                .flat_map(move |y| (4 * tx..(4 * tx + 4).min(w)).map(move |x| y * w + x))
        })
    })
}

/// Closest-hit every ray of `rays`, one by one, or as packets of the 4x4 tiles of a
/// `width x height` image (`packets`); returns the hit count and the work counters.
fn trace_all(bvh: &Bvh, rays: &[Ray], packets: Option<(u32, u32)>) -> (u64, Counters) {
    let sum = |a: (u64, Counters), b: (u64, Counters)| {
        (
            a.0 + b.0,
            Counters {
                triangle_tests: a.1.triangle_tests + b.1.triangle_tests,
                box_tests: a.1.box_tests + b.1.box_tests,
            },
        )
    };
    if let Some((w, h)) = packets {
        // A work item is one row of tiles (four scanlines).
        return (0..h.div_ceil(4))
            .into_par_iter()
            .map(|ty| {
                let mut c = Counters::default();
                let mut hits = 0u64;
                let mut tile = Vec::with_capacity(PACKET_RAYS);
                let mut found = [None::<Hit>; PACKET_RAYS];
                for t in tiles(w, 4.min(h - 4 * ty)) {
                    tile.clear();
                    tile.extend(t.map(|i| rays[(4 * ty * w) as usize + i]));
                    let found = &mut found[..tile.len()];
                    bvh.intersect_packet(&tile, f32::INFINITY, found, &mut c);
                    hits += found.iter().filter(|h| h.is_some()).count() as u64;
                }
                (hits, c)
            })
            .reduce(|| (0, Counters::default()), sum);
    }
    rays.par_chunks(CHUNK)
        .map(|chunk| {
            let mut c = Counters::default();
            let mut hits = 0u64;
            for ray in chunk {
                hits += bvh.intersect(ray, f32::INFINITY, &mut c).is_some() as u64;
            }
            (hits, c)
        })
        .reduce(|| (0, Counters::default()), sum)
}

/// Build the BVH over `mesh` and measure closest-hit throughput as `cfg` says.
pub fn run(mesh: &PolyMesh, cfg: &BenchConfig) -> Result<BenchRecord> {
    // Read the rays first: a bad file fails before the builds.
    let (rays, size, file) = match &cfg.rays {
        RaySource::Set(kind) => (
            rays(*kind, &mesh.view_bounds(), cfg.width, cfg.height),
            Some((cfg.width, cfg.height)),
            None,
        ),
        RaySource::File(path) => (
            to_local(read_rays(path)?, mesh),
            None,
            Some(path.display().to_string()),
        ),
    };
    let tris = corners(mesh);
    if tris.is_empty() {
        return Err(Error::new(format!("{}: no traceable triangles", mesh.name)));
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.threads)
        .build()
        .map_err(|e| Error::new(format!("cannot start {} threads: {e}", cfg.threads)))?;
    // Build on the same threads the rays are traced with.
    let mut builds = Vec::with_capacity(RUNS);
    let mut bvh = Bvh::default();
    let mut build_cpu = Vec::with_capacity(RUNS);
    Bvh::check_size(tris.len()).map_err(|e| Error::new(format!("{}: {e}", mesh.name)))?;
    for _ in 0..RUNS {
        // As the Embree harness times its builds: the previous tree released first, and the
        // wall clock read where the build runs (on the pool's thread), so handing the job
        // to that thread and waking it is no part of the build's time. CPU time is read
        // outside: a running thread's own schedstat is not brought up to date.
        drop(std::mem::take(&mut bvh));
        let cpu0 = process_ns();
        let (built, ms) = pool.install(|| {
            let start = Instant::now();
            let built = Bvh::build(&tris);
            (built, start.elapsed().as_secs_f64() * 1e3)
        });
        bvh = built;
        if let Some(kernel) = cfg.kernel {
            bvh.set_kernel(kernel)?;
        }
        builds.push(ms);
        if let (Some(a), Some(b)) = (cpu0, process_ns()) {
            build_cpu.push(b.saturating_sub(a) as f64 * 1e-6);
        }
    }
    let threads = pool.current_num_threads();
    let packets = (cfg.rays == RaySource::Set(RayKind::Packet)).then_some((cfg.width, cfg.height));
    let (hits, counters) = pool.install(|| trace_all(&bvh, &rays, packets));
    let mut runs = Vec::with_capacity(RUNS);
    let mut cpu_runs = Vec::with_capacity(RUNS);
    for _ in 0..RUNS {
        let cpu0 = process_ns();
        let start = Instant::now();
        let (h, _) = pool.install(|| trace_all(&bvh, &rays, packets));
        let secs = start.elapsed().as_secs_f64();
        let cpu1 = process_ns();
        debug_assert_eq!(h, hits);
        runs.push(rays.len() as f64 / secs.max(1e-9) * 1e-6);
        if let (Some(a), Some(b)) = (cpu0, cpu1) {
            let cpu_secs = (b.saturating_sub(a) as f64 * 1e-9).max(1e-9);
            cpu_runs.push(rays.len() as f64 / cpu_secs * 1e-6);
        }
    }
    let n = rays.len() as f64;
    Ok(BenchRecord {
        mesh: mesh.name.clone(),
        triangles: tris.len(),
        ray_set: match &cfg.rays {
            RaySource::Set(kind) => kind.name().to_string(),
            RaySource::File(_) => "file".to_string(),
        },
        rays_file: file,
        width: size.map(|s| s.0),
        height: size.map(|s| s.1),
        threads,
        rays: rays.len() as u64,
        hits,
        mrays_per_s: median(&mut runs.clone()).unwrap_or(0.0),
        runs_mrays_per_s: runs,
        // 0 where the CPU time could not be read (no /proc).
        mrays_per_cpu_s: median(&mut cpu_runs).unwrap_or(0.0),
        bvh_build_ms: median(&mut builds).unwrap_or(0.0),
        bvh_build_cpu_ms: median(&mut build_cpu).unwrap_or(0.0),
        bvh_nodes: bvh.node_count(),
        bvh_sah_cost: bvh.sah_cost(),
        kernel: bvh.kernel().name().to_string(),
        box_tests_per_ray: counters.box_tests as f64 / n,
        triangle_tests_per_ray: counters.triangle_tests as f64 / n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bench_counts_rays_and_hits_and_is_reproducible() {
        let mesh = crate::mesh::load("builtin:icosphere:2").unwrap();
        for rays in [RayKind::Coherent, RayKind::Incoherent, RayKind::Packet] {
            let cfg = BenchConfig {
                rays: RaySource::Set(rays),
                width: 32,
                height: 16,
                threads: 1,
                kernel: None,
            };
            let a = run(&mesh, &cfg).unwrap();
            let b = run(&mesh, &cfg).unwrap();
            assert_eq!(a.rays, 512);
            assert_eq!(a.hits, b.hits);
            if rays == RayKind::Packet {
                // The same rays as the coherent set, so the same hits.
                let coherent = RaySource::Set(RayKind::Coherent);
                assert_eq!(
                    a.hits,
                    run(
                        &mesh,
                        &BenchConfig {
                            rays: coherent,
                            ..cfg.clone()
                        }
                    )
                    .unwrap()
                    .hits
                );
            }
            assert!(a.hits > 0 && a.hits < a.rays, "{rays:?}: {} hits", a.hits);
            // The median is one of the passes, and each pass is a finite, positive rate.
            assert_eq!(a.runs_mrays_per_s.len(), RUNS);
            assert!(a.runs_mrays_per_s.contains(&a.mrays_per_s));
            assert!(a.runs_mrays_per_s.iter().all(|r| r.is_finite() && *r > 0.0));
            assert!(a.triangle_tests_per_ray > 0.0 && a.box_tests_per_ray >= 1.0);
            let json = serde_json::to_value(&a).unwrap();
            for key in ["mrays_per_s", "bvh_build_ms", "rays", "hits"] {
                assert!(json.get(key).is_some(), "{key}");
            }
        }
        // Incoherent rays aim into the box: every one starts outside it, on the sphere.
        let b = mesh.bounds();
        let r = b.bounding_radius();
        for ray in rays(RayKind::Incoherent, &mesh.view_bounds(), 8, 8) {
            assert!(((ray.o - b.centre()).length() - 2.0 * r).abs() < 1e-4);
        }
    }

    fn ray_bytes(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    #[test]
    fn ray_files_parse_and_bad_ones_name_the_ray() {
        let rays = parse_rays(&ray_bytes(&[
            1.0, 2.0, 3.0, 0.0, 0.0, -1.0, 0.5, 0.5, 0.5, 1.0, 0.0, 0.0,
        ]))
        .unwrap();
        assert_eq!(rays.len(), 2);
        assert_eq!(rays[0].o, Vec3::new(1.0, 2.0, 3.0));
        assert_eq!(rays[1].d, Vec3::X);
        let err = |v: &[u8]| parse_rays(v).unwrap_err().to_string();
        assert!(err(&[0u8; 25]).contains("25 bytes is not a multiple of 24"));
        assert!(err(&[]).contains("no rays"));
        let nan = ray_bytes(&[
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
            0.0,
            0.0,
            f32::NAN,
            0.0,
            1.0,
            0.0,
            0.0,
        ]);
        assert!(
            err(&nan).contains("ray 1: origin has a non-finite value"),
            "{}",
            err(&nan)
        );
        let inf = ray_bytes(&[0.0, 0.0, 0.0, 1.0, f32::INFINITY, 0.0]);
        assert!(err(&inf).contains("ray 0: direction"));
        let zero = ray_bytes(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.0, 0.0]);
        assert!(err(&zero).contains("ray 1: zero direction"));
    }

    #[test]
    fn a_ray_file_traces_as_the_same_generated_set() {
        let mesh = crate::mesh::load("builtin:icosphere:2").unwrap();
        let set = rays(RayKind::Incoherent, &mesh.view_bounds(), 16, 16);
        let flat: Vec<f32> = set
            .iter()
            .flat_map(|r| r.o.to_array().into_iter().chain(r.d.to_array()))
            .collect();
        let path = std::env::temp_dir().join(format!("lagrt-rays-{}.bin", std::process::id()));
        std::fs::write(&path, ray_bytes(&flat)).unwrap();
        let cfg = |rays| BenchConfig {
            rays,
            width: 16,
            height: 16,
            threads: 1,
            kernel: None,
        };
        let from_file = run(&mesh, &cfg(RaySource::File(path.clone()))).unwrap();
        let generated = run(&mesh, &cfg(RaySource::Set(RayKind::Incoherent))).unwrap();
        assert_eq!(from_file.rays, 256);
        assert_eq!(from_file.hits, generated.hits);
        assert_eq!(from_file.ray_set, "file");
        // A file is in the OBJ's coordinates: rays of a mesh recentred about a far origin
        // are written there and hit as in the recentred frame. Origins on a 2^-10 grid, so
        // both frames hold them exactly.
        let mut far = mesh.clone();
        far.origin = glam::DVec3::new(64.0, -32.0, 16.0);
        let write = |offset: glam::DVec3| {
            let flat: Vec<f32> = set
                .iter()
                .flat_map(|r| {
                    let o = (r.o * 1024.0).round() / 1024.0;
                    let o = (o.as_dvec3() + offset).as_vec3();
                    o.to_array().into_iter().chain(r.d.to_array())
                })
                .collect();
            std::fs::write(&path, ray_bytes(&flat)).unwrap();
        };
        write(glam::DVec3::ZERO);
        let local = run(&mesh, &cfg(RaySource::File(path.clone()))).unwrap();
        write(far.origin);
        let shifted = run(&far, &cfg(RaySource::File(path.clone()))).unwrap();
        assert!(local.hits > 0);
        assert_eq!(shifted.hits, local.hits);
        std::fs::write(&path, [0u8; 30]).unwrap();
        let e = run(&mesh, &cfg(RaySource::File(path.clone())))
            .unwrap_err()
            .to_string();
        std::fs::remove_file(&path).unwrap();
        assert!(
            e.starts_with(&path.display().to_string()) && e.contains("30 bytes"),
            "{e}"
        );
        // A ray file over the cap fails before it is read.
        std::fs::File::create(&path)
            .unwrap()
            .set_len(MAX_RAYS_BYTES + RAY_BYTES as u64)
            .unwrap();
        let e = read_rays(&path).unwrap_err().0;
        std::fs::remove_file(&path).unwrap();
        assert!(e.contains("bytes, more than"), "{e}");
    }
}
