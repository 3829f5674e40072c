//! The workbench's state, free of any terminal: the components (mesh list, method panel,
//! preview, compare, results, status, help) and the glue between them. Keys become
//! [`Action`]s through the [`keymap`], actions change components and may yield a
//! [`Command`] for the background jobs; the jobs' [`Event`]s fill the preview, the
//! progress and the results. Every change that shows on screen sets [`App::dirty`]: the
//! loop redraws only then.

use std::path::PathBuf;

use crossterm::event::{Event as TermEvent, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};

use super::camera::Orbit;
use super::compare::{Compare, Shot};
use super::graphics::Graphics;
use super::jobs::{Command, Event, ExperimentEvent};
use super::keymap::{self, Action};
use super::meshes::{ListChange, MeshEntry, MeshList};
use super::method_panel::MethodPanel;
use super::picture::ColorMode;
use super::preview::Preview;
use super::status::{Activity, ExperimentProgress, ProgressView, Status};
use super::table::{self, Row, Setting, Table};
use super::worker::{self, Request};
use crate::measure::record::unix_now;
use crate::method::Method;

/// The experiment `E` runs, relative to the current directory.
pub const PAPER_EXPERIMENT: &str = "experiments/paper.toml";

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
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            out_dir: PathBuf::from("results"),
            log_path: PathBuf::from(table::LOG_PATH),
            color_mode: ColorMode::from_env(),
            experiment_file: PathBuf::from(PAPER_EXPERIMENT),
        }
    }
}

/// The workbench's state.
#[derive(Debug, Clone)]
pub struct App {
    pub settings: Settings,
    pub meshes: MeshList,
    pub panel: MethodPanel,
    pub orbit: Orbit,
    pub preview: Preview,
    pub compare: Compare,
    pub table: Table,
    pub status: Status,
    pub help: bool,
    /// The render the app waits for.
    pub render: Option<Activity>,
    /// The experiment `E` started, while it runs.
    pub experiment: Option<ExperimentProgress>,
    pub quit: bool,
    /// The signal that ended the session, if one did.
    pub signal: Option<i32>,
    /// Something on screen changed since the last draw.
    pub dirty: bool,
    next_id: u64,
}

impl App {
    /// A workbench over `meshes`, first mesh and flat selected, drawn with half blocks
    /// unless `graphics` is given.
    pub fn new(meshes: Vec<MeshEntry>, settings: Settings, graphics: Option<Graphics>) -> App {
        App {
            preview: Preview::new(settings.color_mode, graphics),
            settings,
            meshes: MeshList::new(meshes),
            panel: MethodPanel::default(),
            orbit: Orbit::default(),
            compare: Compare::default(),
            table: Table::default(),
            status: Status::info("? for help"),
            help: false,
            render: None,
            experiment: None,
            quit: false,
            signal: None,
            dirty: true,
            next_id: 0,
        }
    }

    /// The method string of the current choice.
    pub fn method_string(&self) -> String {
        self.panel.choice.method_string()
    }

    fn info(&mut self, text: impl Into<String>) {
        self.status = Status::info(text);
    }

    fn error(&mut self, text: impl Into<String>) {
        self.status = Status::error(text);
    }

    /// Take in anything the loop received; a command for the jobs if it asks for one.
    pub fn on(&mut self, event: Event) -> Option<Command> {
        match event {
            Event::Term(TermEvent::Key(k)) => self.handle_key(k),
            Event::Term(TermEvent::Resize(w, h)) => {
                let inner = super::ui::preview_inner(ratatui::layout::Rect::new(0, 0, w, h));
                self.resize_preview((inner.width, inner.height))
            }
            Event::Term(_) => None,
            Event::Render(e) => {
                self.on_render(*e);
                None
            }
            Event::Experiment(e) => {
                self.on_experiment(e);
                None
            }
            Event::Signal(n) => {
                self.quit = true;
                self.signal = Some(n);
                None
            }
        }
    }

    /// Handle a key: the filter and the help take keys first, then the key map.
    pub fn handle_key(&mut self, key: KeyEvent) -> Option<Command> {
        if key.kind == KeyEventKind::Release {
            return None;
        }
        if key.modifiers.contains(KeyModifiers::CONTROL) && key.code == KeyCode::Char('c') {
            return self.apply(Action::Quit);
        }
        if self.help {
            self.help = false;
            self.dirty = true;
            self.quit = key.code == KeyCode::Char('q');
            return None;
        }
        if self.meshes.filtering {
            return match self.meshes.filter_key(key.code) {
                ListChange::None => None,
                ListChange::Redraw => {
                    self.dirty = true;
                    None
                }
                ListChange::Selected => {
                    self.dirty = true;
                    self.request()
                }
            };
        }
        keymap::action(key.code).and_then(|a| self.apply(a))
    }

    /// Change the state as `action` says; a command when the render or a job changes.
    pub fn apply(&mut self, action: Action) -> Option<Command> {
        self.dirty = true;
        let fx = &mut self.panel.effects;
        match action {
            Action::Quit => {
                self.quit = true;
                None
            }
            Action::Up | Action::Down => match self.meshes.step(action == Action::Down) {
                ListChange::Selected => self.request(),
                _ => None,
            },
            Action::StartFilter => {
                self.meshes.filtering = true;
                None
            }
            Action::Method(k) => {
                self.panel.choice.select(k);
                self.request()
            }
            Action::Param(up) => {
                if self.panel.choice.step(up) {
                    self.request()
                } else {
                    self.info(format!("{} has no level or samples", self.method_string()));
                    None
                }
            }
            Action::ToggleShadows => {
                fx.shadows = !fx.shadows;
                self.request()
            }
            Action::ToggleReflections => {
                fx.reflections = !fx.reflections;
                self.request()
            }
            Action::ToggleTerminator => {
                fx.shadow_terminator = !fx.shadow_terminator;
                self.request()
            }
            Action::ToggleGround => {
                fx.ground = !fx.ground;
                self.request()
            }
            Action::CycleSpp => {
                self.panel.cycle_spp();
                self.request()
            }
            Action::CycleSmoothAngle => {
                self.panel.cycle_smooth_angle();
                self.request()
            }
            Action::Orbit(deg) => {
                self.orbit.orbit(deg);
                self.request()
            }
            Action::Tilt(deg) => {
                self.orbit.tilt(deg);
                self.request()
            }
            Action::Zoom(f) => {
                self.orbit.zoom_by(f);
                self.request()
            }
            Action::ResetCamera => {
                self.orbit = Orbit::default();
                self.request()
            }
            Action::Cancel => self.cancel(),
            Action::MarkA => {
                self.status = match self.compare.mark(self.preview.current.as_ref()) {
                    Ok(m) => Status::info(m),
                    Err(e) => Status::error(e),
                };
                None
            }
            Action::Flip => {
                if let Err(e) = self.compare.flip() {
                    self.error(e);
                }
                None
            }
            Action::Diff => {
                match self
                    .compare
                    .toggle_diff(self.preview.current.as_ref(), self.settings.color_mode)
                {
                    Ok(m) if m.is_empty() => {}
                    Ok(m) => self.info(m),
                    Err(e) => self.error(e),
                }
                None
            }
            Action::Export => {
                self.export();
                None
            }
            Action::Experiment => self.start_experiment(),
            Action::Help => {
                self.help = true;
                None
            }
        }
    }

    /// Esc: cancel the render first, else the experiment after its current run.
    fn cancel(&mut self) -> Option<Command> {
        if let Some(r) = &self.render {
            let label = r.label.clone();
            self.info(format!("cancelling {label}"));
            return Some(Command::CancelRender);
        }
        let x = self.experiment.as_mut()?;
        x.cancelling = true;
        let out = x.out_dir.clone();
        self.info(format!(
            "cancelling the experiment after the current run ({out})"
        ));
        Some(Command::CancelExperiment)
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

    /// Ask for the experiment to start, unless one runs or its file is missing.
    fn start_experiment(&mut self) -> Option<Command> {
        if let Some(x) = &self.experiment {
            let line = x.line();
            self.info(format!("already running: {line}"));
            return None;
        }
        let file = self.settings.experiment_file.clone();
        if !file.is_file() {
            self.error(format!(
                "no experiment file {} (start lagrt in the repository root)",
                file.display()
            ));
            return None;
        }
        let out = self.experiment_out_dir();
        self.info(format!(
            "experiment {} started, writing to {}",
            file.display(),
            out.display()
        ));
        self.experiment = Some(ExperimentProgress {
            out_dir: out.display().to_string(),
            ..Default::default()
        });
        Some(Command::StartExperiment { file, out })
    }

    /// Export the table to `out_dir/session-...csv` and name it in the status line.
    fn export(&mut self) {
        match table::export(&self.settings.out_dir, &self.table.rows, unix_now()) {
            Ok(p) => {
                let n = self.table.rows.len();
                self.info(format!("exported {n} rows to {}", p.display()));
            }
            Err(e) => self.error(format!("export failed: {e}")),
        }
    }

    /// The pane changed size: re-render at its resolution.
    pub fn resize_preview(&mut self, cells: (u16, u16)) -> Option<Command> {
        if cells == self.preview.cells {
            return None;
        }
        self.preview.cells = cells;
        self.dirty = true;
        self.request()
    }

    /// A request for the selected mesh at the current settings, replacing any earlier.
    pub fn request(&mut self) -> Option<Command> {
        let (w, h) = self.preview.pixels();
        let entry = self.meshes.selected()?.clone();
        if let Some(Err(e)) = entry.mesh.get() {
            self.error(e.clone());
            self.render = None;
            return Some(Command::CancelRender);
        }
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
        let fx = self.panel.effects;
        // A mesh not loaded yet has no flat row either.
        let baseline = match entry.mesh.get() {
            Some(Ok(l)) => {
                let spp = self.panel.spp.get();
                let setting = Setting::new(&l.mesh.name, (w, h), spp, fx, &self.orbit);
                self.table.flat_at(&setting).is_none()
            }
            _ => true,
        };
        self.render = Some(Activity {
            id,
            label: format!("{} {}", entry.label, method),
            progress: None,
            progress_at: None,
        });
        Some(Command::Render(Box::new(Request {
            id,
            mesh: entry.mesh,
            method,
            orbit: self.orbit,
            effects: fx,
            size: (w, h),
            spp: self.panel.spp,
            smooth_angle: self.panel.smooth_angle,
            baseline,
        })))
    }

    /// Advance the elapsed time of the running render; it shows, so it asks for a draw.
    pub fn tick(&mut self) {
        if let Some(r) = &mut self.render {
            r.tick();
            self.dirty |= r.progress.is_some();
        }
    }

    fn shot(&self, frame: crate::render::Frame, coarse: bool) -> Shot {
        let label = self.render.as_ref().map(|r| r.label.clone());
        Shot::new(
            label.unwrap_or_default(),
            frame,
            coarse,
            self.settings.color_mode,
        )
    }

    /// Take in what the render worker reports; events of superseded requests are dropped.
    pub fn on_render(&mut self, event: worker::Event) {
        use worker::Event as W;
        let id = match &event {
            W::Coarse { id, .. }
            | W::Progress { id, .. }
            | W::Baseline { id, .. }
            | W::Finished { id, .. }
            | W::Cancelled { id }
            | W::Failed { id, .. } => *id,
        };
        let Some(active) = &mut self.render else {
            return;
        };
        if active.id != id {
            return;
        }
        self.dirty = true;
        let label = active.label.clone();
        let row = |app: &App, record: crate::flow::RunRecord, normal_err: Option<f64>| {
            Row::new(record, &app.panel.effects, &app.orbit, normal_err)
        };
        match event {
            W::Coarse { frame, .. } => {
                self.preview.current = Some(self.shot(frame, true));
                self.compare.view = Default::default();
            }
            W::Progress {
                stage,
                done,
                total,
                rays_per_second,
                elapsed,
                ..
            } => {
                active.progress_at = Some((std::time::Instant::now(), elapsed));
                active.progress = Some(ProgressView {
                    stage,
                    done,
                    total,
                    rays_per_second,
                    elapsed,
                });
            }
            W::Baseline { record, .. } => {
                let r = row(self, record, None);
                self.log(&r);
                self.table.add_baseline(r);
            }
            W::Finished {
                frame,
                record,
                normal_err_mean_deg,
                prepared,
                elapsed,
                ..
            } => {
                self.preview.current = Some(self.shot(frame, false));
                self.render = None;
                self.compare.view = Default::default();
                let r = row(self, record, normal_err_mean_deg);
                let r = self.table.push(r).clone();
                let rec = &r.record;
                // What this key press waited for, and what the method costs in all.
                let kept = if prepared { "" } else { ", prepared earlier" };
                self.info(format!(
                    "{label} in {:.0} ms: render {:.1} ms, method total {:.1} ms{kept} ({} triangles)",
                    elapsed.as_secs_f64() * 1e3,
                    rec.render_ms,
                    rec.total_ms,
                    rec.triangles
                ));
                self.log(&r);
            }
            W::Cancelled { .. } => {
                self.render = None;
                self.info(format!("cancelled {label}"));
            }
            W::Failed { error, .. } => {
                self.render = None;
                self.error(error);
            }
        }
    }

    /// Take in what the experiment run reports.
    pub fn on_experiment(&mut self, event: ExperimentEvent) {
        self.dirty = true;
        match event {
            ExperimentEvent::End { message, error } => {
                self.experiment = None;
                self.status = Status {
                    text: message,
                    error,
                };
            }
            e => {
                if let Some(x) = &mut self.experiment {
                    x.update(&e);
                }
            }
        }
    }

    /// Append `row` to the running log; a failure goes to the status line.
    fn log(&mut self, row: &Row) {
        match table::append_log(&self.settings.log_path, row, unix_now()) {
            Ok(None) => {}
            Ok(Some(kept)) => self.info(format!(
                "{} had older columns: kept as {}, a new log begun",
                self.settings.log_path.display(),
                kept.display()
            )),
            Err(e) => self.error(format!("cannot write the log: {e}")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::Frame;
    use crate::tui::jobs::Jobs;
    use crate::tui::meshes::LazyMesh;
    use glam::Vec3;
    use std::sync::atomic::AtomicBool;
    use std::sync::{Arc, Mutex};
    use std::time::{Duration, Instant};

    fn key(c: char) -> KeyEvent {
        KeyEvent::new(KeyCode::Char(c), KeyModifiers::NONE)
    }

    fn code(c: KeyCode) -> KeyEvent {
        KeyEvent::new(c, KeyModifiers::NONE)
    }

    fn temp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!(
            "lagrt-app-{name}-{}-{:?}",
            std::process::id(),
            std::thread::current().id()
        ))
    }

    fn app() -> App {
        let dir = temp("app");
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
            },
            None,
        );
        app.preview.cells = (16, 8);
        app
    }

    fn request(cmd: Option<Command>) -> Request {
        match cmd {
            Some(Command::Render(r)) => *r,
            other => panic!("expected a render request, got {other:?}"),
        }
    }

    /// Run `req` on this thread and feed its events to the app.
    fn run_here(a: &mut App, req: &Request) {
        let events = Mutex::new(Vec::new());
        worker::run_job(
            req,
            &mut worker::Sessions::default(),
            &AtomicBool::new(false),
            &|e| events.lock().unwrap().push(e),
            None,
        );
        for e in events.into_inner().unwrap() {
            a.on_render(e);
        }
    }

    /// Carry out `cmd` and feed the jobs' events to the app until `done` holds (a minute
    /// at most).
    fn drive(a: &mut App, jobs: &mut Jobs, cmd: Option<Command>, done: impl Fn(&App) -> bool) {
        if let Some(c) = cmd {
            jobs.run(c);
        }
        let deadline = Instant::now() + Duration::from_secs(60);
        while !done(a) && Instant::now() < deadline {
            if let Some(e) = jobs.wait(Duration::from_millis(50)) {
                if let Some(c) = a.on(e) {
                    jobs.run(c);
                }
            }
        }
        assert!(done(a), "timed out: {:?}", a.status);
    }

    #[test]
    fn keys_move_the_selection_and_filter() {
        let mut a = app();
        assert_eq!(a.meshes.selected().unwrap().label, "icosphere:1");
        let r = request(a.handle_key(key('j')));
        assert_eq!(
            r.mesh.get().unwrap().as_ref().unwrap().mesh.name,
            "builtin:cube"
        );
        a.handle_key(code(KeyCode::Down));
        assert_eq!(a.meshes.selected().unwrap().label, "torus:8x6");
        assert!(a.handle_key(key('j')).is_none(), "the end of the list");
        a.handle_key(key('k'));
        assert_eq!(a.meshes.selected, 1);
        a.handle_key(key('/'));
        for c in "TOR".chars() {
            a.handle_key(key(c));
        }
        assert_eq!(a.meshes.filter, "TOR");
        assert_eq!(a.meshes.visible(), vec![2]);
        // Keys type into the filter until Enter.
        a.handle_key(key('q'));
        assert!(!a.quit);
        a.handle_key(code(KeyCode::Backspace));
        a.handle_key(code(KeyCode::Enter));
        assert!(!a.meshes.filtering);
        assert_eq!(a.meshes.filter, "TOR");
        a.handle_key(key('/'));
        a.handle_key(code(KeyCode::Esc));
        assert_eq!(a.meshes.filter, "");
        assert_eq!(a.meshes.selected().unwrap().label, "torus:8x6");
        a.handle_key(key('q'));
        assert!(a.quit);
    }

    #[test]
    fn every_method_key_requests_its_method() {
        let mut a = app();
        let strings: Vec<String> = "1234567"
            .chars()
            .map(|c| request(a.handle_key(key(c))).method.to_string())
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
        assert_eq!(
            request(a.handle_key(key('+'))).method.to_string(),
            "catmull-clark:2"
        );
        a.handle_key(key('5'));
        assert!(a.handle_key(key('+')).is_none());
        assert!(a.status.text.contains("phong has no level"));
    }

    #[test]
    fn toggles_and_camera_keys_change_the_request() {
        let mut a = app();
        let r = request(a.handle_key(key('s')));
        assert!(!r.effects.shadows && r.effects.reflections && r.effects.ground);
        assert!(!request(a.handle_key(key('r'))).effects.reflections);
        assert!(!request(a.handle_key(key('t'))).effects.shadow_terminator);
        assert!(!request(a.handle_key(key('g'))).effects.ground);
        assert_eq!(request(a.handle_key(key('a'))).spp.get(), 4);
        let creased = request(a.handle_key(key('n')));
        assert_eq!(creased.smooth_angle.get(), 30.0);
        assert_eq!(creased.spp.get(), 4);
        let home = request(a.handle_key(key('0'))).orbit;
        assert_eq!(home, Orbit::default());
        let turned = request(a.handle_key(key('l'))).orbit;
        assert_eq!(turned.yaw_deg, (home.yaw_deg + 15.0).rem_euclid(360.0));
        let tilted = request(a.handle_key(key('J'))).orbit;
        assert_eq!(tilted.pitch_deg, home.pitch_deg - 15.0);
        assert_eq!(request(a.handle_key(key(']'))).orbit.zoom, 1.25);
        for c in ['h', 'K', '['] {
            a.handle_key(key(c));
        }
        assert_eq!(a.orbit, Orbit::default());
    }

    #[test]
    fn only_keys_that_change_something_ask_for_a_redraw() {
        let mut a = app();
        a.dirty = false;
        assert!(a.handle_key(key('x')).is_none());
        let release = KeyEvent {
            kind: KeyEventKind::Release,
            ..key('l')
        };
        assert!(a.handle_key(release).is_none());
        assert!(!a.dirty, "an unbound key and a key release draw nothing");
        a.handle_key(key('l'));
        assert!(a.dirty);
        a.dirty = false;
        a.tick();
        assert!(!a.dirty, "no progress to advance yet");
        a.on_render(worker::Event::Cancelled { id: 999 });
        assert!(!a.dirty, "an event of another request");
    }

    #[test]
    fn events_of_a_superseded_request_are_dropped() {
        let mut a = app();
        let first = request(a.handle_key(key('5')));
        let second = request(a.handle_key(key('1')));
        assert!(second.id > first.id);
        a.on_render(worker::Event::Coarse {
            id: first.id,
            frame: Frame::new(2, 2, Vec3::ONE),
        });
        assert!(a.preview.current.is_none());
        a.on_render(worker::Event::Cancelled { id: first.id });
        assert_eq!(a.render.as_ref().map(|r| r.id), Some(second.id));
        assert!(matches!(
            a.apply(Action::Cancel),
            Some(Command::CancelRender)
        ));
        a.on_render(worker::Event::Cancelled { id: second.id });
        assert!(a.render.is_none());
        assert!(a.status.text.starts_with("cancelled"));
        assert!(a.apply(Action::Cancel).is_none());
    }

    #[test]
    fn a_finished_render_adds_a_row_compared_with_flat_and_logs_it() {
        let mut a = app();
        let req = request(a.handle_key(key('5')));
        assert!(req.baseline, "no flat row yet");
        run_here(&mut a, &req);
        assert!(a.render.is_none(), "{:?}", a.status);
        assert_eq!(a.table.rows.len(), 1);
        let row = &a.table.rows[0];
        assert_eq!(
            (row.record.mesh.as_str(), row.record.method.as_str()),
            ("builtin:icosphere:1", "phong")
        );
        assert!(row.versus.total_increase_pct.is_some());
        assert!(row.versus.normal_err_mean_deg.is_some());
        assert!(a.preview.current.as_ref().is_some_and(|s| !s.coarse));
        let log = std::fs::read_to_string(&a.settings.log_path).unwrap();
        assert_eq!(log.lines().count(), 3, "header, baseline, phong: {log}");
        // Flat is known now: the next request at this view does not ask for it, one
        // after an orbit does (the baseline sees what the method sees).
        assert!(!request(a.handle_key(key('1'))).baseline);
        a.handle_key(key('5'));
        assert!(request(a.handle_key(key('l'))).baseline);
        a.handle_key(key('e'));
        assert!(a.status.text.contains("session-"), "{:?}", a.status);
        let _ = std::fs::remove_dir_all(a.settings.log_path.parent().unwrap().parent().unwrap());
    }

    #[test]
    fn the_worker_finishes_the_newest_request_into_the_table() {
        let mut a = app();
        let mut jobs = Jobs::start();
        for c in ['5', 'l'] {
            if let Some(cmd) = a.handle_key(key(c)) {
                jobs.run(cmd);
            }
        }
        let last = a.handle_key(key('1'));
        drive(&mut a, &mut jobs, last, |a| a.render.is_none());
        assert_eq!(a.table.rows.len(), 1, "only the newest request lands");
        assert_eq!(a.table.rows[0].record.method, "flat");
        let _ = std::fs::remove_dir_all(a.settings.log_path.parent().unwrap().parent().unwrap());
    }

    #[test]
    fn a_bad_mesh_shows_its_error_in_the_status_line() {
        let dir = temp("bad");
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("bad.obj");
        std::fs::write(&bad, "v 0 0 0\nf 1 2 3\n").unwrap();
        let mut a = app();
        a.meshes
            .entries
            .push(MeshEntry::load(bad.to_str().unwrap()));
        a.handle_key(key('/'));
        a.handle_key(key('b'));
        // Selecting it cancels whatever rendered and names the file.
        assert!(matches!(
            a.handle_key(key('a')),
            Some(Command::CancelRender)
        ));
        assert_eq!(a.meshes.selected().unwrap().label, "bad.obj");
        assert!(a.status.error);
        assert!(a.status.text.contains("bad.obj"), "{:?}", a.status);
        assert!(a.render.is_none());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_lazy_mesh_loads_in_the_job_and_its_error_comes_back() {
        let mut a = app();
        a.meshes.entries = vec![MeshEntry {
            source: "test: nowhere.obj".into(),
            label: "nowhere".into(),
            mesh: Arc::new(LazyMesh::new(|| crate::mesh::load("nowhere.obj"))),
        }];
        let req = request(a.request());
        assert!(req.baseline);
        run_here(&mut a, &req);
        assert!(
            a.status.error && a.status.text.contains("nowhere.obj"),
            "{:?}",
            a.status
        );
        assert!(a.render.is_none());
    }

    #[test]
    fn e_without_an_experiment_file_says_so() {
        let mut a = app();
        assert!(a.apply(Action::Experiment).is_none());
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
        let dir = temp(&format!("exp-{name}"));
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

    #[test]
    fn e_runs_the_experiment_in_the_background_and_names_the_folder() {
        let (mut a, dir) = app_with_tiny_experiment("run");
        let out = dir.join("results/tiny");
        assert_eq!(a.experiment_out_dir(), out);
        let mut jobs = Jobs::start();
        let start = a.handle_key(key('E'));
        assert!(matches!(&start, Some(Command::StartExperiment { out: o, .. }) if *o == out));
        assert!(a.status.text.contains("started"), "{:?}", a.status);
        // E again says it is running, whatever the thread has reported so far.
        assert!(a.handle_key(key('E')).is_none());
        assert!(
            a.status.text.starts_with("already running: experiment"),
            "{:?}",
            a.status
        );
        drive(&mut a, &mut jobs, start, |a| a.experiment.is_none());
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
        let again = a.handle_key(key('E'));
        drive(&mut a, &mut jobs, again, |a| a.experiment.is_none());
        assert!(a.status.text.contains("experiment done"), "{:?}", a.status);
        let runs = std::fs::read_to_string(out.join("runs.csv")).unwrap();
        assert_eq!(runs.lines().count(), 2, "{runs}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn esc_cancels_the_render_first_then_the_experiment() {
        let (mut a, dir) = app_with_tiny_experiment("cancel");
        assert!(matches!(
            a.handle_key(key('E')),
            Some(Command::StartExperiment { .. })
        ));
        // A render runs: Esc cancels it, not the experiment.
        let id = request(a.handle_key(key('5'))).id;
        assert!(matches!(
            a.handle_key(code(KeyCode::Esc)),
            Some(Command::CancelRender)
        ));
        assert!(!a.experiment.as_ref().unwrap().cancelling);
        a.on_render(worker::Event::Cancelled { id });
        // No render: Esc cancels the experiment after its current run.
        assert!(matches!(
            a.handle_key(code(KeyCode::Esc)),
            Some(Command::CancelExperiment)
        ));
        let x = a.experiment.clone().unwrap();
        assert!(x.cancelling && x.line().contains("cancelling after this run"));
        assert!(
            a.status.text.contains("cancelling the experiment"),
            "{:?}",
            a.status
        );
        // The run's end, as the job reports it, ends the experiment in the app.
        a.on_experiment(ExperimentEvent::End {
            message: "experiment cancelled: finished jobs kept in results/tiny; E resumes".into(),
            error: false,
        });
        assert!(a.experiment.is_none());
        assert!(a.status.text.starts_with("experiment cancelled"));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn compare_marks_flips_and_diffs() {
        let mut a = app();
        a.apply(Action::Flip);
        assert!(a.status.error);
        let shot = |v: f32| {
            let mut f = Frame::new(2, 1, Vec3::ZERO);
            f.rgb[0] = Vec3::splat(v);
            Shot::new(format!("shot {v}"), f, false, ColorMode::TrueColor)
        };
        a.preview.current = Some(shot(1.0));
        a.apply(Action::MarkA);
        a.preview.current = Some(shot(0.0));
        a.apply(Action::Flip);
        assert_eq!(a.compare.view, crate::tui::compare::View::A);
        a.apply(Action::Diff);
        assert_eq!(a.compare.view, crate::tui::compare::View::Diff);
        assert!(a.status.text.contains("PSNR 3.01 dB"), "{:?}", a.status);
    }

    #[test]
    fn help_opens_and_any_key_closes_it() {
        let mut a = app();
        a.handle_key(key('?'));
        assert!(a.help);
        assert!(a.handle_key(key('5')).is_none());
        assert!(!a.help);
        assert_eq!(a.panel.choice.key, 1);
    }

    #[test]
    fn a_signal_quits_and_is_kept() {
        let mut a = app();
        assert!(a.on(Event::Signal(15)).is_none());
        assert!(a.quit);
        assert_eq!(a.signal, Some(15));
    }
}
