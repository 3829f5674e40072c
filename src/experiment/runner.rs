//! Running an experiment: the job plan, warm-up and measured runs, the raw rows in
//! `runs.csv` (written after every job, so an interrupted run resumes), shards and merge.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::process::{self, ImageMeasures, MeasureJob};
use super::spec::{Experiment, MeshSpec, Output};
use super::tables;
use crate::error::{Error, Result};
use crate::flow::{AccelKind, RunRecord};
use crate::measure::record;
use crate::mesh::{self, PolyMesh};
use crate::method::Method;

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
    /// A further set of the file (`[[sets]]`): index into [`Experiment::sets`].
    Extra(usize),
}

impl Set {
    /// The name in `runs.csv`'s `set` column.
    pub fn name(self, e: &Experiment) -> &str {
        match self {
            Set::Main => "main",
            Set::Baseline => "baseline",
            Set::Extra(i) => &e.sets[i].name,
        }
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
        match self.set {
            Set::Main => {}
            Set::Baseline => s.push_str(&format!(
                " [{} {}x{}]",
                self.accel.name(),
                self.width,
                self.height
            )),
            Set::Extra(i) => s.push_str(&format!(
                " [{} {}x{}]",
                e.sets[i].name, self.width, self.height
            )),
        }
        s
    }

    /// True when `row` is a run of this job (by set, mesh, method, accelerator and size;
    /// the runner also checks the identity, [`job_id`]).
    pub fn same_job(&self, e: &Experiment, row: &Row) -> bool {
        row.context.set == self.set.name(e)
            && row.record.mesh == e.meshes[self.mesh].name
            && row.record.method == self.method.to_string()
            && row.record.accel == self.accel.name()
            && row.record.width == self.width
            && row.record.height == self.height
    }

    /// True when `row` is one of this job's measured runs (a repeat it asks for, with the
    /// experiment's samples per pixel and smooth angle, which change every image).
    pub fn matches(&self, e: &Experiment, row: &Row) -> bool {
        self.same_job(e, row)
            && (1..=self.repeats).contains(&row.context.repeat)
            && row.record.spp == e.spp.get()
            && row.record.smooth_angle == e.smooth_angle.get()
    }
}

/// Every job of an experiment, in table order: per mesh, the methods, then the
/// brute-force comparison (BVH and brute force at its size), then the further sets that
/// run on the mesh (per size, the set's methods). The plan depends on the file only, so
/// shards of the same file agree on it.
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
        for (i, set) in e.sets.iter().enumerate() {
            if !set.meshes.contains(&mesh) {
                continue;
            }
            for &(width, height) in &set.sizes {
                for &method in &set.methods {
                    jobs.push(Job {
                        set: Set::Extra(i),
                        mesh,
                        method,
                        accel: AccelKind::Bvh,
                        width,
                        height,
                        warmup: set.warmup,
                        repeats: set.repeats,
                    });
                }
            }
        }
    }
    jobs
}

/// True when `job`'s runs measure errors against the true surface: an accuracy
/// experiment, a mesh with one, and not the brute-force comparison.
pub fn measures_accuracy(e: &Experiment, job: &Job, mesh: &PolyMesh) -> bool {
    e.accuracy && job.set != Set::Baseline && mesh.analytic.is_some()
}

/// One measured run: a row of `runs.csv`. The job's context (experiment, set, mesh
/// metadata, repeat, identity and global order), then the run's [`RunRecord`] as it is,
/// then the job's image measures: the CSV and `--stats json` share the record's columns
/// because they are written from the one type. The parts are written as one tuple and
/// read back by column name, part by part ([`read_rows`]): the csv crate cannot nest
/// structs in a row.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Row {
    pub context: RunContext,
    pub record: RunRecord,
    pub image: ImageMeasures,
}

/// Where a row's run sits: the columns of `runs.csv` before the record's.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RunContext {
    pub experiment: String,
    /// `main` or `baseline` (the brute-force comparison).
    pub set: String,
    /// The job's identity: a hash of everything that changes its result (see
    /// [`job_id`]). Rows of an edited job no longer match and are measured again.
    #[serde(default)]
    pub job_id: String,
    /// Hash of the mesh's content after any `pre` step.
    #[serde(default)]
    pub mesh_hash: String,
    /// Position of this run in the order the runs of this folder were measured (1-based):
    /// each round of repeats visits every job of a set, every mesh and method.
    #[serde(default)]
    pub seq: u64,
    pub family: String,
    pub level: u32,
    /// The paper's mesh (1..=8) this one stands in for.
    pub paper_mesh: Option<u32>,
    /// Whether the mesh counts in averages over meshes.
    pub in_average: bool,
    pub source: String,
    /// 1-based index of this measured run.
    pub repeat: u32,
    pub repeats: u32,
    pub warmup: u32,
    /// Faces of the mesh before the method.
    pub faces_in: usize,
}

/// Where a row's run sits: its job, identity, repeat and order.
pub struct Placement<'a> {
    pub e: &'a Experiment,
    pub job: &'a Job,
    pub faces_in: usize,
    pub job_id: &'a str,
    pub mesh_hash: &'a str,
    pub repeat: u32,
    pub seq: u64,
}

impl Row {
    /// The row of one measured run: its place, the record (named after the experiment's
    /// mesh and method), the job's image measures.
    pub fn new(c: &Placement, r: &RunRecord, image: &ImageMeasures) -> Row {
        let spec = &c.e.meshes[c.job.mesh];
        Row {
            context: RunContext {
                experiment: c.e.stem.clone(),
                set: c.job.set.name(c.e).into(),
                job_id: c.job_id.into(),
                mesh_hash: c.mesh_hash.into(),
                seq: c.seq,
                family: spec.family.clone(),
                level: spec.level,
                paper_mesh: spec.paper,
                in_average: spec.average,
                source: match spec.pre {
                    Some(p) => format!("{} pre {p}", spec.source),
                    None => spec.source.clone(),
                },
                repeat: c.repeat,
                repeats: c.job.repeats,
                warmup: c.job.warmup,
                faces_in: c.faces_in,
            },
            record: RunRecord {
                mesh: spec.name.clone(),
                method: c.job.method.to_string(),
                ..r.clone()
            },
            image: *image,
        }
    }

    /// The parts in column order, as they are written.
    fn columns(&self) -> (&RunContext, &RunRecord, &ImageMeasures) {
        (&self.context, &self.record, &self.image)
    }
}

/// The column names of `runs.csv`.
pub fn row_header() -> Vec<String> {
    record::header_of(&Row::default().columns())
}

/// Read the rows of a `runs.csv` (none when the file does not exist; a torn last line,
/// left by a kill while appending, is dropped).
pub fn read_rows(path: &Path) -> Result<Vec<Row>> {
    record::read_csv_with(path, |rec, header| {
        Ok(Row {
            context: rec.deserialize(Some(header))?,
            record: rec.deserialize(Some(header))?,
            image: rec.deserialize(Some(header))?,
        })
    })
}

/// Write rows to `path` atomically (the old or the new complete table, never half).
pub fn write_rows(path: &Path, rows: &[Row]) -> Result<()> {
    let columns: Vec<_> = rows.iter().map(Row::columns).collect();
    record::write_atomic(path, &record::csv_text(&columns, &row_header())?)
}

/// FNV-1a over `bytes`, continuing from `h`: a hash that is the same in every build and on
/// every machine, so identities written on one resume on another.
fn fnv1a(h: u64, bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .fold(h, |h, &b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
}

const FNV_START: u64 = 0xcbf2_9ce4_8422_2325;

/// A hash of a mesh's content: positions, origin, faces, materials and analytic surface.
pub fn mesh_hash(m: &PolyMesh) -> String {
    let mut h = FNV_START;
    for p in &m.positions {
        for c in p.to_array() {
            h = fnv1a(h, &c.to_bits().to_le_bytes());
        }
    }
    for v in m
        .face_starts
        .iter()
        .chain(&m.indices)
        .chain(&m.face_materials)
    {
        h = fnv1a(h, &v.to_le_bytes());
    }
    let small = format!("{:?} {:?} {:?}", m.origin, m.materials, m.analytic);
    format!("{:016x}", fnv1a(h, small.as_bytes()))
}

/// The identity of `job` on a mesh of content hash `mesh_hash`: everything that changes
/// its result, that is the mesh (name and content), method, the scene as resolved against
/// the mesh, image size, samples per pixel, smooth angle, threads, accelerator, set and
/// the passes measured.
pub fn job_id(e: &Experiment, job: &Job, mesh: &PolyMesh, mesh_hash: &str) -> Result<String> {
    let mut scene =
        e.scene_of(job.set)
            .resolve(&mesh.view_bounds(), mesh.origin, &mesh.materials)?;
    (scene.width, scene.height) = (job.width, job.height);
    let passes = if measures_accuracy(e, job, mesh) {
        "shaded+gbuffer+reference+surface-samples"
    } else {
        "shaded"
    };
    let key = format!(
        "{}|{mesh_hash}|{}|{scene:?}|{}x{}|spp {}|smooth {}|{}|{}|{}|{passes}",
        e.meshes[job.mesh].name,
        job.method,
        job.width,
        job.height,
        e.spp.get(),
        e.smooth_angle.get(),
        e.threads,
        job.accel.name(),
        job.set.name(e)
    );
    Ok(format!("{:016x}", fnv1a(FNV_START, key.as_bytes())))
}

pub use crate::measure::record::{utc_iso8601, utc_now, Provenance};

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
        // Still an approximation of the same surface: the accuracy measures need it.
        sub.analytic = mesh.analytic;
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
    /// Checked while a run measures; set it to stop (the run in flight is killed, the
    /// finished runs stay in `runs.csv`, so a rerun resumes).
    pub cancel: Option<&'a AtomicBool>,
    /// The lagrt binary that measures each run (`lagrt measure`); default: this process's
    /// own executable.
    pub exe: Option<PathBuf>,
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
            exe: None,
        },
    )
}

/// The default output folder of an experiment: `results/<stem>`.
pub fn default_out_dir(e: &Experiment) -> PathBuf {
    Path::new("results").join(&e.stem)
}

/// Run the jobs of `e` (of one shard) whose runs are not yet in `runs.csv`, each run in a
/// process of its own, then write every table, image and plot from all rows.
///
/// The runs of a set go round-robin over all its jobs, every mesh and method (warm-up
/// rounds first): m1 flat, m1 phong, ..., m2 flat, ..., then m1 flat again, so a burst of
/// outside load spreads over all methods instead of landing on one, and a job's repeats
/// spread over the whole set's time: a slow drift of the machine shows in the spread of
/// its repeats, and so in its intervals, instead of shifting the whole job. Every run's row is appended to `runs.csv` and synced as soon as it is
/// measured, so a kill loses at most the run in flight and a rerun measures only what is
/// missing, by identity ([`job_id`]): edit a job's scene or mesh and only it runs again.
pub fn run(e: &Experiment, opts: &RunOptions) -> Result<Summary> {
    let out = opts.out_dir.clone().unwrap_or_else(|| default_out_dir(e));
    let images = out.join("images");
    std::fs::create_dir_all(&images).map_err(|err| {
        Error::new(format!(
            "{}: cannot create the output folder: {err}",
            images.display()
        ))
    })?;
    record::write_atomic(&out.join(EXPERIMENT_COPY), e.text.as_bytes())?;
    let runs_path = out.join(RUNS_CSV);
    let header = row_header();
    let mut rows = read_rows(&runs_path)?;
    let measurer = process::Measurer::new(opts.exe.as_deref())?;
    let emit = |ev: Event| {
        if let Some(p) = opts.progress {
            p(&ev)
        }
    };
    let all = plan(e);
    let mine: Vec<usize> = (0..all.len())
        .filter(|i| opts.shard.is_none_or(|s| s.includes(*i)))
        .collect();
    let has_rows = |rows: &[Row], job: &Job| {
        rows.iter().filter(|r| job.matches(e, r)).count() >= job.repeats as usize
    };
    emit(Event::Start {
        jobs: mine.len(),
        done: mine.iter().filter(|&&i| has_rows(&rows, &all[i])).count(),
    });
    let mut summary = Summary::default();
    let mut seq = rows.iter().map(|r| r.context.seq).max().unwrap_or(0);
    // Identities of this run's jobs, to drop rows they supersede.
    let mut current: Vec<(usize, String)> = Vec::new();
    let start = Instant::now();
    let (mut runs_done, mut runs_left) = (0usize, 0usize);
    let eta = |done: usize, left: usize| -> Option<f64> {
        (done > 0).then(|| start.elapsed().as_secs_f64() / done as f64 * left as f64)
    };
    // Position of a plan index among this shard's jobs, 1-based, for progress lines.
    let nth = |i: usize| mine.iter().position(|&j| j == i).map_or(0, |p| p + 1);
    let jobs_n = mine.len();
    let mut todo: Vec<Pending> = Vec::new();
    for mesh_index in 0..e.meshes.len() {
        let of_mesh: Vec<usize> = mine
            .iter()
            .copied()
            .filter(|&i| all[i].mesh == mesh_index)
            .collect();
        if of_mesh.is_empty() {
            continue;
        }
        if opts.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            summary.cancelled = true;
            break;
        }
        let spec = &e.meshes[mesh_index];
        let mesh = match load_mesh(e, spec) {
            Ok(m) => m,
            Err(err) => {
                for &i in &of_mesh {
                    let label = all[i].label(e);
                    summary.failures.push(format!("{label}: {err}"));
                    emit(Event::Failed {
                        job: nth(i),
                        jobs: jobs_n,
                        label,
                        error: err.0.clone(),
                    });
                }
                continue;
            }
        };
        let hash = mesh_hash(&mesh);
        let faces_in = mesh.face_count();
        for &i in &of_mesh {
            let job = &all[i];
            let label = job.label(e);
            if let Some(why) = over_limit(e, job, faces_in) {
                summary.limited += 1;
                emit(Event::Skipped {
                    job: nth(i),
                    jobs: jobs_n,
                    label,
                    why,
                });
                continue;
            }
            let id = match job_id(e, job, &mesh, &hash) {
                Ok(id) => id,
                Err(err) => {
                    summary.failures.push(format!("{label}: {err}"));
                    emit(Event::Failed {
                        job: nth(i),
                        jobs: jobs_n,
                        label,
                        error: err.0,
                    });
                    continue;
                }
            };
            current.push((i, id.clone()));
            let have: Vec<&Row> = rows
                .iter()
                .filter(|r| r.context.job_id == id && job.matches(e, r))
                .collect();
            let missing: Vec<u32> = (1..=job.repeats)
                .filter(|k| !have.iter().any(|r| r.context.repeat == *k))
                .collect();
            if missing.is_empty() {
                summary.already_done += 1;
                emit(Event::Skipped {
                    job: nth(i),
                    jobs: jobs_n,
                    label,
                    why: "already in runs.csv".into(),
                });
                continue;
            }
            runs_left += job.warmup as usize + missing.len();
            todo.push(Pending {
                index: i,
                label,
                id,
                images: have.first().map(|r| r.image),
                faces_in,
                hash: hash.clone(),
                missing,
                totals: have.iter().map(|r| r.record.total_ms).collect(),
                failed: false,
            });
        }
        drop(mesh);
    }
    let sets = [Set::Main, Set::Baseline]
        .into_iter()
        .chain((0..e.sets.len()).map(Set::Extra));
    for set in sets {
        let mut group: Vec<&mut Pending> = todo
            .iter_mut()
            .filter(|p| all[p.index].set == set)
            .collect();
        let Some(first) = group.first() else {
            continue;
        };
        let warmup = all[first.index].warmup;
        let rounds = warmup as usize + group.iter().map(|p| p.missing.len()).max().unwrap_or(0);
        for round in 0..rounds {
            for p in group.iter_mut() {
                let job = &all[p.index];
                let warm = round < warmup as usize;
                let repeat = if warm {
                    None
                } else {
                    match p.missing.get(round - warmup as usize) {
                        Some(&k) => Some(k),
                        None => continue,
                    }
                };
                if p.failed {
                    continue;
                }
                let measure_images = repeat.is_some() && p.images.is_none();
                let request = MeasureJob {
                    experiment: e.text.clone(),
                    stem: e.stem.clone(),
                    base_dir: e.base_dir.clone(),
                    job: p.index,
                    images: measure_images,
                    image: (measure_images && e.writes(Output::Images) && job.set == Set::Main)
                        .then(|| {
                            let mesh = &e.meshes[job.mesh].name;
                            out.join(image_path(mesh, &job.method.to_string()))
                        }),
                };
                let m = match measurer.measure(&request, opts.cancel) {
                    Ok(Some(m)) => m,
                    Ok(None) => {
                        summary.cancelled = true;
                        break;
                    }
                    Err(err) => {
                        p.failed = true;
                        summary.failures.push(format!("{}: {err}", p.label));
                        emit(Event::Failed {
                            job: nth(p.index),
                            jobs: jobs_n,
                            label: p.label.clone(),
                            error: err.0,
                        });
                        continue;
                    }
                };
                runs_done += 1;
                runs_left = runs_left.saturating_sub(1);
                emit(Event::Run {
                    job: nth(p.index),
                    jobs: jobs_n,
                    label: p.label.clone(),
                    run: round as u32 + 1,
                    runs: rounds as u32,
                    warmup: warm,
                    total_ms: m.record.total_ms,
                    eta_s: eta(runs_done, runs_left),
                });
                let Some(repeat) = repeat else {
                    continue;
                };
                if let Some(img) = m.images {
                    p.images = Some(img);
                }
                seq += 1;
                let row = Row::new(
                    &Placement {
                        e,
                        job,
                        faces_in: p.faces_in,
                        job_id: &p.id,
                        mesh_hash: &p.hash,
                        repeat,
                        seq,
                    },
                    &m.record,
                    &p.images.unwrap_or_default(),
                );
                record::append_csv(&runs_path, &row.columns(), &header)?;
                crash_hook(seq);
                rows.push(row);
                p.totals.push(m.record.total_ms);
                if p.totals.len() >= job.repeats as usize {
                    summary.ran += 1;
                    emit(Event::JobDone {
                        job: nth(p.index),
                        jobs: jobs_n,
                        label: p.label.clone(),
                        median_total_ms: crate::measure::median(&mut p.totals.clone())
                            .unwrap_or(0.0),
                        elapsed_s: start.elapsed().as_secs_f64(),
                        eta_s: eta(runs_done, runs_left),
                    });
                }
            }
            if summary.cancelled {
                break;
            }
        }
        if summary.cancelled {
            break;
        }
    }
    // Rows of an earlier identity of a job measured now are stale: drop them.
    let before = rows.len();
    rows.retain(|r| {
        !current
            .iter()
            .any(|(i, id)| all[*i].same_job(e, r) && r.context.job_id != *id)
    });
    if rows.len() != before {
        write_rows(&runs_path, &rows)?;
    }
    summary.files = tables::write_all(e, &rows, &out)?;
    emit(Event::Wrote {
        files: summary.files.clone(),
    });
    Ok(summary)
}

/// A job with runs still to measure.
struct Pending {
    index: usize,
    label: String,
    id: String,
    /// The job's image measures, once a run has measured them.
    images: Option<ImageMeasures>,
    /// Repeat numbers not yet in `runs.csv`.
    missing: Vec<u32>,
    /// Faces and content hash of its mesh (loaded once, when the runs were planned).
    faces_in: usize,
    hash: String,
    totals: Vec<f64>,
    failed: bool,
}

/// Why `job` is not run on a mesh of `faces_in` faces, if a face limit says so.
fn over_limit(e: &Experiment, job: &Job, faces_in: usize) -> Option<String> {
    let limit = e
        .max_faces
        .iter()
        .find(|(m, _)| *m == job.method)
        .map(|&(_, n)| ("max_faces", n));
    // The baseline's BVH runs are there to compare with its brute-force runs, so the
    // limit applies to both.
    let brute = (job.set == Set::Baseline)
        .then(|| e.brute_force.as_ref().and_then(|b| b.max_faces))
        .flatten()
        .map(|n| ("brute_force_max_faces", n));
    [limit, brute]
        .into_iter()
        .flatten()
        .find(|(_, l)| faces_in > *l)
        .map(|(key, max)| format!("{faces_in} faces > {key} {max}"))
}

/// Tests of crash safety set `LAGRT_TEST_KILL_AFTER_SEQ=N`: the process then dies, as a
/// `kill -9` would, right after appending run N.
fn crash_hook(seq: u64) {
    if std::env::var("LAGRT_TEST_KILL_AFTER_SEQ").is_ok_and(|v| v.parse() == Ok(seq)) {
        std::process::abort();
    }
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
            if r.context.experiment != stem {
                return Err(Error::new(format!(
                    "{}: rows of experiment '{}', not '{stem}'",
                    d.join(RUNS_CSV).display(),
                    r.context.experiment
                )));
            }
            // Overlapping shards measured some runs twice: keep the first.
            let dup = rows.iter().any(|o| {
                o.context.job_id == r.context.job_id
                    && o.context.repeat == r.context.repeat
                    && o.context.set == r.context.set
                    && o.record.mesh == r.record.mesh
                    && o.record.method == r.record.method
                    && o.record.accel == r.record.accel
                    && (o.record.width, o.record.height) == (r.record.width, r.record.height)
            });
            if !dup {
                rows.push(r);
            }
        }
    }
    // Plan order, then repeat.
    let order = |r: &Row| {
        (
            jobs.iter()
                .position(|j| j.same_job(&e, r))
                .unwrap_or(usize::MAX),
            r.context.repeat,
        )
    };
    rows.sort_by_key(order);
    let img = out.join("images");
    std::fs::create_dir_all(&img).map_err(|err| Error::new(format!("{}: {err}", img.display())))?;
    // `./a` and `a` are one folder: compare canonical paths, or a copy of an image onto
    // itself would truncate it.
    let out_real = std::fs::canonicalize(out).ok();
    for d in dirs {
        if std::fs::canonicalize(d).ok() == out_real {
            continue;
        }
        let src = d.join("images");
        let Ok(entries) = std::fs::read_dir(&src) else {
            continue;
        };
        for entry in entries.flatten() {
            let p = entry.path();
            if p.extension().is_some_and(|x| x == "png") {
                let to = img.join(entry.file_name());
                let bytes = std::fs::read(&p)
                    .map_err(|err| Error::new(format!("{}: {err}", p.display())))?;
                record::write_atomic(&to, &bytes)?;
            }
        }
    }
    record::write_atomic(&out.join(EXPERIMENT_COPY), text.as_bytes())?;
    write_rows(&out.join(RUNS_CSV), &rows)?;
    tables::write_all(&e, &rows, out)
}

fn rows_stem(dir: &Path) -> Option<String> {
    read_rows(&dir.join(RUNS_CSV))
        .ok()?
        .first()
        .map(|r| r.context.experiment.clone())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pre_subdivided_analytic_mesh_keeps_its_surface() {
        let text = "methods = [\"flat\"]\n[[meshes]]\nsource = \"builtin:icosphere:1\"\npre = \"loop:1\"\n";
        let e = Experiment::parse(text, "t", Path::new(".")).unwrap();
        let m = load_mesh(&e, &e.meshes[0]).unwrap();
        assert!(m.face_count() == 320 && m.analytic.is_some(), "{m:?}");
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
    fn a_pre_subdivided_analytic_mesh_keeps_its_surface_and_is_measured() {
        // `pre` rebuilds the mesh from the subdivided triangles; the rebuilt mesh must keep
        // the analytic surface, or the accuracy measures of its jobs are silently skipped.
        let text = "width = 16\nheight = 16\nthreads = 1\nwarmup = 0\nrepeats = 1\n\
                    accuracy = true\nmethods = [\"flat\"]\noutputs = [\"accuracy\"]\n\
                    [[meshes]]\nname = \"ico\"\nsource = \"builtin:icosphere:1\"\n\
                    pre = \"loop:1\"\n";
        let e = Experiment::parse(text, "pre", Path::new(".")).unwrap();
        let mesh = load_mesh(&e, &e.meshes[0]).unwrap();
        assert_eq!(mesh.face_count(), 320);
        assert!(mesh.analytic.is_some());
        let m = process::measure(&MeasureJob {
            experiment: text.into(),
            stem: "pre".into(),
            base_dir: ".".into(),
            job: 0,
            images: true,
            image: None,
        })
        .unwrap();
        let img = m.images.unwrap();
        assert!(
            img.silhouette_px.is_some() && img.normal_err_mean_deg.is_some(),
            "{img:?}"
        );
    }

    #[test]
    fn rows_of_older_files_without_the_newer_record_columns_still_read() {
        let header = row_header();
        let mut row = Row::default();
        row.record.mesh = "m1".into();
        row.record.total_ms = 12.5;
        let text = record::csv_text(&[row.columns()], &header).unwrap();
        // Drop the columns older files lack.
        let keep: Vec<usize> = (0..header.len())
            .filter(|&i| !["cancelled", "nonfinite_samples"].contains(&header[i].as_str()))
            .collect();
        let old: String = String::from_utf8(text)
            .unwrap()
            .lines()
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                keep.iter().map(|&i| f[i]).collect::<Vec<_>>().join(",") + "\n"
            })
            .collect();
        let path = std::env::temp_dir().join(format!("lagrt-old-runs-{}.csv", std::process::id()));
        std::fs::write(&path, old).unwrap();
        let rows = read_rows(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(rows, [row]);
    }

    #[test]
    fn file_names_are_safe() {
        assert_eq!(
            image_path("builtin:uv-sphere:16x12", "catmull-clark:2+phong"),
            Path::new("images/builtin-uv-sphere-16x12__catmull-clark-2+phong.png")
        );
    }
}
