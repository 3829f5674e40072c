//! The workbench's state and key handling, free of any terminal: keys become
//! [`Action`]s, actions change the [`App`] and may yield a [`Command`] for the worker;
//! worker [`Event`]s fill the preview, the progress and the results table.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use glam::Vec3;

use super::preview::{ColorMode, Image};
use super::table::{self, Row, Setting, Table};
use super::worker::{Event, Request, Stage};
use crate::experiment::runner::Provenance;
use crate::flow::RunConfig;
use crate::mesh::{self, validate, PolyMesh};
use crate::method::Method;
use crate::render::camera::{Camera, DEFAULT_FOV_DEGREES, DEFAULT_VIEW_DIRECTION};
use crate::render::scene::{CameraFile, EffectsFile};
use crate::render::SceneFile;

/// The built-in meshes the list offers.
pub const BUILTIN_MESHES: [&str; 7] = [
    "builtin:icosphere:2",
    "builtin:uv-sphere:16x12",
    "builtin:torus:24x12",
    "builtin:ellipsoid:16x12",
    "builtin:cube",
    "builtin:cylinder:16",
    "builtin:cone:16",
];

/// Every key and what it does, as the help overlay lists them.
pub const KEYS: &[(&str, &str)] = &[
    ("j/k, Down/Up", "select mesh"),
    ("/", "filter meshes by name (Enter keeps, Esc clears)"),
    (
        "1 2 3 4",
        "flat, simple:N, catmull-clark:N, lagrange-curve:K",
    ),
    ("5 6 7", "phong, lagrange-quadratic, loop:N"),
    ("+/-", "level N or samples K of the method"),
    ("s r t", "toggle shadows, reflections, shadow terminator"),
    ("h/l", "orbit the camera left/right"),
    ("J/K", "tilt the camera down/up"),
    ("[ ]", "zoom out / in"),
    ("0", "reset the camera"),
    ("Esc", "cancel the render, else the experiment (close help)"),
    ("c", "mark the current render as A"),
    ("Tab", "flip between A and the current render B"),
    ("d", "difference heat map of A and B, RMSE/PSNR"),
    ("e", "export the table to CSV"),
    ("E", "run the paper experiment in the background"),
    ("?", "this help"),
    ("q", "quit"),
];

/// The experiment `E` runs, relative to the current directory.
pub const PAPER_EXPERIMENT: &str = "experiments/paper.toml";

/// What the experiment thread has reported so far.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ExperimentProgress {
    /// Jobs of the experiment.
    pub jobs: usize,
    /// Jobs handled (run, skipped as done or over a limit, failed).
    pub done: usize,
    pub failed: usize,
    /// The job running now.
    pub label: String,
    pub eta_s: Option<f64>,
    /// Set when the thread ends: the status line's message, and whether it is an error.
    pub outcome: Option<(String, bool)>,
}

/// The paper experiment running on its own thread.
#[derive(Debug, Clone)]
pub struct ExperimentRun {
    /// Where it writes.
    pub out_dir: PathBuf,
    /// Set to stop after the current run.
    pub cancel: Arc<AtomicBool>,
    pub progress: Arc<Mutex<ExperimentProgress>>,
}

impl ExperimentRun {
    /// Load `file` and start running it into `out_dir` on a thread.
    pub fn start(file: &Path, out_dir: PathBuf) -> crate::Result<ExperimentRun> {
        if !file.is_file() {
            return Err(crate::Error::new(format!(
                "no experiment file {} (start lagrt in the repository root)",
                file.display()
            )));
        }
        let e = crate::experiment::Experiment::load(file)?;
        let run = ExperimentRun {
            out_dir,
            cancel: Arc::new(AtomicBool::new(false)),
            progress: Arc::new(Mutex::new(ExperimentProgress::default())),
        };
        let (out, cancel, progress) = (
            run.out_dir.clone(),
            run.cancel.clone(),
            run.progress.clone(),
        );
        std::thread::Builder::new()
            .name("lagrt-experiment".into())
            .spawn(move || {
                let update = |f: &dyn Fn(&mut ExperimentProgress)| {
                    if let Ok(mut p) = progress.lock() {
                        f(&mut p)
                    }
                };
                let on_event = |ev: &crate::experiment::Event| {
                    use crate::experiment::Event as X;
                    update(&|p| match ev {
                        X::Start { jobs, .. } => p.jobs = *jobs,
                        X::Run {
                            job, label, eta_s, ..
                        } => {
                            p.done = job - 1;
                            p.label = label.clone();
                            p.eta_s = *eta_s;
                        }
                        X::JobDone { job, eta_s, .. } => {
                            p.done = *job;
                            p.eta_s = *eta_s;
                        }
                        X::Skipped { job, .. } => p.done = *job,
                        X::Failed { job, .. } => {
                            p.done = *job;
                            p.failed += 1;
                        }
                        X::Wrote { .. } => {}
                    })
                };
                let result = crate::experiment::run(
                    &e,
                    &crate::experiment::RunOptions {
                        out_dir: Some(out.clone()),
                        shard: None,
                        progress: Some(&on_event),
                        cancel: Some(&cancel),
                        exe: None,
                    },
                );
                let outcome = match result {
                    Ok(s) if s.cancelled => (
                        format!(
                            "experiment cancelled: finished jobs kept in {}; E resumes",
                            out.display()
                        ),
                        false,
                    ),
                    Ok(s) if !s.failures.is_empty() => (
                        format!(
                            "experiment wrote {} ({} jobs failed: {})",
                            out.display(),
                            s.failures.len(),
                            s.failures[0]
                        ),
                        true,
                    ),
                    Ok(_) => (format!("experiment done: wrote {}", out.display()), false),
                    Err(err) => (format!("experiment failed: {}", err.0), true),
                };
                update(&|p| p.outcome = Some(outcome.clone()));
            })
            .map_err(|err| crate::Error::new(format!("cannot start the experiment: {err}")))?;
        Ok(run)
    }

    /// A copy of what the thread has reported.
    pub fn snapshot(&self) -> ExperimentProgress {
        self.progress.lock().map(|p| p.clone()).unwrap_or_default()
    }

    /// One line of progress: jobs done/total, the job running, the ETA.
    pub fn line(&self) -> String {
        let p = self.snapshot();
        let eta = p
            .eta_s
            .map(|s| format!(", ETA {}", format_eta(s)))
            .unwrap_or_default();
        let state = if self.cancel.load(Ordering::Relaxed) {
            "cancelling after this run"
        } else {
            "Esc cancels"
        };
        format!(
            "experiment {}/{} jobs{eta}  {}  -> {}  ({state})",
            p.done,
            p.jobs,
            p.label,
            self.out_dir.display()
        )
    }
}

/// Seconds as `42 s`, `3 min 5 s` or `1 h 2 min`.
pub fn format_eta(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    match s {
        0..=59 => format!("{s} s"),
        60..=3599 => format!("{} min {} s", s / 60, s % 60),
        _ => format!("{} h {} min", s / 3600, s % 3600 / 60),
    }
}

/// A mesh the list offers: loaded, or the error loading it gave.
#[derive(Debug, Clone)]
pub struct MeshEntry {
    /// What [`mesh::load`] was given.
    pub source: String,
    /// The name shown in the list.
    pub label: String,
    pub mesh: std::result::Result<Arc<PolyMesh>, String>,
    /// The validation report or the loader found a problem.
    pub warning: bool,
}

impl MeshEntry {
    /// Load and validate `source`; an error is kept, not returned.
    pub fn load(source: &str) -> MeshEntry {
        let label = source
            .strip_prefix("builtin:")
            .map(str::to_string)
            .unwrap_or_else(|| {
                Path::new(source)
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_else(|| source.to_string())
            });
        let mesh = mesh::load(source).map_err(|e| e.0);
        let warning = mesh
            .as_ref()
            .map(|m| !m.warnings.is_empty() || validate::report(m).has_warnings())
            .unwrap_or(false);
        MeshEntry {
            source: source.to_string(),
            label,
            mesh: mesh.map(Arc::new),
            warning,
        }
    }
}

/// The built-in meshes, then the OBJ files under each directory (sorted, recursively).
pub fn discover(dirs: &[PathBuf]) -> Vec<String> {
    fn walk(dir: &Path, out: &mut Vec<String>) {
        let Ok(rd) = std::fs::read_dir(dir) else {
            return;
        };
        let mut paths: Vec<PathBuf> = rd.flatten().map(|e| e.path()).collect();
        paths.sort();
        for p in paths {
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("obj")) {
                out.push(p.to_string_lossy().into_owned());
            }
        }
    }
    let mut out: Vec<String> = BUILTIN_MESHES.iter().map(|s| s.to_string()).collect();
    for d in dirs {
        walk(d, &mut out);
    }
    out
}

/// The method keys 1-7 and their parameter (level N or samples K).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MethodChoice {
    /// 1..=7.
    pub key: u8,
    /// The parameter of each key's method (unused for flat, phong, quadratic).
    pub params: [u32; 7],
}

impl Default for MethodChoice {
    fn default() -> Self {
        MethodChoice {
            key: 1,
            params: [0, 1, 1, 16, 0, 0, 1],
        }
    }
}

/// The highest subdivision level `+` reaches: each level multiplies faces by four.
pub const MAX_LEVEL: u32 = 5;

impl MethodChoice {
    /// The method string of the current choice, as the CLI spells it.
    pub fn method_string(&self) -> String {
        let p = self.params[self.key as usize - 1];
        match self.key {
            1 => "flat".into(),
            2 => format!("simple:{p}"),
            3 => format!("catmull-clark:{p}"),
            4 => format!("lagrange-curve:{p}"),
            5 => "phong".into(),
            6 => "lagrange-quadratic".into(),
            _ => format!("loop:{p}"),
        }
    }

    /// Step the parameter up (`up`) or down; false when the method has none.
    pub fn step(&mut self, up: bool) -> bool {
        let p = &mut self.params[self.key as usize - 1];
        match self.key {
            2 | 3 | 7 => {
                *p = if up {
                    (*p + 1).min(MAX_LEVEL)
                } else {
                    p.saturating_sub(1)
                };
                true
            }
            4 => {
                *p = if up {
                    (*p * 2).min(1024)
                } else {
                    (*p / 2).max(2)
                };
                true
            }
            _ => false,
        }
    }
}

/// The camera as an orbit about the mesh's bounding-box centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Orbit {
    pub yaw_deg: f32,
    pub pitch_deg: f32,
    /// Distance divisor: 1 fits the mesh in view, 2 is twice as close.
    pub zoom: f32,
}

/// Degrees per orbit or tilt key press.
pub const ORBIT_STEP_DEG: f32 = 15.0;
/// Zoom factor per `[` / `]` press.
pub const ZOOM_STEP: f32 = 1.25;

impl Default for Orbit {
    /// The view `lagrt render` uses by default.
    fn default() -> Self {
        let d = DEFAULT_VIEW_DIRECTION;
        Orbit {
            yaw_deg: d.x.atan2(d.z).to_degrees(),
            pitch_deg: d.y.atan2(d.x.hypot(d.z)).to_degrees(),
            zoom: 1.0,
        }
    }
}

impl Orbit {
    /// The camera (world eye and target) looking at `mesh` from this orbit.
    pub fn camera(&self, mesh: &PolyMesh) -> CameraFile {
        let b = mesh.view_bounds();
        let r = b.radius.max(f32::MIN_POSITIVE);
        let distance = Camera::fit_distance(r, DEFAULT_FOV_DEGREES) / self.zoom;
        let (yaw, pitch) = (self.yaw_deg.to_radians(), self.pitch_deg.to_radians());
        let dir = Vec3::new(
            pitch.cos() * yaw.sin(),
            pitch.sin(),
            pitch.cos() * yaw.cos(),
        );
        let world = |p: Vec3| (mesh.origin + p.as_dvec3()).to_array();
        CameraFile {
            eye: Some(world(b.centre() + dir * distance)),
            target: Some(world(b.centre())),
            up: None,
            fov: None,
        }
    }
}

/// Everything a key can ask for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action {
    Quit,
    Up,
    Down,
    StartFilter,
    FilterChar(char),
    FilterBackspace,
    KeepFilter,
    ClearFilter,
    Method(u8),
    Param(bool),
    ToggleShadows,
    ToggleReflections,
    ToggleTerminator,
    /// Orbit by this many degrees of yaw.
    Orbit(f32),
    /// Tilt by this many degrees of pitch.
    Tilt(f32),
    /// Multiply the zoom.
    Zoom(f32),
    ResetCamera,
    Cancel,
    MarkA,
    Flip,
    Diff,
    Export,
    Experiment,
    Help,
    CloseHelp,
}

/// What the app asks the worker to do.
#[derive(Debug, Clone)]
pub enum Command {
    Render(Box<Request>),
    Cancel,
}

/// Which image the preview shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    /// The current render (B).
    Current,
    /// The marked render A.
    A,
    /// The difference heat map of A and B.
    Diff,
}

/// A rendered image with what it shows.
#[derive(Debug, Clone, PartialEq)]
pub struct Shot {
    /// `mesh method` of the render.
    pub label: String,
    pub image: Image,
    /// True for the coarse preview of a render still running.
    pub coarse: bool,
}

/// The difference of A and B: a heat map and its measures on 8-bit sRGB.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    pub image: Image,
    pub rmse: f64,
    /// Peak signal-to-noise ratio in dB (infinite for equal images).
    pub psnr: f64,
    /// The largest per-pixel mean channel difference, the heat map's white point (0..1).
    pub max: f64,
}

/// Progress of the running render.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProgressView {
    pub stage: Stage,
    pub done: usize,
    pub total: usize,
    pub rays_per_second: f64,
    /// Since the request started.
    pub elapsed: Duration,
}

/// The status line: a message, red when it is an error.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Status {
    pub text: String,
    pub error: bool,
}

/// Where the app writes and how it draws.
#[derive(Debug, Clone)]
pub struct Settings {
    /// Directory of `e` exports.
    pub out_dir: PathBuf,
    /// The running log of finished renders.
    pub log_path: PathBuf,
    pub color_mode: ColorMode,
    /// The experiment `E` runs; it writes to `out_dir/<its stem>`.
    pub experiment_file: PathBuf,
    /// Commit and machine, written into every logged row.
    pub provenance: Provenance,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            out_dir: PathBuf::from("results"),
            log_path: PathBuf::from(table::LOG_PATH),
            color_mode: ColorMode::from_env(),
            experiment_file: PathBuf::from(PAPER_EXPERIMENT),
            provenance: Provenance::detect(Path::new(".")),
        }
    }
}

/// The workbench's state.
#[derive(Debug, Clone)]
pub struct App {
    pub settings: Settings,
    pub meshes: Vec<MeshEntry>,
    pub filter: String,
    pub filtering: bool,
    /// Index into [`App::visible`].
    pub selected: usize,
    pub method: MethodChoice,
    pub shadows: bool,
    pub reflections: bool,
    pub shadow_terminator: bool,
    pub orbit: Orbit,
    /// The preview pane's inner size in cells.
    pub preview_cells: (u16, u16),
    pub current: Option<Shot>,
    pub a: Option<Shot>,
    pub diff: Option<Difference>,
    pub view: View,
    pub table: Table,
    pub status: Status,
    pub progress: Option<ProgressView>,
    /// The id of the request the app waits for.
    pub active: Option<u64>,
    /// What the active request renders (`mesh method`).
    pub active_label: String,
    pub help: bool,
    pub quit: bool,
    /// The experiment `E` started, while it runs.
    pub experiment: Option<ExperimentRun>,
    next_id: u64,
    /// When the last progress event came, and the elapsed time it reported.
    progress_at: Option<(Instant, Duration)>,
}

impl App {
    /// A workbench over `meshes`, first mesh and flat selected.
    pub fn new(meshes: Vec<MeshEntry>, settings: Settings) -> App {
        App {
            settings,
            meshes,
            filter: String::new(),
            filtering: false,
            selected: 0,
            method: MethodChoice::default(),
            shadows: true,
            reflections: true,
            shadow_terminator: true,
            orbit: Orbit::default(),
            preview_cells: (0, 0),
            current: None,
            a: None,
            diff: None,
            view: View::Current,
            table: Table::default(),
            status: Status {
                text: "? for help".into(),
                error: false,
            },
            progress: None,
            active: None,
            active_label: String::new(),
            help: false,
            quit: false,
            experiment: None,
            next_id: 0,
            progress_at: None,
        }
    }

    /// Indices of the meshes whose label contains the filter (case-insensitive).
    pub fn visible(&self) -> Vec<usize> {
        let f = self.filter.to_lowercase();
        (0..self.meshes.len())
            .filter(|&i| self.meshes[i].label.to_lowercase().contains(&f))
            .collect()
    }

    /// The selected mesh entry, if the filter leaves any.
    pub fn selected_mesh(&self) -> Option<&MeshEntry> {
        self.visible().get(self.selected).map(|&i| &self.meshes[i])
    }

    /// The method string of the current choice.
    pub fn method_string(&self) -> String {
        self.method.method_string()
    }

    /// The render size in pixels: the preview pane, two pixels per cell vertically.
    pub fn preview_pixels(&self) -> (u32, u32) {
        (self.preview_cells.0 as u32, self.preview_cells.1 as u32 * 2)
    }

    fn info(&mut self, text: impl Into<String>) {
        self.status = Status {
            text: text.into(),
            error: false,
        };
    }

    fn error(&mut self, text: impl Into<String>) {
        self.status = Status {
            text: text.into(),
            error: true,
        };
    }

    /// The action a key asks for in the current mode.
    pub fn action_for(&self, key: KeyEvent) -> Option<Action> {
        if key.kind == KeyEventKind::Release {
            return None;
        }
        if key.modifiers.contains(KeyModifiers::CONTROL) && key.code == KeyCode::Char('c') {
            return Some(Action::Quit);
        }
        if self.help {
            return match key.code {
                KeyCode::Char('q') => Some(Action::Quit),
                _ => Some(Action::CloseHelp),
            };
        }
        if self.filtering {
            return match key.code {
                KeyCode::Enter => Some(Action::KeepFilter),
                KeyCode::Esc => Some(Action::ClearFilter),
                KeyCode::Backspace => Some(Action::FilterBackspace),
                KeyCode::Up => Some(Action::Up),
                KeyCode::Down => Some(Action::Down),
                KeyCode::Char(c) => Some(Action::FilterChar(c)),
                _ => None,
            };
        }
        Some(match key.code {
            KeyCode::Char('q') => Action::Quit,
            KeyCode::Char('j') | KeyCode::Down => Action::Down,
            KeyCode::Char('k') | KeyCode::Up => Action::Up,
            KeyCode::Char('/') => Action::StartFilter,
            KeyCode::Char(c @ '1'..='7') => Action::Method(c as u8 - b'0'),
            KeyCode::Char('+' | '=') => Action::Param(true),
            KeyCode::Char('-' | '_') => Action::Param(false),
            KeyCode::Char('s') => Action::ToggleShadows,
            KeyCode::Char('r') => Action::ToggleReflections,
            KeyCode::Char('t') => Action::ToggleTerminator,
            KeyCode::Char('h') | KeyCode::Left => Action::Orbit(-ORBIT_STEP_DEG),
            KeyCode::Char('l') | KeyCode::Right => Action::Orbit(ORBIT_STEP_DEG),
            KeyCode::Char('J') => Action::Tilt(-ORBIT_STEP_DEG),
            KeyCode::Char('K') => Action::Tilt(ORBIT_STEP_DEG),
            KeyCode::Char('[') => Action::Zoom(1.0 / ZOOM_STEP),
            KeyCode::Char(']') => Action::Zoom(ZOOM_STEP),
            KeyCode::Char('0') => Action::ResetCamera,
            KeyCode::Esc => Action::Cancel,
            KeyCode::Char('c') => Action::MarkA,
            KeyCode::Tab => Action::Flip,
            KeyCode::Char('d') => Action::Diff,
            KeyCode::Char('e') => Action::Export,
            KeyCode::Char('E') => Action::Experiment,
            KeyCode::Char('?') => Action::Help,
            _ => return None,
        })
    }

    /// Handle a key: its action, if it has one.
    pub fn handle_key(&mut self, key: KeyEvent) -> Option<Command> {
        self.action_for(key).and_then(|a| self.apply(a))
    }

    /// Change the state as `action` says; a render request when the render changes.
    pub fn apply(&mut self, action: Action) -> Option<Command> {
        match action {
            Action::Quit => {
                self.quit = true;
                None
            }
            Action::Up | Action::Down => {
                let n = self.visible().len();
                let before = self.selected;
                self.selected = match action {
                    Action::Up => self.selected.saturating_sub(1),
                    _ => (self.selected + 1).min(n.saturating_sub(1)),
                };
                (self.selected != before).then(|| self.render()).flatten()
            }
            Action::StartFilter => {
                self.filtering = true;
                None
            }
            Action::FilterChar(_) | Action::FilterBackspace | Action::ClearFilter => {
                let before = self.selected_mesh().map(|m| m.source.clone());
                match action {
                    Action::FilterChar(c) => self.filter.push(c),
                    Action::FilterBackspace => {
                        self.filter.pop();
                    }
                    _ => {
                        self.filter.clear();
                        self.filtering = false;
                    }
                }
                let visible = self.visible();
                self.selected = before
                    .as_ref()
                    .and_then(|s| visible.iter().position(|&i| &self.meshes[i].source == s))
                    .unwrap_or(0);
                let after = self.selected_mesh().map(|m| m.source.clone());
                (after.is_some() && after != before)
                    .then(|| self.render())
                    .flatten()
            }
            Action::KeepFilter => {
                self.filtering = false;
                None
            }
            Action::Method(k) => {
                self.method.key = k;
                self.render()
            }
            Action::Param(up) => {
                if self.method.step(up) {
                    self.render()
                } else {
                    self.info(format!("{} has no level or samples", self.method_string()));
                    None
                }
            }
            Action::ToggleShadows => {
                self.shadows = !self.shadows;
                self.render()
            }
            Action::ToggleReflections => {
                self.reflections = !self.reflections;
                self.render()
            }
            Action::ToggleTerminator => {
                self.shadow_terminator = !self.shadow_terminator;
                self.render()
            }
            Action::Orbit(deg) => {
                self.orbit.yaw_deg = (self.orbit.yaw_deg + deg).rem_euclid(360.0);
                self.render()
            }
            Action::Tilt(deg) => {
                self.orbit.pitch_deg = (self.orbit.pitch_deg + deg).clamp(-85.0, 85.0);
                self.render()
            }
            Action::Zoom(f) => {
                self.orbit.zoom = (self.orbit.zoom * f).clamp(0.2, 20.0);
                self.render()
            }
            Action::ResetCamera => {
                self.orbit = Orbit::default();
                self.render()
            }
            Action::Cancel => {
                if self.active.is_none() {
                    if let Some(x) = &self.experiment {
                        x.cancel.store(true, Ordering::Relaxed);
                        let out = x.out_dir.display().to_string();
                        self.info(format!(
                            "cancelling the experiment after the current run ({out})"
                        ));
                    }
                    return None;
                }
                self.info(format!("cancelling {}", self.active_label));
                Some(Command::Cancel)
            }
            Action::MarkA => {
                match &self.current {
                    Some(s) if !s.coarse => {
                        self.a = Some(s.clone());
                        self.diff = None;
                        let label = s.label.clone();
                        self.info(format!("A = {label}"));
                    }
                    _ => self.error("no finished render to mark as A"),
                }
                None
            }
            Action::Flip => {
                self.view = match (self.view, &self.a) {
                    (_, None) => {
                        self.error("mark a render as A with c first");
                        View::Current
                    }
                    (View::A, _) => View::Current,
                    _ => View::A,
                };
                None
            }
            Action::Diff => {
                if self.view == View::Diff {
                    self.view = View::Current;
                    return None;
                }
                match (&self.a, &self.current) {
                    (Some(a), Some(b)) if !b.coarse => match difference(&a.image, &b.image) {
                        Some(d) => {
                            self.info(format!("A - B: RMSE {:.4}, PSNR {:.2} dB", d.rmse, d.psnr));
                            self.diff = Some(d);
                            self.view = View::Diff;
                        }
                        None => self.error("A and B differ in size: render B at A's size"),
                    },
                    (None, _) => self.error("mark a render as A with c first"),
                    _ => self.error("no finished render B to compare with A"),
                }
                None
            }
            Action::Export => {
                self.export();
                None
            }
            Action::Experiment => {
                self.start_experiment();
                None
            }
            Action::Help => {
                self.help = true;
                None
            }
            Action::CloseHelp => {
                self.help = false;
                None
            }
        }
    }

    /// The folder `E` writes to: `out_dir/<stem of the experiment file>`.
    pub fn experiment_out_dir(&self) -> PathBuf {
        let stem = self
            .settings
            .experiment_file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "paper".into());
        self.settings.out_dir.join(stem)
    }

    /// Start the experiment on its own thread, unless one runs.
    fn start_experiment(&mut self) {
        if let Some(x) = &self.experiment {
            let line = x.line();
            self.info(format!("already running: {line}"));
            return;
        }
        let out = self.experiment_out_dir();
        match ExperimentRun::start(&self.settings.experiment_file, out.clone()) {
            Ok(x) => {
                self.info(format!(
                    "experiment {} started, writing to {}",
                    self.settings.experiment_file.display(),
                    out.display()
                ));
                self.experiment = Some(x);
            }
            Err(e) => self.error(e.0),
        }
    }

    /// Export the table to `out_dir/session-...csv` and name it in the status line.
    fn export(&mut self) {
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        match table::export(&self.settings.out_dir, &self.table.rows, now) {
            Ok(p) => {
                let n = self.table.rows.len();
                self.info(format!("exported {n} rows to {}", p.display()));
            }
            Err(e) => self.error(format!("export failed: {e}")),
        }
    }

    /// The pane changed size: re-render at its resolution.
    pub fn resize_preview(&mut self, cells: (u16, u16)) -> Option<Command> {
        if cells == self.preview_cells {
            return None;
        }
        self.preview_cells = cells;
        self.render()
    }

    /// The effects switches as the table records them.
    fn effects(&self) -> (bool, bool, bool) {
        (self.shadows, self.reflections, self.shadow_terminator)
    }

    /// A request for the selected mesh at the current settings, replacing any earlier.
    pub fn render(&mut self) -> Option<Command> {
        let (w, h) = self.preview_pixels();
        let entry = self.selected_mesh()?.clone();
        let mesh = match entry.mesh {
            Ok(m) => m,
            Err(e) => {
                self.error(e);
                self.active = None;
                self.progress = None;
                return Some(Command::Cancel);
            }
        };
        let method: Method = match self.method_string().parse() {
            Ok(m) => m,
            Err(e) => {
                self.error(e.0);
                return None;
            }
        };
        if w == 0 || h == 0 {
            return None;
        }
        self.next_id += 1;
        let id = self.next_id;
        let scene = SceneFile {
            camera: Some(self.orbit.camera(&mesh)),
            effects: Some(EffectsFile {
                shadows: Some(self.shadows),
                reflections: Some(self.reflections),
                shadow_terminator: Some(self.shadow_terminator),
                specular: None,
            }),
            ..Default::default()
        };
        let setting = Setting {
            mesh: mesh.name.clone(),
            width: w,
            height: h,
            shadows: self.shadows,
            reflections: self.reflections,
            shadow_terminator: self.shadow_terminator,
        };
        let baseline = self.table.flat_at(&setting).is_none();
        self.active = Some(id);
        self.active_label = format!("{} {}", entry.label, method);
        self.progress = None;
        Some(Command::Render(Box::new(Request {
            id,
            mesh,
            config: RunConfig {
                method: Some(method),
                scene,
                size: Some((w, h)),
                ..Default::default()
            },
            baseline,
        })))
    }

    /// Advance the elapsed time of the running render between progress events (a large
    /// mesh prepares and builds its BVH for seconds before the first tile).
    pub fn tick(&mut self) {
        if let Some(x) = &self.experiment {
            if let Some((text, error)) = x.snapshot().outcome {
                self.status = Status { text, error };
                self.experiment = None;
            }
        }
        if let (Some(p), Some((at, elapsed))) = (&mut self.progress, self.progress_at) {
            p.elapsed = elapsed + at.elapsed();
        }
    }

    /// Take in what the worker reports; events of superseded requests are dropped.
    pub fn on_event(&mut self, event: Event) {
        let id = match &event {
            Event::Coarse { id, .. }
            | Event::Progress { id, .. }
            | Event::Baseline { id, .. }
            | Event::Finished { id, .. }
            | Event::Cancelled { id }
            | Event::Failed { id, .. } => *id,
        };
        if self.active != Some(id) {
            return;
        }
        match event {
            Event::Coarse { frame, .. } => {
                self.current = Some(Shot {
                    label: self.active_label.clone(),
                    image: Image::from_frame(&frame),
                    coarse: true,
                });
                self.view = View::Current;
            }
            Event::Progress {
                stage,
                done,
                total,
                rays_per_second,
                elapsed,
                ..
            } => {
                self.progress_at = Some((Instant::now(), elapsed));
                self.progress = Some(ProgressView {
                    stage,
                    done,
                    total,
                    rays_per_second,
                    elapsed,
                })
            }
            Event::Baseline { record, .. } => {
                let row = Row::new(&record, self.effects(), None, &self.settings.provenance);
                self.log(&row);
                self.table.add_baseline(row);
            }
            Event::Finished {
                frame,
                record,
                angular_error_deg,
                ..
            } => {
                self.active = None;
                self.progress = None;
                self.current = Some(Shot {
                    label: self.active_label.clone(),
                    image: Image::from_frame(&frame),
                    coarse: false,
                });
                self.view = View::Current;
                let row = self
                    .table
                    .push(Row::new(
                        &record,
                        self.effects(),
                        angular_error_deg,
                        &self.settings.provenance,
                    ))
                    .clone();
                self.info(format!(
                    "rendered {} in {:.1} ms ({} triangles)",
                    self.active_label, row.total_ms, row.triangles
                ));
                self.log(&row);
            }
            Event::Cancelled { .. } => {
                self.active = None;
                self.progress = None;
                self.info(format!("cancelled {}", self.active_label));
            }
            Event::Failed { error, .. } => {
                self.active = None;
                self.progress = None;
                self.error(error);
            }
        }
    }

    /// Append `row` to the running log; a failure goes to the status line.
    fn log(&mut self, row: &Row) {
        if let Err(e) = table::append_log(&self.settings.log_path, row) {
            self.error(format!("cannot write the log: {e}"));
        }
    }
}

/// The heat map, RMSE and PSNR of two images of the same size (8-bit sRGB, peak 255).
pub fn difference(a: &Image, b: &Image) -> Option<Difference> {
    if (a.width, a.height) != (b.width, b.height) || a.pixels.is_empty() {
        return None;
    }
    let per_pixel: Vec<f64> = a
        .pixels
        .iter()
        .zip(&b.pixels)
        .map(|(p, q)| {
            p.iter()
                .zip(q)
                .map(|(&x, &y)| (x as f64 - y as f64).abs() / 255.0)
                .sum::<f64>()
                / 3.0
        })
        .collect();
    let squares: f64 = a
        .pixels
        .iter()
        .zip(&b.pixels)
        .flat_map(|(p, q)| {
            p.iter()
                .zip(q)
                .map(|(&x, &y)| (x as f64 - y as f64) / 255.0)
        })
        .map(|d| d * d)
        .sum();
    let rmse = (squares / (a.pixels.len() * 3) as f64).sqrt();
    let psnr = 20.0 * (1.0 / rmse).log10();
    let max = per_pixel.iter().copied().fold(0.0, f64::max);
    let pixels = per_pixel
        .iter()
        .map(|&e| heat(if max > 0.0 { e / max } else { 0.0 }))
        .collect();
    Some(Difference {
        image: Image {
            width: a.width,
            height: a.height,
            pixels,
        },
        rmse,
        psnr,
        max,
    })
}

/// A black-red-yellow-white heat colour for `t` in [0, 1].
pub fn heat(t: f64) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0) * 3.0;
    let c = |x: f64| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    [c(t), c(t - 1.0), c(t - 2.0)]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::Frame;
    use crate::tui::worker::{self, Worker};
    use std::sync::atomic::AtomicBool;
    use std::sync::Mutex;

    fn key(c: char) -> KeyEvent {
        KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE)
    }

    fn code(c: KeyCode) -> KeyEvent {
        KeyEvent::new(c, KeyModifiers::NONE)
    }

    fn app() -> App {
        let dir = std::env::temp_dir().join(format!(
            "lagrt-app-{}-{:?}",
            std::process::id(),
            std::thread::current().id()
        ));
        let mut app = App::new(
            ["builtin:icosphere:1", "builtin:cube", "builtin:torus:8x6"]
                .iter()
                .map(|s| MeshEntry::load(s))
                .collect(),
            Settings {
                out_dir: dir.join("out"),
                log_path: dir.join("results/tui-log.csv"),
                color_mode: ColorMode::TrueColor,
                experiment_file: dir.join("experiments/paper.toml"),
                ..Settings::default()
            },
        );
        app.preview_cells = (16, 8);
        app
    }

    fn request(cmd: Option<Command>) -> Request {
        match cmd {
            Some(Command::Render(r)) => *r,
            other => panic!("expected a render request, got {other:?}"),
        }
    }

    #[test]
    fn keys_move_the_selection_and_filter() {
        let mut a = app();
        assert_eq!(a.selected_mesh().unwrap().label, "icosphere:1");
        let r = request(a.handle_key(key('j')));
        assert_eq!(r.mesh.name, "builtin:cube");
        a.handle_key(code(KeyCode::Down));
        assert_eq!(a.selected_mesh().unwrap().label, "torus:8x6");
        assert!(a.handle_key(key('j')).is_none(), "the end of the list");
        a.handle_key(key('k'));
        assert_eq!(a.selected, 1);
        a.handle_key(key('/'));
        for c in "TOR".chars() {
            a.handle_key(key(c));
        }
        assert_eq!(a.filter, "TOR");
        assert_eq!(a.visible(), vec![2]);
        assert_eq!(a.selected_mesh().unwrap().label, "torus:8x6");
        // Keys type into the filter until Enter.
        a.handle_key(key('q'));
        assert!(!a.quit);
        a.handle_key(code(KeyCode::Backspace));
        a.handle_key(code(KeyCode::Enter));
        assert!(!a.filtering);
        assert_eq!(a.filter, "TOR");
        a.handle_key(key('/'));
        a.handle_key(code(KeyCode::Esc));
        assert_eq!(a.filter, "");
        assert_eq!(a.selected_mesh().unwrap().label, "torus:8x6");
        a.handle_key(key('q'));
        assert!(a.quit);
    }

    #[test]
    fn method_keys_and_levels_give_method_strings() {
        let mut a = app();
        let strings: Vec<String> = "1234567"
            .chars()
            .map(|c| {
                let r = request(a.handle_key(key(c)));
                r.config.method.unwrap().to_string()
            })
            .collect();
        assert_eq!(
            strings,
            [
                "flat",
                "simple:1",
                "catmull-clark:1",
                "lagrange-curve:16",
                "phong",
                "lagrange-quadratic",
                "loop:1"
            ]
        );
        a.handle_key(key('3'));
        a.handle_key(key('+'));
        assert_eq!(a.method_string(), "catmull-clark:2");
        for _ in 0..10 {
            a.handle_key(key('+'));
        }
        assert_eq!(a.method_string(), format!("catmull-clark:{MAX_LEVEL}"));
        for _ in 0..10 {
            a.handle_key(key('-'));
        }
        assert_eq!(a.method_string(), "catmull-clark:0");
        a.handle_key(key('4'));
        a.handle_key(key('+'));
        assert_eq!(a.method_string(), "lagrange-curve:32");
        a.handle_key(key('-'));
        a.handle_key(key('-'));
        assert_eq!(a.method_string(), "lagrange-curve:8");
        // Levels are kept per method.
        a.handle_key(key('3'));
        assert_eq!(a.method_string(), "catmull-clark:0");
        a.handle_key(key('5'));
        assert!(a.handle_key(key('+')).is_none());
        assert!(a.status.text.contains("phong has no level"));
    }

    #[test]
    fn toggles_and_camera_keys_change_the_request() {
        let mut a = app();
        let r = request(a.handle_key(key('s')));
        let fx = r.config.scene.effects.clone().unwrap();
        assert_eq!(
            (fx.shadows, fx.reflections, fx.shadow_terminator),
            (Some(false), Some(true), Some(true))
        );
        a.handle_key(key('r'));
        a.handle_key(key('t'));
        assert!(!a.reflections && !a.shadow_terminator);
        let home = request(a.handle_key(key('0'))).config.scene.camera.unwrap();
        let mut eyes = Vec::new();
        for c in ['l', 'h', 'J', 'K', ']', '['] {
            eyes.push(
                request(a.handle_key(key(c)))
                    .config
                    .scene
                    .camera
                    .unwrap()
                    .eye,
            );
        }
        assert_ne!(eyes[0], home.eye);
        assert_eq!(a.orbit, Orbit::default());
        // Zooming in moves the eye closer to the target.
        a.handle_key(key(']'));
        let near = a
            .orbit
            .camera(&a.selected_mesh().unwrap().mesh.clone().unwrap());
        let dist = |c: &CameraFile| {
            let (e, t) = (c.eye.unwrap(), c.target.unwrap());
            ((e[0] - t[0]).powi(2) + (e[1] - t[1]).powi(2) + (e[2] - t[2]).powi(2)).sqrt()
        };
        assert!(dist(&near) < dist(&home));
    }

    #[test]
    fn the_default_orbit_is_the_default_camera() {
        let mesh = mesh::load("builtin:torus:8x6").unwrap();
        let scene = SceneFile {
            camera: Some(Orbit::default().camera(&mesh)),
            ..Default::default()
        };
        let ours = scene
            .resolve(&mesh.view_bounds(), mesh.origin, &mesh.materials)
            .unwrap();
        let theirs = SceneFile::default()
            .resolve(&mesh.view_bounds(), mesh.origin, &mesh.materials)
            .unwrap();
        assert!(ours.camera.eye.distance(theirs.camera.eye) < 1e-4);
        assert!(ours.camera.target.distance(theirs.camera.target) < 1e-6);
    }

    #[test]
    fn events_of_a_superseded_request_are_dropped() {
        let mut a = app();
        let first = request(a.handle_key(key('5')));
        let second = request(a.handle_key(key('1')));
        assert!(second.id > first.id);
        assert_eq!(a.active, Some(second.id));
        a.on_event(Event::Coarse {
            id: first.id,
            frame: Frame::new(2, 2, Vec3::ONE),
        });
        assert!(a.current.is_none());
        a.on_event(Event::Cancelled { id: first.id });
        assert_eq!(a.active, Some(second.id));
        assert!(matches!(a.apply(Action::Cancel), Some(Command::Cancel)));
        a.on_event(Event::Cancelled { id: second.id });
        assert_eq!(a.active, None);
        assert!(a.status.text.starts_with("cancelled"));
        assert!(a.apply(Action::Cancel).is_none());
    }

    #[test]
    fn a_finished_render_adds_a_row_compared_with_flat_and_logs_it() {
        let mut a = app();
        let req = request(a.handle_key(key('5')));
        assert!(req.baseline, "no flat row yet");
        let events = Mutex::new(Vec::new());
        worker::run_job(&req, &AtomicBool::new(false), &|e| {
            events.lock().unwrap().push(e)
        });
        for e in events.into_inner().unwrap() {
            a.on_event(e);
        }
        assert_eq!(a.active, None);
        assert_eq!(a.table.rows.len(), 1);
        let row = &a.table.rows[0];
        assert_eq!(
            (row.mesh.as_str(), row.method.as_str()),
            ("builtin:icosphere:1", "phong")
        );
        assert!(row.total_increase_pct.is_some());
        assert!(row.angle_mean_deg.is_some());
        assert!(a.current.as_ref().is_some_and(|s| !s.coarse));
        let log = std::fs::read_to_string(&a.settings.log_path).unwrap();
        assert_eq!(log.lines().count(), 3, "header, baseline, phong: {log}");
        // Flat is known now: the next request does not ask for it.
        assert!(!request(a.handle_key(key('1'))).baseline);
        a.handle_key(key('e'));
        assert!(a.status.text.contains("session-"), "{:?}", a.status);
        let _ = std::fs::remove_dir_all(a.settings.log_path.parent().unwrap().parent().unwrap());
    }

    #[test]
    fn the_worker_finishes_the_newest_request_into_the_table() {
        let mut a = app();
        let w = Worker::start();
        for c in ['5', 'l', '1'] {
            if let Some(Command::Render(r)) = a.handle_key(key(c)) {
                w.submit(*r);
            }
        }
        let deadline = std::time::Instant::now() + Duration::from_secs(60);
        while a.active.is_some() && std::time::Instant::now() < deadline {
            if let Some(e) = w.wait_event(Duration::from_millis(50)) {
                a.on_event(e);
            }
        }
        assert_eq!(a.active, None, "{:?}", a.status);
        assert_eq!(a.table.rows.len(), 1, "only the newest request lands");
        assert_eq!(a.table.rows[0].method, "flat");
        let _ = std::fs::remove_dir_all(a.settings.log_path.parent().unwrap().parent().unwrap());
    }

    #[test]
    fn a_bad_mesh_and_an_unknown_method_show_in_the_status_line() {
        let dir = std::env::temp_dir().join(format!("lagrt-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("bad.obj");
        std::fs::write(&bad, "v 0 0 0\nf 1 2 3\n").unwrap();
        let mut a = app();
        a.meshes.push(MeshEntry::load(bad.to_str().unwrap()));
        a.handle_key(key('/'));
        a.handle_key(key('b'));
        assert!(matches!(
            a.handle_key(key('a')),
            None | Some(Command::Cancel)
        ));
        assert_eq!(a.selected_mesh().unwrap().label, "bad.obj");
        assert!(a.status.error);
        assert!(a.status.text.contains("bad.obj"), "{:?}", a.status);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn e_without_an_experiment_file_says_so() {
        let mut a = app();
        a.apply(Action::Experiment);
        assert!(a.status.error);
        assert!(
            a.status.text.contains("no experiment file") && a.status.text.contains("paper.toml"),
            "{:?}",
            a.status
        );
        assert!(a.experiment.is_none());
        // Esc with neither a render nor an experiment does nothing.
        assert!(a.handle_key(code(KeyCode::Esc)).is_none());
    }

    /// An app whose `E` runs a tiny experiment file: 1 mesh x 1 method at 16x16.
    fn app_with_tiny_experiment(name: &str) -> (App, PathBuf) {
        let dir = std::env::temp_dir().join(format!("lagrt-app-exp-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("tiny.toml");
        std::fs::write(
            &file,
            "name = \"tiny\"\nwidth = 16\nheight = 16\nthreads = 1\nwarmup = 0\nrepeats = 1\n\
             methods = [\"flat\"]\n[[meshes]]\nname = \"ico\"\nsource = \"builtin:icosphere:1\"\n",
        )
        .unwrap();
        let mut a = app();
        a.settings.out_dir = dir.join("results");
        a.settings.experiment_file = file;
        (a, dir)
    }

    /// Tick until the experiment thread ends (or a minute passes).
    fn wait_for_experiment(a: &mut App) {
        let deadline = Instant::now() + Duration::from_secs(60);
        while a.experiment.is_some() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
            a.tick();
        }
        assert!(
            a.experiment.is_none(),
            "the experiment did not end: {:?}",
            a.status
        );
    }

    #[test]
    fn e_runs_the_experiment_in_the_background_and_names_the_folder() {
        let (mut a, dir) = app_with_tiny_experiment("run");
        let out = dir.join("results/tiny");
        assert_eq!(a.experiment_out_dir(), out);
        assert!(a.handle_key(key('E')).is_none());
        assert!(a.experiment.is_some(), "{:?}", a.status);
        assert!(a.status.text.contains("started"), "{:?}", a.status);
        // The UI keeps answering keys; E again says it is running.
        assert!(a.handle_key(key('5')).is_some());
        a.handle_key(key('E'));
        if let Some(x) = &a.experiment {
            assert!(
                a.status.text.starts_with("already running"),
                "{:?}",
                a.status
            );
            assert!(x.line().contains("jobs"));
        }
        wait_for_experiment(&mut a);
        assert!(!a.status.error, "{:?}", a.status);
        assert!(a.status.text.contains("experiment done"), "{:?}", a.status);
        assert!(
            a.status.text.contains(&out.display().to_string()),
            "{:?}",
            a.status
        );
        let runs = std::fs::read_to_string(out.join("runs.csv")).unwrap();
        assert_eq!(runs.lines().count(), 2, "header and one run: {runs}");
        assert!(out.join("faces.csv").exists());
        // A rerun resumes: the job is done already, and it says where it wrote again.
        a.handle_key(key('E'));
        wait_for_experiment(&mut a);
        assert!(a.status.text.contains("experiment done"), "{:?}", a.status);
        let runs = std::fs::read_to_string(out.join("runs.csv")).unwrap();
        assert_eq!(runs.lines().count(), 2, "{runs}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn esc_cancels_the_render_first_then_the_experiment() {
        let (mut a, dir) = app_with_tiny_experiment("cancel");
        a.handle_key(key('E'));
        let x = a.experiment.clone().expect("started");
        // A render runs: Esc cancels it, not the experiment.
        request(a.handle_key(key('5')));
        assert!(matches!(
            a.handle_key(code(KeyCode::Esc)),
            Some(Command::Cancel)
        ));
        assert!(!x.cancel.load(Ordering::Relaxed));
        a.on_event(Event::Cancelled {
            id: a.active.unwrap(),
        });
        // No render: Esc cancels the experiment after its current run.
        assert!(a.handle_key(code(KeyCode::Esc)).is_none());
        if a.experiment.is_some() {
            assert!(x.cancel.load(Ordering::Relaxed));
            assert!(
                a.status.text.contains("cancelling the experiment"),
                "{:?}",
                a.status
            );
            assert!(x.line().contains("cancelling after this run"));
        }
        wait_for_experiment(&mut a);
        // Cancelled before its only job, or that job had finished already.
        assert!(
            a.status.text.contains("experiment cancelled")
                || a.status.text.contains("experiment done"),
            "{:?}",
            a.status
        );
        assert!(a.status.text.contains("results/tiny"), "{:?}", a.status);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn eta_formats() {
        assert_eq!(format_eta(42.4), "42 s");
        assert_eq!(format_eta(185.0), "3 min 5 s");
        assert_eq!(format_eta(3720.0), "1 h 2 min");
        assert_eq!(format_eta(-1.0), "0 s");
    }

    #[test]
    fn compare_marks_flips_and_diffs() {
        let mut a = app();
        a.apply(Action::Flip);
        assert!(a.status.error);
        let shot = |v: u8| Shot {
            label: format!("shot {v}"),
            image: Image {
                width: 2,
                height: 1,
                pixels: vec![[v; 3], [0; 3]],
            },
            coarse: false,
        };
        a.current = Some(shot(255));
        a.apply(Action::MarkA);
        a.current = Some(shot(0));
        a.apply(Action::Flip);
        assert_eq!(a.view, View::A);
        a.apply(Action::Flip);
        assert_eq!(a.view, View::Current);
        a.apply(Action::Diff);
        assert_eq!(a.view, View::Diff);
        let d = a.diff.clone().unwrap();
        assert!((d.rmse - 0.5f64.sqrt()).abs() < 1e-9);
        assert!((d.psnr - 3.0103).abs() < 1e-3);
        assert_eq!(d.image.pixels, vec![[255; 3], [0; 3]]);
        assert!(a.status.text.contains("PSNR"));
    }

    #[test]
    fn the_elapsed_time_runs_on_between_progress_events() {
        let mut a = app();
        let id = request(a.handle_key(key('5'))).id;
        a.on_event(Event::Progress {
            id,
            stage: Stage::Coarse,
            done: 0,
            total: 0,
            rays_per_second: 0.0,
            elapsed: Duration::from_secs(2),
        });
        std::thread::sleep(Duration::from_millis(20));
        a.tick();
        let p = a.progress.unwrap();
        assert!(p.elapsed >= Duration::from_millis(2020), "{p:?}");
        assert_eq!(p.stage, Stage::Coarse);
    }

    #[test]
    fn help_opens_and_any_key_closes_it() {
        let mut a = app();
        a.handle_key(key('?'));
        assert!(a.help);
        assert!(a.handle_key(key('5')).is_none());
        assert!(!a.help);
        assert_eq!(a.method.key, 1);
    }

    #[test]
    fn discovery_lists_builtins_then_obj_files() {
        let dir = std::env::temp_dir().join(format!("lagrt-disc-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        std::fs::write(dir.join("sub/b.obj"), "").unwrap();
        std::fs::write(dir.join("a.OBJ"), "").unwrap();
        std::fs::write(dir.join("notes.txt"), "").unwrap();
        let found = discover(std::slice::from_ref(&dir));
        assert_eq!(&found[..7], &BUILTIN_MESHES.map(String::from));
        assert_eq!(found.len(), 9);
        assert!(found[7].ends_with("a.OBJ") && found[8].ends_with("b.obj"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
