//! Running an experiment: the job plan, warm-up and measured runs, the raw rows in
//! `runs.csv` (written after every job, so an interrupted run resumes), shards and merge.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::accuracy::{self, Reference};
use super::spec::{Experiment, MeshSpec, Output};
use super::tables;
use crate::error::{Error, Result};
use crate::flow::{self, AccelKind, RunConfig};
use crate::measure::{alloc, metrics};
use crate::mesh::{self, PolyMesh};
use crate::method::Method;
use crate::render::{image_io, Pass};

/// The file every measured run is appended to.
pub const RUNS_CSV: &str = "runs.csv";
/// The copy of the experiment file kept with the results, read by `merge`.
pub const EXPERIMENT_COPY: &str = "experiment.toml";

/// Which comparison a job belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Set {
    /// The measured runs at the experiment's image size.
    Main,
    /// The brute-force comparison: a BVH and a brute-force run at its own size.
    Baseline,
}

impl Set {
    pub fn as_str(self) -> &'static str {
        match self {
            Set::Main => "main",
            Set::Baseline => "baseline",
        }
    }
}

/// The name of an acceleration kind in rows and tables.
pub fn accel_name(a: AccelKind) -> &'static str {
    match a {
        AccelKind::Bvh => "bvh",
        AccelKind::BruteForce => "brute-force",
    }
}

/// One unit of work: a mesh rendered with a method, warm-up then measured runs.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    pub set: Set,
    /// Index into the experiment's meshes.
    pub mesh: usize,
    pub method: Method,
    pub accel: AccelKind,
    pub width: u32,
    pub height: u32,
    pub warmup: u32,
    pub repeats: u32,
}

impl Job {
    /// A short label for progress lines.
    pub fn label(&self, e: &Experiment) -> String {
        let mut s = format!("{} {}", e.meshes[self.mesh].name, self.method);
        if self.set == Set::Baseline {
            s.push_str(&format!(
                " [{} {}x{}]",
                accel_name(self.accel),
                self.width,
                self.height
            ));
        }
        s
    }

    /// True when `row` is a measured run of this job with the same settings.
    pub fn matches(&self, e: &Experiment, row: &Row) -> bool {
        row.set == self.set.as_str()
            && row.mesh == e.meshes[self.mesh].name
            && row.method == self.method.to_string()
            && row.accel == accel_name(self.accel)
            && row.width == self.width
            && row.height == self.height
            && row.repeats == self.repeats
            && row.warmup == self.warmup
            && row.spp == e.spp.get()
            && row.smooth_angle == e.smooth_angle.get()
    }
}

/// Every job of an experiment, in table order: per mesh, the methods, then the
/// brute-force comparison (BVH and brute force at its size). The plan depends on the
/// file only, so shards of the same file agree on it.
pub fn plan(e: &Experiment) -> Vec<Job> {
    let mut jobs = Vec::new();
    for mesh in 0..e.meshes.len() {
        for &method in &e.methods {
            jobs.push(Job {
                set: Set::Main,
                mesh,
                method,
                accel: AccelKind::Bvh,
                width: e.width,
                height: e.height,
                warmup: e.warmup,
                repeats: e.repeats,
            });
        }
        if let Some(b) = &e.brute_force {
            for &method in &b.methods {
                for accel in [AccelKind::Bvh, AccelKind::BruteForce] {
                    jobs.push(Job {
                        set: Set::Baseline,
                        mesh,
                        method,
                        accel,
                        width: b.width,
                        height: b.height,
                        warmup: b.warmup,
                        repeats: b.repeats,
                    });
                }
            }
        }
    }
    jobs
}

/// One measured run: a row of `runs.csv`. Every row carries the mesh, method, size,
/// threads, repeats, commit, date and machine, so any table can be regenerated from rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    pub experiment: String,
    /// `main` or `baseline` (the brute-force comparison).
    pub set: String,
    pub mesh: String,
    pub family: String,
    pub level: u32,
    /// The paper's mesh (1..=8) this one stands in for.
    pub paper_mesh: Option<u32>,
    /// Whether the mesh counts in averages over meshes.
    pub in_average: bool,
    pub source: String,
    pub method: String,
    /// Smooth angle, degrees (0: off, the paper's rule; absent in older files).
    #[serde(default)]
    pub smooth_angle: f32,
    /// `bvh` or `brute-force`.
    pub accel: String,
    /// Samples per pixel of the shaded image (absent in older files: 1).
    #[serde(default = "one_spp")]
    pub spp: u32,
    /// 1-based index of this measured run.
    pub repeat: u32,
    pub repeats: u32,
    pub warmup: u32,
    /// Faces of the mesh before the method.
    pub faces_in: usize,
    /// Faces and triangles after the method (subdivision multiplies them).
    pub faces: usize,
    pub triangles: usize,
    pub vertices: usize,
    pub width: u32,
    pub height: u32,
    pub threads: usize,
    pub prepare_ms: f64,
    pub bvh_ms: f64,
    pub render_ms: f64,
    pub total_ms: f64,
    pub rays_primary: u64,
    pub rays_shadow: u64,
    pub rays_reflection: u64,
    pub triangle_tests: u64,
    pub box_tests: u64,
    pub heap_peak_bytes: usize,
    pub heap_retained_bytes: usize,
    /// Peak resident set of the process so far (Linux VmHWM), after this run.
    pub peak_rss_bytes: Option<u64>,
    /// Smoothness number of the shaded image (see `measure::metrics::smoothness`).
    pub smoothness: Option<f64>,
    /// Smoothness number of the analytic surface's image of the same scene.
    pub ref_smoothness: Option<f64>,
    /// Angular error of the shading normals against the analytic normals, degrees.
    pub angle_mean_deg: Option<f64>,
    pub angle_p95_deg: Option<f64>,
    pub angle_max_deg: Option<f64>,
    pub angle_pixels: Option<usize>,
    /// Image error against the analytic render (display values in [0, 1]).
    pub rmse: Option<f64>,
    pub psnr_db: Option<f64>,
    pub commit: String,
    /// UTC, ISO 8601.
    pub date: String,
    pub cpu: String,
    pub cores: usize,
}

fn one_spp() -> u32 {
    1
}

/// The machine and code a run was measured on.
#[derive(Debug, Clone)]
pub struct Provenance {
    pub commit: String,
    pub cpu: String,
    pub cores: usize,
}

impl Provenance {
    /// The commit of the repository holding `dir` (`git rev-parse --short HEAD`, or
    /// "unknown"), the CPU model and the core count.
    pub fn detect(dir: &Path) -> Provenance {
        let dir = if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        };
        let commit = std::process::Command::new("git")
            .arg("-C")
            .arg(dir)
            .args(["rev-parse", "--short", "HEAD"])
            .stderr(std::process::Stdio::null())
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
            .filter(|s| !s.is_empty())
            .unwrap_or_else(|| "unknown".into());
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|t| {
                t.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split_once(':'))
                    .map(|(_, v)| v.trim().to_string())
            })
            .unwrap_or_else(|| "unknown".into());
        let cores = std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1);
        Provenance { commit, cpu, cores }
    }
}

/// The current time in UTC as ISO 8601 (`2026-12-14T19:30:00Z`), from the system clock.
pub fn utc_now() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    utc_iso8601(secs)
}

/// Seconds since 1970-01-01T00:00:00Z as ISO 8601 (Howard Hinnant's civil-from-days).
pub fn utc_iso8601(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

/// `--shard K/N`: run every N-th job, starting at the K-th (1-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub k: usize,
    pub n: usize,
}

impl std::str::FromStr for Shard {
    type Err = Error;
    fn from_str(s: &str) -> Result<Shard> {
        let bad = || Error::new(format!("shard '{s}' must be K/N with 1 <= K <= N"));
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (k, n): (usize, usize) = (
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if k == 0 || k > n {
            return Err(bad());
        }
        Ok(Shard { k, n })
    }
}

impl Shard {
    /// True when job `i` (0-based, in plan order) belongs to this shard.
    pub fn includes(&self, i: usize) -> bool {
        i % self.n == self.k - 1
    }
}

/// What the runner reports while it works.
#[derive(Debug, Clone)]
pub enum Event {
    /// The run starts: jobs of this shard, and how many are already in `runs.csv`.
    Start { jobs: usize, done: usize },
    /// One run of a job finished (`warmup` runs are not measured).
    Run {
        job: usize,
        jobs: usize,
        label: String,
        run: u32,
        runs: u32,
        warmup: bool,
        total_ms: f64,
        eta_s: Option<f64>,
    },
    /// A job finished and its rows are in `runs.csv`.
    JobDone {
        job: usize,
        jobs: usize,
        label: String,
        median_total_ms: f64,
        elapsed_s: f64,
        eta_s: Option<f64>,
    },
    /// A job was not run: already done, over a face limit.
    Skipped {
        job: usize,
        jobs: usize,
        label: String,
        why: String,
    },
    /// A job failed (for example, a method this build lacks); the others go on.
    Failed {
        job: usize,
        jobs: usize,
        label: String,
        error: String,
    },
    /// The tables, images and plots were written.
    Wrote { files: Vec<PathBuf> },
}

/// What a run of an experiment did.
#[derive(Debug, Clone, Default)]
pub struct Summary {
    /// Jobs run now, skipped as done before, skipped for a limit, failed.
    pub ran: usize,
    pub already_done: usize,
    pub limited: usize,
    pub failures: Vec<String>,
    pub cancelled: bool,
    pub files: Vec<PathBuf>,
}

/// Read the rows of a `runs.csv` (none when the file does not exist).
pub fn read_rows(path: &Path) -> Result<Vec<Row>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let mut r =
        csv::Reader::from_path(path).map_err(|e| Error::new(format!("{}: {e}", path.display())))?;
    r.deserialize()
        .map(|row| row.map_err(|e| Error::new(format!("{}: {e}", path.display()))))
        .collect()
}

/// Write rows to `path` through a temporary file renamed into place (synced first), so
/// the file is always either the old or the new complete table.
pub fn write_rows(path: &Path, rows: &[Row]) -> Result<()> {
    let shown = path.display();
    let tmp = tmp_path(path);
    let io = |e: std::io::Error| Error::new(format!("{shown}: {e}"));
    {
        let file = std::fs::File::create(&tmp).map_err(io)?;
        let mut w = csv::Writer::from_writer(std::io::BufWriter::new(file));
        for r in rows {
            w.serialize(r)
                .map_err(|e| Error::new(format!("{shown}: {e}")))?;
        }
        if rows.is_empty() {
            // Keep the header even without rows.
            drop(w);
            let mut f = std::fs::File::create(&tmp).map_err(io)?;
            writeln!(f, "{}", row_header().join(",")).map_err(io)?;
            f.sync_all().map_err(io)?;
        } else {
            let file = w
                .into_inner()
                .map_err(|e| Error::new(format!("{shown}: {e}")))?
                .into_inner()
                .map_err(|e| Error::new(format!("{shown}: {e}")))?;
            file.sync_all().map_err(io)?;
        }
    }
    std::fs::rename(&tmp, path).map_err(io)
}

/// The column names of `runs.csv`.
pub fn row_header() -> Vec<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let _ = w.serialize(Row::example());
    let bytes = w.into_inner().unwrap_or_default();
    let text = String::from_utf8_lossy(&bytes);
    text.lines()
        .next()
        .unwrap_or("")
        .split(',')
        .map(String::from)
        .collect()
}

impl Row {
    fn example() -> Row {
        Row {
            experiment: String::new(),
            set: String::new(),
            mesh: String::new(),
            family: String::new(),
            level: 0,
            paper_mesh: None,
            in_average: true,
            source: String::new(),
            method: String::new(),
            smooth_angle: 0.0,
            accel: String::new(),
            spp: 1,
            repeat: 0,
            repeats: 0,
            warmup: 0,
            faces_in: 0,
            faces: 0,
            triangles: 0,
            vertices: 0,
            width: 0,
            height: 0,
            threads: 0,
            prepare_ms: 0.0,
            bvh_ms: 0.0,
            render_ms: 0.0,
            total_ms: 0.0,
            rays_primary: 0,
            rays_shadow: 0,
            rays_reflection: 0,
            triangle_tests: 0,
            box_tests: 0,
            heap_peak_bytes: 0,
            heap_retained_bytes: 0,
            peak_rss_bytes: None,
            smoothness: None,
            ref_smoothness: None,
            angle_mean_deg: None,
            angle_p95_deg: None,
            angle_max_deg: None,
            angle_pixels: None,
            rmse: None,
            psnr_db: None,
            commit: String::new(),
            date: String::new(),
            cpu: String::new(),
            cores: 0,
        }
    }
}

/// `path` with `.tmp` appended to its name.
pub fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Write `bytes` to `path` through a temporary file renamed into place.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = tmp_path(path);
    let io = |e: std::io::Error| Error::new(format!("{}: {e}", path.display()));
    std::fs::write(&tmp, bytes).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

/// A file-name-safe form of a mesh or method name.
pub fn file_safe(s: &str) -> String {
    let s: String = s
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '+' | '.' | '_') {
                c
            } else {
                '-'
            }
        })
        .collect();
    s.trim_matches('.').to_string()
}

/// The image file of a mesh and method, relative to the output folder.
pub fn image_path(mesh: &str, method: &str) -> PathBuf {
    Path::new("images").join(format!("{}__{}.png", file_safe(mesh), file_safe(method)))
}

/// Load a mesh of the experiment, applying its `pre` subdivision.
pub fn load_mesh(e: &Experiment, m: &MeshSpec) -> Result<PolyMesh> {
    let mut mesh = mesh::load(&e.mesh_source(&m.source))
        .map_err(|err| Error::new(format!("mesh '{}': {err}", m.name)))?;
    if let Some(pre) = m.pre {
        let p = crate::smoothing::prepare(&mesh, pre)
            .map_err(|err| Error::new(format!("mesh '{}': pre = {pre}: {err}", m.name)))?;
        let faces: Vec<Vec<u32>> = p.mesh.tris.iter().map(|t| t.to_vec()).collect();
        let mut sub = PolyMesh::from_faces(mesh.name.clone(), p.mesh.positions.clone(), &faces);
        sub.origin = mesh.origin;
        sub.materials = mesh.materials.clone();
        sub.face_materials = p
            .mesh
            .tri_face
            .iter()
            .map(|&f| p.mesh.face_materials.get(f as usize).copied().unwrap_or(0))
            .collect();
        if sub.face_materials.iter().all(|&m| m == 0) {
            sub.face_materials.clear();
        }
        mesh = sub;
    }
    mesh.name = m.name.clone();
    Ok(mesh)
}

/// Options of [`run`] besides the experiment.
#[derive(Default)]
pub struct RunOptions<'a> {
    /// Default: `results/<stem>`.
    pub out_dir: Option<PathBuf>,
    pub shard: Option<Shard>,
    pub progress: Option<&'a dyn Fn(&Event)>,
    /// Checked between runs; set it to stop after the current run (finished jobs stay in
    /// `runs.csv`, so a rerun resumes).
    pub cancel: Option<&'a AtomicBool>,
}

/// Read an experiment file and run it: see [`run`].
pub fn run_file(
    path: &Path,
    out_dir: Option<&Path>,
    shard: Option<Shard>,
    progress: Option<&dyn Fn(&Event)>,
) -> Result<Summary> {
    let e = Experiment::load(path)?;
    run(
        &e,
        &RunOptions {
            out_dir: out_dir.map(Path::to_path_buf),
            shard,
            progress,
            cancel: None,
        },
    )
}

/// The default output folder of an experiment: `results/<stem>`.
pub fn default_out_dir(e: &Experiment) -> PathBuf {
    Path::new("results").join(&e.stem)
}

/// Run the jobs of `e` (of one shard) not yet in `runs.csv`, appending each finished job's
/// rows, then write every table, image and plot from all rows.
pub fn run(e: &Experiment, opts: &RunOptions) -> Result<Summary> {
    let out = opts.out_dir.clone().unwrap_or_else(|| default_out_dir(e));
    std::fs::create_dir_all(out.join("images"))
        .map_err(|err| Error::new(format!("{}: {err}", out.display())))?;
    write_atomic(&out.join(EXPERIMENT_COPY), e.text.as_bytes())?;
    let runs_path = out.join(RUNS_CSV);
    let mut rows = read_rows(&runs_path)?;
    let prov = Provenance::detect(&e.base_dir);
    let emit = |ev: Event| {
        if let Some(p) = opts.progress {
            p(&ev)
        }
    };
    let all = plan(e);
    let mine: Vec<&Job> = all
        .iter()
        .enumerate()
        .filter(|(i, _)| opts.shard.is_none_or(|s| s.includes(*i)))
        .map(|(_, j)| j)
        .collect();
    let is_done = |rows: &[Row], job: &Job| {
        rows.iter().filter(|r| job.matches(e, r)).count() >= job.repeats as usize
    };
    let done_before = mine.iter().filter(|j| is_done(&rows, j)).count();
    emit(Event::Start {
        jobs: mine.len(),
        done: done_before,
    });
    let mut summary = Summary::default();
    let mut cache: Option<(
        usize,
        std::result::Result<PolyMesh, String>,
        Option<Reference>,
    )> = None;
    let start = Instant::now();
    let to_run = mine.len() - done_before;
    let mut finished = 0usize;
    let eta = |finished: usize, frac: f64| -> Option<f64> {
        let progress = finished as f64 + frac;
        (progress > 0.0)
            .then(|| start.elapsed().as_secs_f64() / progress * (to_run as f64 - progress).max(0.0))
    };
    for (idx, job) in mine.iter().enumerate() {
        let n = idx + 1;
        let label = job.label(e);
        if opts.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            summary.cancelled = true;
            break;
        }
        if is_done(&rows, job) {
            summary.already_done += 1;
            emit(Event::Skipped {
                job: n,
                jobs: mine.len(),
                label,
                why: "already in runs.csv".into(),
            });
            continue;
        }
        let spec = &e.meshes[job.mesh];
        if cache.as_ref().is_none_or(|c| c.0 != job.mesh) {
            // Free the previous mesh before loading the next.
            drop(cache.take());
            let loaded = load_mesh(e, spec).map_err(|err| err.0);
            cache = Some((job.mesh, loaded, None));
        }
        let Some((_, loaded, reference)) = cache.as_mut() else {
            continue;
        };
        let mesh = match loaded {
            Ok(m) => &*m,
            Err(err) => {
                summary.failures.push(format!("{label}: {err}"));
                emit(Event::Failed {
                    job: n,
                    jobs: mine.len(),
                    label,
                    error: err.clone(),
                });
                continue;
            }
        };
        let faces_in = mesh.face_count();
        let limit = e
            .max_faces
            .iter()
            .find(|(m, _)| *m == job.method)
            .map(|&(_, n)| n);
        // The baseline's BVH runs are there to compare with its brute-force runs, so the
        // limit applies to both.
        let brute_limit = (job.set == Set::Baseline)
            .then(|| e.brute_force.as_ref().and_then(|b| b.max_faces))
            .flatten();
        if let Some((key, max)) = limit
            .map(|l| ("max_faces", l))
            .filter(|(_, l)| faces_in > *l)
            .or(brute_limit
                .map(|l| ("brute_force_max_faces", l))
                .filter(|(_, l)| faces_in > *l))
        {
            summary.limited += 1;
            emit(Event::Skipped {
                job: n,
                jobs: mine.len(),
                label,
                why: format!("{faces_in} faces > {key} {max}"),
            });
            continue;
        }
        let result = run_job(
            e,
            job,
            spec,
            mesh,
            reference,
            &prov,
            opts,
            &|run, runs, warm, ms| {
                emit(Event::Run {
                    job: n,
                    jobs: mine.len(),
                    label: label.clone(),
                    run,
                    runs,
                    warmup: warm,
                    total_ms: ms,
                    eta_s: eta(finished, run as f64 / runs as f64),
                })
            },
        );
        match result {
            Ok(Some(new_rows)) => {
                let mut totals: Vec<f64> = new_rows.iter().map(|r| r.total_ms).collect();
                rows.retain(|r| !job.matches(e, r));
                rows.extend(new_rows);
                write_rows(&runs_path, &rows)?;
                finished += 1;
                summary.ran += 1;
                emit(Event::JobDone {
                    job: n,
                    jobs: mine.len(),
                    label,
                    median_total_ms: tables::median(&mut totals).unwrap_or(0.0),
                    elapsed_s: start.elapsed().as_secs_f64(),
                    eta_s: eta(finished, 0.0),
                });
            }
            Ok(None) => {
                summary.cancelled = true;
                break;
            }
            Err(err) => {
                summary.failures.push(format!("{label}: {err}"));
                emit(Event::Failed {
                    job: n,
                    jobs: mine.len(),
                    label,
                    error: err.0,
                });
            }
        }
    }
    drop(cache);
    summary.files = tables::write_all(e, &rows, &out)?;
    emit(Event::Wrote {
        files: summary.files.clone(),
    });
    Ok(summary)
}

/// Warm-up and measured runs of one job; `None` when cancelled.
#[allow(clippy::too_many_arguments)]
fn run_job(
    e: &Experiment,
    job: &Job,
    spec: &MeshSpec,
    mesh: &PolyMesh,
    reference: &mut Option<Reference>,
    prov: &Provenance,
    opts: &RunOptions,
    on_run: &dyn Fn(u32, u32, bool, f64),
) -> Result<Option<Vec<Row>>> {
    let cfg = RunConfig {
        method: Some(job.method),
        scene: e.scene.clone(),
        size: Some((job.width, job.height)),
        threads: e.threads,
        pass: Pass::Shaded,
        accel: job.accel,
        spp: e.spp,
        smooth_angle: e.smooth_angle,
    };
    let runs = job.warmup + job.repeats;
    let mut rows = Vec::with_capacity(job.repeats as usize);
    let mut last = None;
    for i in 0..runs {
        if opts.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            return Ok(None);
        }
        let out = flow::run(mesh, &cfg, None, opts.cancel)?;
        if out.record.cancelled {
            return Ok(None);
        }
        let warm = i < job.warmup;
        on_run(i + 1, runs, warm, out.record.total_ms);
        if warm {
            continue;
        }
        let r = &out.record;
        rows.push(Row {
            experiment: e.stem.clone(),
            set: job.set.as_str().into(),
            mesh: spec.name.clone(),
            family: spec.family.clone(),
            level: spec.level,
            paper_mesh: spec.paper,
            in_average: spec.average,
            source: match spec.pre {
                Some(p) => format!("{} pre {p}", spec.source),
                None => spec.source.clone(),
            },
            method: job.method.to_string(),
            smooth_angle: r.smooth_angle,
            accel: accel_name(job.accel).into(),
            spp: r.spp,
            repeat: i + 1 - job.warmup,
            repeats: job.repeats,
            warmup: job.warmup,
            faces_in: mesh.face_count(),
            faces: r.faces,
            triangles: r.triangles,
            vertices: r.vertices,
            width: r.width,
            height: r.height,
            threads: r.threads,
            prepare_ms: r.prepare_ms,
            bvh_ms: r.bvh_ms,
            render_ms: r.render_ms,
            total_ms: r.total_ms,
            rays_primary: r.rays_primary,
            rays_shadow: r.rays_shadow,
            rays_reflection: r.rays_reflection,
            triangle_tests: r.triangle_tests,
            box_tests: r.box_tests,
            heap_peak_bytes: r.heap_peak_bytes,
            heap_retained_bytes: r.heap_retained_bytes,
            peak_rss_bytes: alloc::peak_rss(),
            smoothness: None,
            ref_smoothness: None,
            angle_mean_deg: None,
            angle_p95_deg: None,
            angle_max_deg: None,
            angle_pixels: None,
            rmse: None,
            psnr_db: None,
            commit: prov.commit.clone(),
            date: utc_now(),
            cpu: prov.cpu.clone(),
            cores: prov.cores,
        });
        last = Some(out.frame);
    }
    let Some(frame) = last else {
        return Ok(Some(rows));
    };
    // Image measures: deterministic, so computed once and written on every row.
    let smooth = metrics::smoothness(&frame);
    let mut acc = None;
    if e.accuracy && job.set == Set::Main && mesh.analytic.is_some() {
        if reference.is_none() {
            *reference = Some(accuracy::reference(
                mesh,
                &e.scene,
                (job.width, job.height),
                e.threads,
                e.spp,
            )?);
        }
        if let Some(r) = reference.as_ref() {
            let normals = flow::run(
                mesh,
                &RunConfig {
                    pass: Pass::Normal,
                    ..cfg.clone()
                },
                None,
                opts.cancel,
            )?;
            acc = Some((accuracy::compare(&frame, &normals.frame, r), r.smoothness));
        }
    }
    for row in &mut rows {
        row.smoothness = smooth;
        if let Some((a, ref_smooth)) = acc {
            row.ref_smoothness = ref_smooth;
            row.angle_mean_deg = a.angle.map(|x| x.mean_deg);
            row.angle_p95_deg = a.angle.map(|x| x.p95_deg);
            row.angle_max_deg = a.angle.map(|x| x.max_deg);
            row.angle_pixels = a.angle.map(|x| x.pixels);
            row.rmse = a.rmse;
            row.psnr_db = a.psnr_db;
        }
    }
    if e.writes(Output::Images) && job.set == Set::Main {
        let out = opts.out_dir.clone().unwrap_or_else(|| default_out_dir(e));
        let path = out.join(image_path(&spec.name, &job.method.to_string()));
        image_io::write(&frame, Pass::Shaded, &path)?;
    }
    Ok(Some(rows))
}

/// Join the results of shards of one experiment: the union of their `runs.csv` rows (a
/// run present in several shards is kept once), their images, then every table, image and
/// plot regenerated from the rows, exactly as a single run writes them.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<Vec<PathBuf>> {
    let first = dirs
        .first()
        .ok_or_else(|| Error::new("merge: name at least one results folder"))?;
    let read = |d: &Path| {
        let p = d.join(EXPERIMENT_COPY);
        std::fs::read_to_string(&p).map_err(|err| {
            Error::new(format!(
                "{}: {err} (is it a folder `lagrt experiment` wrote?)",
                p.display()
            ))
        })
    };
    let text = read(first)?;
    for d in &dirs[1..] {
        if read(d)? != text {
            return Err(Error::new(format!(
                "{}: ran a different experiment file than {}",
                d.display(),
                first.display()
            )));
        }
    }
    let stem = rows_stem(first).unwrap_or_else(|| {
        first
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "experiment".into())
    });
    let e = Experiment::parse_for_tables(&text, &stem)?;
    let jobs = plan(&e);
    let mut rows: Vec<Row> = Vec::new();
    for d in dirs {
        for r in read_rows(&d.join(RUNS_CSV))? {
            let dup = rows.iter().any(|o| {
                o.set == r.set
                    && o.mesh == r.mesh
                    && o.method == r.method
                    && o.accel == r.accel
                    && o.width == r.width
                    && o.height == r.height
                    && o.repeat == r.repeat
            });
            if !dup {
                rows.push(r);
            }
        }
    }
    // Plan order, then repeat: the order a single run appends them in.
    let order = |r: &Row| {
        (
            jobs.iter()
                .position(|j| j.matches(&e, r))
                .unwrap_or(usize::MAX),
            r.repeat,
        )
    };
    rows.sort_by_key(order);
    let img = out.join("images");
    std::fs::create_dir_all(&img).map_err(|err| Error::new(format!("{}: {err}", img.display())))?;
    for d in dirs {
        let src = d.join("images");
        let Ok(entries) = std::fs::read_dir(&src) else {
            continue;
        };
        for entry in entries.flatten() {
            let p = entry.path();
            if p.extension().is_some_and(|x| x == "png") && d != out {
                let to = img.join(entry.file_name());
                std::fs::copy(&p, &to)
                    .map_err(|err| Error::new(format!("{}: {err}", to.display())))?;
            }
        }
    }
    write_atomic(&out.join(EXPERIMENT_COPY), text.as_bytes())?;
    write_rows(&out.join(RUNS_CSV), &rows)?;
    tables::write_all(&e, &rows, out)
}

fn rows_stem(dir: &Path) -> Option<String> {
    read_rows(&dir.join(RUNS_CSV))
        .ok()?
        .first()
        .map(|r| r.experiment.clone())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_are_iso_utc() {
        assert_eq!(utc_iso8601(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc_iso8601(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(utc_iso8601(1_797_283_845), "2026-12-14T21:30:45Z");
    }

    #[test]
    fn shards_partition_the_plan() {
        let s: Shard = "2/3".parse().unwrap();
        assert_eq!(
            (0..7).filter(|&i| s.includes(i)).collect::<Vec<_>>(),
            [1, 4]
        );
        assert!("0/2".parse::<Shard>().is_err());
        assert!("3/2".parse::<Shard>().is_err());
        assert!("x".parse::<Shard>().is_err());
    }

    #[test]
    fn file_names_are_safe() {
        assert_eq!(
            image_path("builtin:uv-sphere:16x12", "catmull-clark:2+phong"),
            Path::new("images/builtin-uv-sphere-16x12__catmull-clark-2+phong.png")
        );
    }
}
