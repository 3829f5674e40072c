//! The workbench TUI: pick a mesh and a method, watch it render, compare, export.
//!
//! Holds no rendering code: [`worker`] calls [`crate::flow::run`] in the background.
//! [`app`] is the state, made of components that own their state and draw themselves
//! ([`meshes`], [`method_panel`], [`preview`], [`compare`], [`results`], [`status`],
//! [`help`]); [`keymap`] is the one table of keys; [`jobs`] runs the render and the
//! experiment in the background and reports on the loop's one channel; [`ui`] lays the
//! screen out. This module sets up the terminal, restores it on exit, error, panic and
//! on SIGTERM, SIGHUP and SIGINT, and runs the event loop, which draws only when the state
//! changed.

pub mod app;
pub mod camera;
pub mod compare;
pub mod graphics;
pub mod help;
pub mod jobs;
pub mod keymap;
pub mod meshes;
pub mod method_panel;
pub mod picture;
pub mod preview;
pub mod results;
pub mod scene;
pub mod status;
pub mod table;
pub mod ui;
pub mod worker;

use std::path::{Path, PathBuf};
use std::sync::mpsc::Sender;
use std::time::Duration;

use ratatui::DefaultTerminal;

use crate::{Error, Result};
use app::{App, Settings};
use graphics::{Graphics, PreviewMode};
use jobs::{Event, Jobs};
use meshes::MeshEntry;

/// How long the loop waits for an event before it advances the running render's clock.
const TICK: Duration = Duration::from_millis(100);

/// The directory of bundled meshes, relative to the current directory.
pub const ASSET_DIR: &str = "assets/meshes";

/// The directory of experiment files whose meshes the list offers.
pub const EXPERIMENT_DIR: &str = "experiments";

/// The options of `lagrt tui`.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// Directories to list OBJ files from, besides `assets/meshes`.
    pub dirs: Vec<PathBuf>,
    /// Where `e` exports go (default `results`); `E` writes to `<out>/paper`.
    pub out: Option<PathBuf>,
    pub preview: PreviewMode,
}

/// The meshes the list offers: built-ins and OBJ files (loaded now), then the meshes of
/// the experiment files (loaded when first rendered); the experiment files that do not
/// load, as messages.
pub fn mesh_entries(dirs: &[PathBuf], experiments: &Path) -> (Vec<MeshEntry>, Vec<String>) {
    let mut entries: Vec<MeshEntry> = meshes::discover(dirs)
        .iter()
        .map(|s| MeshEntry::load(s))
        .collect();
    let (found, errors) = meshes::experiments(experiments);
    for e in &found {
        entries.extend(MeshEntry::of_experiment(e));
    }
    (entries, errors)
}

/// Open the workbench and run it until `q` or a signal.
pub fn run(opts: Options) -> Result<()> {
    let mut dirs = vec![PathBuf::from(ASSET_DIR)];
    dirs.extend(opts.dirs);
    eprintln!("lagrt: loading meshes");
    let (entries, errors) = mesh_entries(&dirs, Path::new(EXPERIMENT_DIR));
    let mut settings = Settings::default();
    if let Some(out) = opts.out {
        settings.out_dir = out;
    }
    // The query reads the terminal's answer from stdin: before any event is read.
    let graphics = Graphics::query(opts.preview);
    let protocol = graphics
        .as_ref()
        .map(|g| graphics::protocol_name(g.protocol()))
        .unwrap_or("halfblocks");
    let mut app = App::new(entries, settings, graphics);
    app.status = match errors.first() {
        Some(e) => status::Status::error(format!("skipped an experiment file: {e}")),
        None => status::Status::info(format!("? for help  (preview: {protocol})")),
    };
    let mut jobs = Jobs::start();
    let _signals = watch_signals(jobs.sender())?;
    let mut terminal = setup()?;
    read_terminal(jobs.sender());
    let result = event_loop(&mut terminal, &mut app, &mut jobs);
    ratatui::restore();
    // restore() leaves the alternate screen and raw mode; the cursor the terminal hid is
    // shown only when the terminal is dropped, which a signal's early exit must not wait for.
    let _ = crossterm::execute!(std::io::stdout(), crossterm::cursor::Show);
    if let Some(n) = app.signal {
        eprintln!(
            "lagrt: stopped by signal {n}; the log {} is kept",
            app.settings.log_path.display()
        );
    }
    result
}

/// Raw mode and the alternate screen, with a panic hook that restores the terminal
/// before the panic message prints.
fn setup() -> Result<DefaultTerminal> {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        ratatui::restore();
        previous(info);
    }));
    ratatui::try_init().map_err(|e| Error::new(format!("cannot open the terminal: {e}")))
}

/// A handle that stops the signal thread when dropped.
struct SignalWatch(signal_hook::iterator::Handle);

impl Drop for SignalWatch {
    fn drop(&mut self) {
        self.0.close();
    }
}

/// Turn SIGTERM, SIGHUP (the SSH connection dropped) and SIGINT into loop events, so the
/// loop ends and the terminal is restored as on `q`.
fn watch_signals(tx: Sender<Event>) -> Result<SignalWatch> {
    use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGTERM, SIGHUP, SIGINT])
        .map_err(|e| Error::new(format!("cannot watch signals: {e}")))?;
    let handle = signals.handle();
    std::thread::Builder::new()
        .name("lagrt-signals".into())
        .spawn(move || {
            for n in signals.forever() {
                if tx.send(Event::Signal(n)).is_err() {
                    break;
                }
            }
        })
        .map_err(|e| Error::new(format!("cannot watch signals: {e}")))?;
    Ok(SignalWatch(handle))
}

/// Read the terminal's events on a thread of their own into the loop's channel; the
/// thread ends with the process (or when the terminal goes away).
fn read_terminal(tx: Sender<Event>) {
    let _ = std::thread::Builder::new()
        .name("lagrt-input".into())
        .spawn(move || {
            while let Ok(e) = crossterm::event::read() {
                if tx.send(Event::Term(e)).is_err() {
                    break;
                }
            }
        });
}

fn event_loop(terminal: &mut DefaultTerminal, app: &mut App, jobs: &mut Jobs) -> Result<()> {
    let io = |e: std::io::Error| Error::new(format!("terminal: {e}"));
    // Render at the preview pane's size; a resize re-renders.
    let size = terminal.size().map_err(io)?;
    if let Some(cmd) = app.on(Event::Term(crossterm::event::Event::Resize(
        size.width,
        size.height,
    ))) {
        jobs.run(cmd);
    }
    while !app.quit {
        if app.dirty {
            terminal.draw(|f| ui::draw(f, app)).map_err(io)?;
            app.dirty = false;
        }
        match jobs.wait(TICK) {
            Some(e) => {
                if let Some(cmd) = app.on(e) {
                    jobs.run(cmd);
                }
                // Take in everything waiting before the next draw.
                while let Some(e) = jobs.try_event() {
                    if let Some(cmd) = app.on(e) {
                        jobs.run(cmd);
                    }
                }
            }
            None => app.tick(),
        }
        if !jobs.is_running() {
            return Err(Error::new("the render thread stopped"));
        }
    }
    Ok(())
}
