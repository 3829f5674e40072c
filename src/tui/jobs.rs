//! The background jobs behind one interface: the render worker and the experiment run
//! take [`Command`]s and report through one channel of [`Event`]s, the channel the event
//! loop also receives the terminal's keys and the signals on.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::Arc;
use std::time::Duration;

use super::worker::{self, Request, Worker};

/// What the app asks the jobs to do.
#[derive(Debug, Clone)]
pub enum Command {
    Render(Box<Request>),
    CancelRender,
    /// Run an experiment file into a folder.
    StartExperiment {
        file: PathBuf,
        out: PathBuf,
    },
    /// Stop the experiment after its current run.
    CancelExperiment,
}

/// What the experiment run reports.
#[derive(Debug, Clone, PartialEq)]
pub enum ExperimentEvent {
    Start {
        jobs: usize,
    },
    /// Job `done + 1` of the experiment runs now.
    Run {
        done: usize,
        label: String,
        eta_s: Option<f64>,
    },
    /// `done` jobs are handled (run, skipped or failed).
    Done {
        done: usize,
        failed: bool,
        eta_s: Option<f64>,
    },
    /// The run ended: the status line's message and whether it is an error.
    End {
        message: String,
        error: bool,
    },
}

/// Everything the event loop waits for.
#[derive(Debug, Clone)]
pub enum Event {
    Term(crossterm::event::Event),
    /// Boxed: a finished render carries its frame and record.
    Render(Box<worker::Event>),
    Experiment(ExperimentEvent),
    /// SIGTERM, SIGHUP or SIGINT arrived.
    Signal(i32),
}

/// The jobs and the channel they report on.
pub struct Jobs {
    tx: Sender<Event>,
    rx: Receiver<Event>,
    render: Worker,
    experiment: Option<Arc<AtomicBool>>,
}

impl Jobs {
    /// Start the render worker.
    pub fn start() -> Jobs {
        let (tx, rx) = mpsc::channel();
        let to_loop = tx.clone();
        let render = Worker::start(Box::new(move |e| {
            let _ = to_loop.send(Event::Render(Box::new(e)));
        }));
        Jobs {
            tx,
            rx,
            render,
            experiment: None,
        }
    }

    /// A sender into the loop's channel (for the terminal and signal threads).
    pub fn sender(&self) -> Sender<Event> {
        self.tx.clone()
    }

    /// Carry out `cmd`.
    pub fn run(&mut self, cmd: Command) {
        match cmd {
            Command::Render(req) => self.render.submit(*req),
            Command::CancelRender => self.render.cancel(),
            Command::StartExperiment { file, out } => {
                let cancel = Arc::new(AtomicBool::new(false));
                self.experiment = Some(Arc::clone(&cancel));
                let tx = self.tx.clone();
                let spawned = std::thread::Builder::new()
                    .name("lagrt-experiment".into())
                    .spawn({
                        let tx = tx.clone();
                        move || run_experiment(&file, out, &cancel, &tx)
                    });
                if let Err(e) = spawned {
                    let _ = tx.send(Event::Experiment(ExperimentEvent::End {
                        message: format!("cannot start the experiment: {e}"),
                        error: true,
                    }));
                }
            }
            Command::CancelExperiment => {
                if let Some(c) = &self.experiment {
                    c.store(true, Ordering::Relaxed);
                }
            }
        }
    }

    /// Wait up to `timeout` for the next event.
    pub fn wait(&self, timeout: Duration) -> Option<Event> {
        self.rx.recv_timeout(timeout).ok()
    }

    /// The next event, if one is waiting.
    pub fn try_event(&self) -> Option<Event> {
        self.rx.try_recv().ok()
    }

    /// False once the render thread has ended (it only ends on a panic).
    pub fn is_running(&self) -> bool {
        self.render.is_running()
    }
}

/// Load and run the experiment `file` into `out`, reporting on `tx`.
fn run_experiment(file: &std::path::Path, out: PathBuf, cancel: &AtomicBool, tx: &Sender<Event>) {
    let send = |e| {
        let _ = tx.send(Event::Experiment(e));
    };
    let on_event = |ev: &crate::experiment::Event| {
        use crate::experiment::Event as X;
        match ev {
            X::Start { jobs, .. } => send(ExperimentEvent::Start { jobs: *jobs }),
            X::Run {
                job, label, eta_s, ..
            } => send(ExperimentEvent::Run {
                done: job - 1,
                label: label.clone(),
                eta_s: *eta_s,
            }),
            X::JobDone { job, eta_s, .. } => send(ExperimentEvent::Done {
                done: *job,
                failed: false,
                eta_s: *eta_s,
            }),
            X::Skipped { job, .. } => send(ExperimentEvent::Done {
                done: *job,
                failed: false,
                eta_s: None,
            }),
            X::Failed { job, .. } => send(ExperimentEvent::Done {
                done: *job,
                failed: true,
                eta_s: None,
            }),
            X::Wrote { .. } => {}
        }
    };
    let result = crate::experiment::Experiment::load(file).and_then(|e| {
        crate::experiment::run(
            &e,
            &crate::experiment::RunOptions {
                out_dir: Some(out.clone()),
                shard: None,
                progress: Some(&on_event),
                cancel: Some(cancel),
                exe: None,
            },
        )
    });
    let (message, error) = match result {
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
    send(ExperimentEvent::End { message, error });
}
