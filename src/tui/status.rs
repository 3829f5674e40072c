//! The status line (a message, red for errors) and the progress gauge of the running
//! render or experiment. Owns both and draws them.

use std::time::{Duration, Instant};

use ratatui::layout::{Alignment, Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::widgets::{Gauge, Paragraph};
use ratatui::Frame;

use super::jobs::ExperimentEvent;
use super::worker::Stage;

/// The status line: a message, red when it is an error.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Status {
    pub text: String,
    pub error: bool,
}

impl Status {
    pub fn info(text: impl Into<String>) -> Status {
        Status {
            text: text.into(),
            error: false,
        }
    }

    pub fn error(text: impl Into<String>) -> Status {
        Status {
            text: text.into(),
            error: true,
        }
    }

    /// Draw the message, with the key hint at the right when it fits.
    pub fn draw(&self, f: &mut Frame, area: Rect) {
        let style = if self.error {
            Style::new().fg(Color::Red).add_modifier(Modifier::BOLD)
        } else {
            Style::new()
        };
        let hint_w = if self.text.chars().count() + 17 <= area.width as usize {
            17
        } else {
            0
        };
        let [text, hint] =
            Layout::horizontal([Constraint::Min(10), Constraint::Length(hint_w)]).areas(area);
        f.render_widget(Paragraph::new(self.text.as_str()).style(style), text);
        f.render_widget(
            Paragraph::new("? help  q quit")
                .alignment(Alignment::Right)
                .style(Style::new().add_modifier(Modifier::DIM)),
            hint,
        );
    }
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

/// What the experiment run has reported so far.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ExperimentProgress {
    /// Where it writes.
    pub out_dir: String,
    pub jobs: usize,
    /// Jobs handled (run, skipped as done or over a limit, failed).
    pub done: usize,
    pub failed: usize,
    /// The job running now.
    pub label: String,
    pub eta_s: Option<f64>,
    /// Esc asked it to stop after the current run.
    pub cancelling: bool,
}

impl ExperimentProgress {
    /// Take in an event (not the end, which the app handles).
    pub fn update(&mut self, e: &ExperimentEvent) {
        match e {
            ExperimentEvent::Start { jobs } => self.jobs = *jobs,
            ExperimentEvent::Run { done, label, eta_s } => {
                self.done = *done;
                self.label = label.clone();
                self.eta_s = *eta_s;
            }
            ExperimentEvent::Done {
                done,
                failed,
                eta_s,
            } => {
                self.done = *done;
                self.failed += *failed as usize;
                if eta_s.is_some() {
                    self.eta_s = *eta_s;
                }
            }
            ExperimentEvent::End { .. } => {}
        }
    }

    /// One line of progress: jobs done/total, the job running, the ETA.
    pub fn line(&self) -> String {
        let eta = self
            .eta_s
            .map(|s| format!(", ETA {}", format_eta(s)))
            .unwrap_or_default();
        let state = if self.cancelling {
            "cancelling after this run"
        } else {
            "Esc cancels"
        };
        format!(
            "experiment {}/{} jobs{eta}  {}  -> {}  ({state})",
            self.done, self.jobs, self.label, self.out_dir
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

/// The render the app waits for: what it renders and how far it is.
#[derive(Debug, Clone, PartialEq)]
pub struct Activity {
    /// The id of the request.
    pub id: u64,
    /// `mesh method`.
    pub label: String,
    pub progress: Option<ProgressView>,
    /// When the last progress event came, and the elapsed time it reported.
    pub progress_at: Option<(Instant, Duration)>,
}

impl Activity {
    /// Advance the elapsed time between progress events (a large mesh prepares and
    /// builds its BVH for seconds before the first tile).
    pub fn tick(&mut self) {
        if let (Some(p), Some((at, elapsed))) = (&mut self.progress, self.progress_at) {
            p.elapsed = elapsed + at.elapsed();
        }
    }
}

/// Draw the gauge: the render's progress, else the experiment's, else `idle`.
pub fn draw_gauge(
    f: &mut Frame,
    area: Rect,
    render: Option<&Activity>,
    experiment: Option<&ExperimentProgress>,
) {
    let (ratio, label) = match render {
        Some(Activity {
            label,
            progress: Some(p),
            ..
        }) => {
            let stage = match p.stage {
                Stage::Prepare => "",
                Stage::Coarse => " coarse",
                Stage::Baseline => " flat baseline",
                Stage::Full => " full",
                Stage::Error => " normal error",
            };
            let ratio = p.done as f64 / p.total.max(1) as f64;
            // No tile yet: a stage starting, or the mesh loading and the method's (or the
            // baseline's) preparation and BVH build, which a kept session skips.
            let text = if p.total == 0 && p.stage != Stage::Prepare {
                format!("{label}{stage}: starting  (Esc cancels)")
            } else if p.total == 0 {
                format!(
                    "{label}{stage}: preparing the mesh and building its BVH  {:.1} s  (Esc cancels)",
                    p.elapsed.as_secs_f64()
                )
            } else {
                format!(
                    "{label}{stage} {:.0}%  {:.2} Mrays/s  {:.1} s  (Esc cancels)",
                    ratio * 100.0,
                    p.rays_per_second / 1e6,
                    p.elapsed.as_secs_f64()
                )
            };
            (ratio, text)
        }
        Some(a) => (
            0.0,
            format!(
                "{} queued: the previous render stops at its next tile",
                a.label
            ),
        ),
        None => match experiment {
            Some(x) => (x.done as f64 / x.jobs.max(1) as f64, x.line()),
            None => (0.0, "idle".to_string()),
        },
    };
    f.render_widget(
        Gauge::default()
            .ratio(ratio.clamp(0.0, 1.0))
            .label(label)
            .gauge_style(Style::new().fg(Color::Blue).bg(Color::Black)),
        area,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eta_formats() {
        assert_eq!(format_eta(42.4), "42 s");
        assert_eq!(format_eta(185.0), "3 min 5 s");
        assert_eq!(format_eta(3720.0), "1 h 2 min");
        assert_eq!(format_eta(-1.0), "0 s");
    }

    #[test]
    fn experiment_events_fill_the_progress_line() {
        let mut p = ExperimentProgress {
            out_dir: "results/paper".into(),
            ..Default::default()
        };
        p.update(&ExperimentEvent::Start { jobs: 40 });
        p.update(&ExperimentEvent::Run {
            done: 2,
            label: "ico phong".into(),
            eta_s: Some(125.0),
        });
        p.update(&ExperimentEvent::Done {
            done: 3,
            failed: true,
            eta_s: None,
        });
        assert_eq!((p.done, p.failed), (3, 1));
        assert_eq!(
            p.line(),
            "experiment 3/40 jobs, ETA 2 min 5 s  ico phong  -> results/paper  (Esc cancels)"
        );
        p.cancelling = true;
        assert!(p.line().ends_with("(cancelling after this run)"));
    }

    #[test]
    fn the_elapsed_time_runs_on_between_progress_events() {
        let mut a = Activity {
            id: 1,
            label: "x".into(),
            progress: Some(ProgressView {
                stage: Stage::Coarse,
                done: 0,
                total: 0,
                rays_per_second: 0.0,
                elapsed: Duration::from_secs(2),
            }),
            progress_at: Some((Instant::now(), Duration::from_secs(2))),
        };
        std::thread::sleep(Duration::from_millis(20));
        a.tick();
        let p = a.progress.unwrap();
        assert!(p.elapsed >= Duration::from_millis(2020), "{p:?}");
    }
}
