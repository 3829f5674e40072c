//! The screen's layout and the draw of every component into it: mesh list and method
//! panel (left), preview (centre), results table, progress gauge and status line
//! (bottom), help overlay.
//!
//! Draws only; every value shown comes from the state, so screens snapshot exactly.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::widgets::Block;
use ratatui::Frame;

use super::app::App;
use super::{help, results, status};

/// The areas of the screen.
struct Areas {
    list: Rect,
    method: Rect,
    preview: Rect,
    table: Rect,
    gauge: Rect,
    status: Rect,
}

fn areas(area: Rect) -> Areas {
    let table_h = if area.height >= 40 { 12 } else { 7 };
    let [main, table, gauge, status] = Layout::vertical([
        Constraint::Min(6),
        Constraint::Length(table_h),
        Constraint::Length(1),
        Constraint::Length(1),
    ])
    .areas(area);
    let left_w = if area.width >= 120 { 36 } else { 30 };
    let [left, preview] =
        Layout::horizontal([Constraint::Length(left_w), Constraint::Min(10)]).areas(main);
    let [list, method] = Layout::vertical([Constraint::Min(3), Constraint::Length(6)]).areas(left);
    Areas {
        list,
        method,
        preview,
        table,
        gauge,
        status,
    }
}

/// The preview pane's inner area (inside its border) for a screen of `area`: the size
/// renders are made at.
pub fn preview_inner(area: Rect) -> Rect {
    Block::bordered().inner(areas(area).preview)
}

/// Draw the whole screen.
pub fn draw(f: &mut Frame, app: &App) {
    let a = areas(f.area());
    app.meshes.draw(f, a.list);
    app.panel.draw(f, a.method, app.orbit.zoom);
    app.preview
        .draw(f, a.preview, &app.compare, &app.orbit, app.render.is_some());
    results::draw(f, &app.table, a.table);
    status::draw_gauge(f, a.gauge, app.render.as_ref(), app.experiment.as_ref());
    app.status.draw(f, a.status);
    if app.help {
        help::draw(f, f.area());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tui::app::Settings;
    use crate::tui::compare::Shot;
    use crate::tui::keymap::Action;
    use crate::tui::meshes::{LazyMesh, MeshEntry};
    use crate::tui::picture::ColorMode;
    use crate::tui::status::{Activity, ExperimentProgress, ProgressView};
    use crate::tui::table::tests::row;
    use crate::tui::worker::Stage;
    use glam::Vec3;
    use ratatui::backend::TestBackend;
    use ratatui::style::Color;
    use ratatui::Terminal;
    use std::sync::Arc;

    /// A session with fixed values: two meshes, a finished render, three rows.
    fn session() -> App {
        let mut app = App::new(
            ["builtin:icosphere:2", "builtin:cube", "builtin:torus:24x12"]
                .iter()
                .map(|s| MeshEntry::load(s))
                .collect(),
            Settings {
                color_mode: ColorMode::Palette256,
                ..Settings::default()
            },
            None,
        );
        let broken = MeshEntry {
            source: "assets/meshes/broken.obj".into(),
            label: "broken.obj".into(),
            mesh: Arc::new(LazyMesh::new(|| {
                Err(crate::Error::new(
                    "broken.obj: line 3: face uses vertex 9 of 4",
                ))
            })),
        };
        let _ = broken.mesh.load();
        app.meshes.entries.push(broken);
        app.meshes.entries.push(MeshEntry {
            source: "paper: builtin:cube pre loop:1".into(),
            label: "m1-cube".into(),
            mesh: Arc::new(LazyMesh::new(|| crate::mesh::load("builtin:cube"))),
        });
        app.panel.choice.key = 5;
        let mut flat = row("builtin:icosphere:2", "flat", 10.0, 40_000);
        flat.versus.normal_err_mean_deg = Some(4.12);
        app.table.push(flat);
        app.table
            .push(row("builtin:icosphere:2", "phong", 12.5, 52_000));
        app.table.push(row("builtin:cube", "flat", 3.0, 9_000));
        let mut frame = crate::render::Frame::new(4, 4, Vec3::ZERO);
        for (i, c) in frame.rgb.iter_mut().enumerate() {
            let v = i as f32 / 15.0;
            *c = Vec3::new(v * v, (1.0 - v).powi(2), 0.2);
        }
        app.preview.current = Some(Shot::new(
            "icosphere:2 phong".into(),
            frame,
            false,
            ColorMode::Palette256,
        ));
        app.status.text =
            "icosphere:2 phong in 31 ms: render 10.5 ms, method total 12.5 ms (320 triangles)"
                .into();
        app
    }

    fn screen(app: &App, w: u16, h: u16) -> String {
        let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
        t.draw(|f| draw(f, app)).unwrap();
        let buf = t.backend().buffer();
        (0..h)
            .map(|y| {
                (0..w)
                    .map(|x| buf[(x, y)].symbol())
                    .collect::<String>()
                    .trim_end()
                    .to_string()
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    #[test]
    fn main_screen() {
        let app = session();
        insta::assert_snapshot!("main_80x24", screen(&app, 80, 24));
        insta::assert_snapshot!("main_160x48", screen(&app, 160, 48));
    }

    #[test]
    fn help_overlay() {
        let mut app = session();
        app.help = true;
        insta::assert_snapshot!("help_80x24", screen(&app, 80, 24));
        insta::assert_snapshot!("help_160x48", screen(&app, 160, 48));
    }

    #[test]
    fn error_in_the_status_line_and_a_render_in_progress() {
        let mut app = session();
        app.meshes.filter = "o".into();
        app.meshes.filtering = true;
        app.meshes.selected = 2;
        app.status.text =
            "assets/meshes/broken.obj:3: face index 9 is out of range (4 vertices so far)".into();
        app.status.error = true;
        app.render = Some(Activity {
            id: 9,
            label: "torus:24x12 lagrange-curve:16".into(),
            progress: Some(ProgressView {
                stage: Stage::Full,
                done: 3,
                total: 12,
                rays_per_second: 2_000_000.0,
                elapsed: std::time::Duration::from_millis(1250),
            }),
            progress_at: None,
        });
        insta::assert_snapshot!("error_80x24", screen(&app, 80, 24));
        insta::assert_snapshot!("error_160x48", screen(&app, 160, 48));
    }

    #[test]
    fn the_gauge_shows_the_experiment_while_no_render_runs() {
        let mut app = session();
        app.experiment = Some(ExperimentProgress {
            out_dir: "results/paper".into(),
            jobs: 40,
            done: 3,
            label: "ico phong".into(),
            eta_s: Some(125.0),
            ..Default::default()
        });
        let s = screen(&app, 160, 48);
        assert!(
            s.contains("experiment 3/40 jobs, ETA 2 min 5 s  ico phong  -> results/paper"),
            "{s}"
        );
        assert!(!s.contains("idle"));
    }

    #[test]
    fn tiny_terminals_draw_without_panicking() {
        let mut app = session();
        for (w, h) in [(1, 1), (20, 8), (40, 12)] {
            app.help = false;
            screen(&app, w, h);
            app.help = true;
            screen(&app, w, h);
        }
    }

    #[test]
    fn compare_view() {
        let mut app = session();
        app.apply(Action::MarkA);
        if let Some(b) = app.preview.current.as_mut() {
            let mut frame = (*b.frame).clone();
            frame.rgb[5] = Vec3::ZERO;
            *b = Shot::new(
                "icosphere:2 flat".into(),
                frame,
                false,
                ColorMode::Palette256,
            );
        }
        app.apply(Action::Diff);
        insta::assert_snapshot!("diff_80x24", screen(&app, 80, 24));
        app.apply(Action::Diff);
        app.apply(Action::Flip);
        insta::assert_snapshot!("flip_a_80x24", screen(&app, 80, 24));
    }

    #[test]
    fn the_preview_fills_its_pane_with_half_blocks_and_palette_colours() {
        let app = session();
        let mut t = Terminal::new(TestBackend::new(80, 24)).unwrap();
        t.draw(|f| draw(f, &app)).unwrap();
        let inner = preview_inner(Rect::new(0, 0, 80, 24));
        let buf = t.backend().buffer();
        for y in inner.top()..inner.bottom() {
            for x in inner.left()..inner.right() {
                assert_eq!(buf[(x, y)].symbol(), "▀");
                assert!(matches!(buf[(x, y)].fg, Color::Indexed(16..=255)));
            }
        }
        let (w, h) = (inner.width, inner.height);
        assert_eq!((w, h), (48, 13));
    }
}
