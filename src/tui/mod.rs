//! The workbench TUI: pick a mesh and a method, watch it render, compare, export.
//!
//! Holds no rendering code: [`worker`] calls [`crate::flow::run`] in the background.
//! [`app`] is the state and key handling (no terminal), [`ui`] draws it, [`preview`]
//! encodes images as half blocks, [`table`] keeps the results. This module sets up the
//! terminal, restores it on exit, error or panic, and runs the event loop.

pub mod app;
pub mod preview;
pub mod table;
pub mod ui;
pub mod worker;

use std::path::PathBuf;
use std::time::Duration;

use crossterm::event::{self, Event as TermEvent};
use ratatui::DefaultTerminal;

use crate::{Error, Result};
use app::{App, Command, MeshEntry, Settings};
use worker::Worker;

/// How long the loop waits for a key before it looks at the worker again: well under the
/// 50 ms a key may take to answer.
const TICK: Duration = Duration::from_millis(20);

/// The directory of bundled meshes, relative to the current directory.
pub const ASSET_DIR: &str = "assets/meshes";

/// The options of `lagrt tui`.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// Directories to list OBJ files from, besides `assets/meshes`.
    pub dirs: Vec<PathBuf>,
    /// Where `e` exports go (default `results`); `E` writes to `<out>/paper`.
    pub out: Option<PathBuf>,
}

/// Open the workbench and run it until `q`.
pub fn run(opts: Options) -> Result<()> {
    let mut dirs = vec![PathBuf::from(ASSET_DIR)];
    dirs.extend(opts.dirs);
    let sources = app::discover(&dirs);
    eprintln!("lagrt: loading {} meshes", sources.len());
    let meshes: Vec<MeshEntry> = sources.iter().map(|s| MeshEntry::load(s)).collect();
    let mut settings = Settings::default();
    if let Some(out) = opts.out {
        settings.out_dir = out;
    }
    let mut app = App::new(meshes, settings);
    let mut terminal = setup()?;
    let result = event_loop(&mut terminal, &mut app);
    ratatui::restore();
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

fn execute(worker: &Worker, cmd: Option<Command>) {
    match cmd {
        Some(Command::Render(req)) => worker.submit(*req),
        Some(Command::Cancel) => worker.cancel(),
        None => {}
    }
}

fn event_loop(terminal: &mut DefaultTerminal, app: &mut App) -> Result<()> {
    let io = |e: std::io::Error| Error::new(format!("terminal: {e}"));
    let worker = Worker::start();
    while !app.quit {
        // Render at the preview pane's size; a resize re-renders.
        let size = terminal.size().map_err(io)?;
        let inner = ui::preview_inner(ratatui::layout::Rect::new(0, 0, size.width, size.height));
        execute(&worker, app.resize_preview((inner.width, inner.height)));
        app.tick();
        terminal.draw(|f| ui::draw(f, app)).map_err(io)?;
        if event::poll(TICK).map_err(io)? {
            if let TermEvent::Key(key) = event::read().map_err(io)? {
                execute(&worker, app.handle_key(key));
            }
        }
        while let Some(e) = worker.try_event() {
            app.on_event(e);
        }
        if !worker.is_running() {
            return Err(Error::new("the render thread stopped"));
        }
    }
    Ok(())
}
