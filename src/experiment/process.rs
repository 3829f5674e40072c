//! Every measured run in a process of its own: the runner starts `lagrt measure`, hands it
//! one run of one job as JSON on stdin and reads one [`Measurement`] from its stdout. The
//! heap counters, the resident-set high-water mark, the thread pool and every cache then
//! belong to that run alone, whatever else the parent process (the TUI) does.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::accuracy;
use super::runner::{load_mesh, measures_accuracy, plan};
use super::spec::Experiment;
use crate::error::{Error, Result};
use crate::flow::{self, RunConfig, RunRecord};
use crate::measure::metrics;
use crate::render::{image_io, Pass};

/// One run of one job of an experiment, as `lagrt measure` reads it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeasureJob {
    /// The experiment file's text and where its relative paths start.
    pub experiment: String,
    pub stem: String,
    pub base_dir: PathBuf,
    /// The job's index in the experiment's plan.
    pub job: usize,
    /// Measure the images too (smoothness, and accuracy where the experiment asks for it),
    /// after the run's record is taken.
    pub images: bool,
    /// Write the shaded image here.
    pub image: Option<PathBuf>,
}

/// Image measures of a job: deterministic, so measured once and copied to every run.
/// The error columns are those of [`accuracy::Accuracy`], named as `runs.csv` and
/// `accuracy.csv` name them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct ImageMeasures {
    pub smoothness: Option<f64>,
    pub ref_smoothness: Option<f64>,
    pub normal_err_mean_deg: Option<f64>,
    pub normal_err_p95_deg: Option<f64>,
    pub normal_err_max_deg: Option<f64>,
    pub position_err_mean: Option<f64>,
    pub position_err_max: Option<f64>,
    pub silhouette_err_pct: Option<f64>,
    pub silhouette_px: Option<u64>,
    pub normal_err_surface_deg: Option<f64>,
    pub rmse: Option<f64>,
    pub psnr_db: Option<f64>,
    pub shared_px: Option<usize>,
}

impl ImageMeasures {
    /// The smoothness of a method's image with its errors against the true surface.
    pub fn with_accuracy(
        smoothness: Option<f64>,
        r: &accuracy::Reference,
        a: &accuracy::Accuracy,
    ) -> Self {
        let n = a.pixels.normal;
        ImageMeasures {
            smoothness,
            ref_smoothness: r.smoothness,
            normal_err_mean_deg: n.map(|x| x.mean_deg),
            normal_err_p95_deg: n.map(|x| x.p95_deg),
            normal_err_max_deg: n.map(|x| x.max_deg),
            position_err_mean: a.pixels.position_mean,
            position_err_max: a.pixels.position_max,
            silhouette_err_pct: a.pixels.silhouette_pct,
            silhouette_px: Some(a.pixels.silhouette_px),
            normal_err_surface_deg: Some(a.normal_surface_deg),
            rmse: a.rmse,
            psnr_db: a.psnr_db,
            shared_px: Some(a.shared_px),
        }
    }
}

/// What `lagrt measure` prints: the run's record and, if asked, the image measures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    pub record: RunRecord,
    pub images: Option<ImageMeasures>,
}

/// Run `job` in this process (what `lagrt measure` does).
pub fn measure(job: &MeasureJob) -> Result<Measurement> {
    let e = Experiment::parse(&job.experiment, &job.stem, &job.base_dir)?;
    let all = plan(&e);
    let j = all.get(job.job).ok_or_else(|| {
        Error::new(format!(
            "measure: job {} is outside the plan of {} jobs",
            job.job,
            all.len()
        ))
    })?;
    let spec = &e.meshes[j.mesh];
    let mesh = load_mesh(&e, spec)?;
    let cfg = RunConfig {
        method: Some(j.method),
        scene: e.scene_of(j.set).clone(),
        size: Some((j.width, j.height)),
        threads: e.threads,
        pass: Pass::Shaded,
        accel: j.accel,
        spp: e.spp,
        smooth_angle: e.smooth_angle,
    };
    let out = flow::run(&mesh, &cfg, None, None)?;
    let mut images = None;
    if job.images {
        let smoothness = metrics::smoothness(&out.frame);
        let m = match mesh.analytic.filter(|_| measures_accuracy(&e, j, &mesh)) {
            Some(analytic) => {
                let r = accuracy::reference(&mesh, &cfg.scene, (j.width, j.height), e.threads)?;
                // The frames of the same session: no second preparation.
                let scene = out.session.scene(&cfg.scene, cfg.size)?;
                let a = accuracy::compare(&out.session, &scene, &r, &analytic)?;
                ImageMeasures::with_accuracy(smoothness, &r, &a)
            }
            None => ImageMeasures {
                smoothness,
                ..Default::default()
            },
        };
        images = Some(m);
    }
    if let Some(path) = &job.image {
        image_io::write(&out.frame, Pass::Shaded, path)?;
    }
    Ok(Measurement {
        record: out.record,
        images,
    })
}

/// Who measures a run: a child process of a lagrt binary, or (only in the library's own
/// unit tests, whose executable is a test harness without `measure`) this process.
#[derive(Debug, Clone)]
pub enum Measurer {
    Process(PathBuf),
    InProcess,
}

impl Measurer {
    /// `exe`, or this process's own executable (the lagrt binary, also when the TUI runs
    /// an experiment).
    pub fn new(exe: Option<&Path>) -> Result<Measurer> {
        if let Some(p) = exe {
            return Ok(Measurer::Process(p.to_path_buf()));
        }
        if cfg!(test) {
            return Ok(Measurer::InProcess);
        }
        std::env::current_exe()
            .map(Measurer::Process)
            .map_err(|e| Error::new(format!("cannot find the lagrt executable: {e}")))
    }

    /// Measure `job`; `None` when cancelled.
    pub fn measure(
        &self,
        job: &MeasureJob,
        cancel: Option<&AtomicBool>,
    ) -> Result<Option<Measurement>> {
        match self {
            Measurer::Process(exe) => spawn(exe, job, cancel),
            Measurer::InProcess => measure(job).map(Some),
        }
    }
}

/// Run `job` in a child `exe measure`; `None` when `cancel` was set while it ran (the
/// child is then killed).
pub fn spawn(
    exe: &Path,
    job: &MeasureJob,
    cancel: Option<&AtomicBool>,
) -> Result<Option<Measurement>> {
    let json = serde_json::to_vec(job).map_err(|e| Error::new(e.to_string()))?;
    let mut child = Command::new(exe)
        .arg("measure")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| Error::new(format!("{}: cannot start: {e}", exe.display())))?;
    if let Some(mut stdin) = child.stdin.take() {
        stdin
            .write_all(&json)
            .map_err(|e| Error::new(format!("{} measure: {e}", exe.display())))?;
    }
    // The record is small; read both pipes on threads so neither can fill and block.
    let mut stdout = child.stdout.take();
    let mut stderr = child.stderr.take();
    let out_reader = std::thread::spawn(move || {
        let mut s = Vec::new();
        if let Some(o) = stdout.as_mut() {
            let _ = o.read_to_end(&mut s);
        }
        s
    });
    let err_reader = std::thread::spawn(move || {
        let mut s = Vec::new();
        if let Some(o) = stderr.as_mut() {
            let _ = o.read_to_end(&mut s);
        }
        s
    });
    let status = loop {
        if let Some(s) = child
            .try_wait()
            .map_err(|e| Error::new(format!("{} measure: {e}", exe.display())))?
        {
            break s;
        }
        if cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            let _ = child.kill();
            let _ = child.wait();
            return Ok(None);
        }
        std::thread::sleep(Duration::from_millis(2));
    };
    let stdout = out_reader.join().unwrap_or_default();
    let stderr = err_reader.join().unwrap_or_default();
    if !status.success() {
        let msg = String::from_utf8_lossy(&stderr);
        let msg = msg.trim().trim_start_matches("lagrt: ");
        return Err(Error::new(if msg.is_empty() {
            format!("the measuring process ended with {status}")
        } else {
            msg.to_string()
        }));
    }
    serde_json::from_slice(&stdout).map_err(|e| {
        Error::new(format!(
            "{} measure printed no measurement ({e}); is it a lagrt binary?",
            exe.display()
        ))
    })
}
