//! Drawing the workbench from the [`App`] state: mesh list and method panel (left),
//! preview (centre), results table, progress gauge and status line (bottom), help overlay.
//!
//! Draws only; every value shown comes from the state, so screens snapshot exactly.

use ratatui::layout::{Alignment, Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{
    Block, Cell, Clear, Gauge, List, ListItem, ListState, Paragraph, Row as TableRow,
    Table as TableWidget,
};
use ratatui::Frame;

use super::app::{App, View, KEYS};
use super::preview::HalfBlocks;
use super::table::{human_bytes, Row};
use super::worker::Stage;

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
    let [list, method] = Layout::vertical([Constraint::Min(3), Constraint::Length(5)]).areas(left);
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
    draw_list(f, app, a.list);
    draw_method(f, app, a.method);
    draw_preview(f, app, a.preview);
    draw_table(f, app, a.table);
    draw_gauge(f, app, a.gauge);
    draw_status(f, app, a.status);
    if app.help {
        draw_help(f, f.area());
    }
}

fn on_off(b: bool) -> &'static str {
    if b {
        "on"
    } else {
        "off"
    }
}

fn draw_list(f: &mut Frame, app: &App, area: Rect) {
    let visible = app.visible();
    let label_w = (area.width as usize).saturating_sub(2 + 16).max(4);
    let items: Vec<ListItem> = visible
        .iter()
        .map(|&i| {
            let e = &app.meshes[i];
            let (mark, v, fcount) = match &e.mesh {
                Ok(m) => (
                    if e.warning { "!" } else { " " },
                    m.positions.len().to_string(),
                    m.face_count().to_string(),
                ),
                Err(_) => ("x", "-".into(), "-".into()),
            };
            let style = match (&e.mesh, e.warning) {
                (Err(_), _) => Style::new().fg(Color::Red),
                (_, true) => Style::new().fg(Color::Yellow),
                _ => Style::new(),
            };
            let label: String = e.label.chars().take(label_w).collect();
            ListItem::new(Line::styled(
                format!("{mark} {label:<label_w$} {v:>6} {fcount:>6}"),
                style,
            ))
        })
        .collect();
    let title = if app.filtering || !app.filter.is_empty() {
        format!(
            " Meshes /{}{} ",
            app.filter,
            if app.filtering { "_" } else { "" }
        )
    } else {
        " Meshes ".to_string()
    };
    let header = format!("  {:<label_w$} {:>6} {:>6}", "name", "verts", "faces");
    let block = Block::bordered().title(title);
    let inner = block.inner(area);
    f.render_widget(block, area);
    let [head, body] = Layout::vertical([Constraint::Length(1), Constraint::Min(0)]).areas(inner);
    f.render_widget(
        Paragraph::new(header).style(Style::new().add_modifier(Modifier::BOLD)),
        head,
    );
    let mut state =
        ListState::default().with_selected((!visible.is_empty()).then_some(app.selected));
    f.render_stateful_widget(
        List::new(items).highlight_style(Style::new().add_modifier(Modifier::REVERSED)),
        body,
        &mut state,
    );
}

fn draw_method(f: &mut Frame, app: &App, area: Rect) {
    let lines = vec![
        Line::from(vec![
            Span::raw("method "),
            Span::styled(
                format!("{} {}", app.method.key, app.method_string()),
                Style::new().add_modifier(Modifier::BOLD),
            ),
        ]),
        Line::raw(format!(
            "shadows {}  reflections {}",
            on_off(app.shadows),
            on_off(app.reflections)
        )),
        Line::raw(format!(
            "terminator fix {}  zoom {:.2}",
            on_off(app.shadow_terminator),
            app.orbit.zoom
        )),
    ];
    f.render_widget(
        Paragraph::new(lines).block(Block::bordered().title(" Method ")),
        area,
    );
}

fn draw_preview(f: &mut Frame, app: &App, area: Rect) {
    let (shot, title) = match app.view {
        View::A => (
            app.a.as_ref().map(|s| &s.image),
            app.a.as_ref().map(|s| format!(" A: {} ", s.label)),
        ),
        View::Diff => (
            app.diff.as_ref().map(|d| &d.image),
            app.diff.as_ref().map(|d| {
                format!(
                    " |A-B| max {:.3} RMSE {:.4} PSNR {:.2} dB ",
                    d.max, d.rmse, d.psnr
                )
            }),
        ),
        View::Current => (
            app.current.as_ref().map(|s| &s.image),
            app.current.as_ref().map(|s| {
                format!(
                    " {}{}{} ",
                    if app.a.is_some() { "B: " } else { "" },
                    s.label,
                    if s.coarse { " (coarse)" } else { "" }
                )
            }),
        ),
    };
    let camera = format!(
        " yaw {:.0} tilt {:.0} ",
        app.orbit.yaw_deg, app.orbit.pitch_deg
    );
    let block = Block::bordered()
        .title(title.unwrap_or_else(|| " Preview ".into()))
        .title_bottom(Line::from(camera).right_aligned());
    let inner = block.inner(area);
    f.render_widget(block, area);
    match shot {
        Some(image) => f.render_widget(
            HalfBlocks {
                image,
                mode: app.settings.color_mode,
            },
            inner,
        ),
        None => {
            let text = if app.active.is_some() {
                "rendering..."
            } else {
                "no render yet"
            };
            let [_, mid, _] = Layout::vertical([
                Constraint::Fill(1),
                Constraint::Length(1),
                Constraint::Fill(1),
            ])
            .areas(inner);
            f.render_widget(Paragraph::new(text).alignment(Alignment::Center), mid);
        }
    }
}

/// A table column: header, width, and the cell of a row.
struct Column {
    header: &'static str,
    width: u16,
    cell: fn(&Row) -> String,
}

fn opt(v: Option<f64>, f: fn(f64) -> String) -> String {
    v.map(f).unwrap_or_else(|| "-".into())
}

fn pct(v: f64) -> String {
    format!("{v:+.0}%")
}

fn columns(width: u16) -> Vec<Column> {
    let wide = width >= 112;
    let (name_w, method_w) = match width {
        140.. => (30, 28),
        112.. => (22, 20),
        _ => (12, 15),
    };
    let mut cols = vec![
        Column {
            header: "mesh",
            width: name_w,
            cell: |r| {
                r.mesh
                    .strip_prefix("builtin:")
                    .unwrap_or(&r.mesh)
                    .to_string()
            },
        },
        Column {
            header: "method",
            width: method_w,
            cell: |r| r.method.clone(),
        },
    ];
    if wide {
        cols.push(Column {
            header: "faces",
            width: 7,
            cell: |r| r.faces.to_string(),
        });
    }
    cols.push(Column {
        header: "tris",
        width: 7,
        cell: |r| r.triangles.to_string(),
    });
    if wide {
        cols.push(Column {
            header: "prep ms",
            width: 8,
            cell: |r| format!("{:.1}", r.prepare_ms),
        });
        cols.push(Column {
            header: "bvh ms",
            width: 8,
            cell: |r| format!("{:.1}", r.bvh_ms),
        });
    }
    cols.extend([
        Column {
            header: if wide { "render ms" } else { "rend ms" },
            width: if wide { 9 } else { 8 },
            cell: |r| format!("{:.1}", r.render_ms),
        },
        Column {
            header: "heap",
            width: 9,
            cell: |r| human_bytes(r.heap_peak_bytes),
        },
        Column {
            header: "+time",
            width: 7,
            cell: |r| opt(r.total_increase_pct, pct),
        },
        Column {
            header: "+heap",
            width: 7,
            cell: |r| opt(r.heap_peak_increase_pct, pct),
        },
        Column {
            header: if wide { "err deg" } else { "err" },
            width: if wide { 7 } else { 5 },
            cell: |r| opt(r.angle_mean_deg, |v| format!("{v:.2}")),
        },
    ]);
    cols
}

fn draw_table(f: &mut Frame, app: &App, area: Rect) {
    let block = Block::bordered().title(format!(" Results ({} renders) ", app.table.rows.len()));
    let inner = block.inner(area);
    let cols = columns(inner.width);
    let fit = (inner.height as usize).saturating_sub(1);
    let rows = &app.table.rows[app.table.rows.len().saturating_sub(fit)..];
    let body = rows.iter().map(|r| {
        TableRow::new(
            cols.iter()
                .enumerate()
                .map(|(i, c)| {
                    let text = (c.cell)(r);
                    // Numbers align right; names left.
                    if i < 2 {
                        Cell::from(text)
                    } else {
                        Cell::from(Line::from(text).right_aligned())
                    }
                })
                .collect::<Vec<_>>(),
        )
    });
    let header = TableRow::new(cols.iter().enumerate().map(|(i, c)| {
        if i < 2 {
            Cell::from(c.header)
        } else {
            Cell::from(Line::from(c.header).right_aligned())
        }
    }))
    .style(Style::new().add_modifier(Modifier::BOLD));
    let widths: Vec<Constraint> = cols.iter().map(|c| Constraint::Length(c.width)).collect();
    f.render_widget(
        TableWidget::new(body, widths).header(header).block(block),
        area,
    );
}

fn draw_gauge(f: &mut Frame, app: &App, area: Rect) {
    let (ratio, label) = match (&app.progress, app.active) {
        (Some(p), Some(_)) => {
            let stage = match p.stage {
                Stage::Coarse => "coarse",
                Stage::Baseline => "flat baseline",
                Stage::Full => "full",
                Stage::Error => "normal error",
            };
            let ratio = p.done as f64 / p.total.max(1) as f64;
            let label = if p.total == 0 {
                format!(
                    "{} {stage}: preparing and building the BVH  {:.1} s  (Esc cancels)",
                    app.active_label,
                    p.elapsed.as_secs_f64()
                )
            } else {
                format!(
                    "{} {stage} {:.0}%  {:.2} Mrays/s  {:.1} s  (Esc cancels)",
                    app.active_label,
                    ratio * 100.0,
                    p.rays_per_second / 1e6,
                    p.elapsed.as_secs_f64()
                )
            };
            (ratio, label)
        }
        (None, Some(_)) => (
            0.0,
            format!(
                "{} queued: the previous render stops at its next tile",
                app.active_label
            ),
        ),
        _ => match &app.experiment {
            Some(x) => {
                let p = x.snapshot();
                (p.done as f64 / p.jobs.max(1) as f64, x.line())
            }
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

fn draw_status(f: &mut Frame, app: &App, area: Rect) {
    let style = if app.status.error {
        Style::new().fg(Color::Red).add_modifier(Modifier::BOLD)
    } else {
        Style::new()
    };
    // The key hint gives way to a long message.
    let hint_w = if app.status.text.chars().count() + 17 <= area.width as usize {
        17
    } else {
        0
    };
    let [text, hint] =
        Layout::horizontal([Constraint::Min(10), Constraint::Length(hint_w)]).areas(area);
    f.render_widget(Paragraph::new(app.status.text.as_str()).style(style), text);
    f.render_widget(
        Paragraph::new("? help  q quit")
            .alignment(Alignment::Right)
            .style(Style::new().add_modifier(Modifier::DIM)),
        hint,
    );
}

fn draw_help(f: &mut Frame, area: Rect) {
    let key_w = KEYS.iter().map(|(k, _)| k.len()).max().unwrap_or(0) + 2;
    let text_w = KEYS.iter().map(|(_, t)| t.len()).max().unwrap_or(0);
    let w = ((key_w + text_w + 4) as u16).min(area.width);
    let h = (KEYS.len() as u16 + 2).min(area.height);
    let popup = Rect::new(
        area.x + (area.width - w) / 2,
        area.y + (area.height - h) / 2,
        w,
        h,
    );
    let lines: Vec<Line> = KEYS
        .iter()
        .map(|(k, t)| {
            Line::from(vec![
                Span::styled(
                    format!(" {k:<key_w$}"),
                    Style::new().add_modifier(Modifier::BOLD),
                ),
                Span::raw(*t),
            ])
        })
        .collect();
    f.render_widget(Clear, popup);
    f.render_widget(
        Paragraph::new(lines).block(Block::bordered().title(" Keys (any key closes) ")),
        popup,
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tui::app::{MeshEntry, Settings, Shot};
    use crate::tui::preview::{ColorMode, Image};
    use crate::tui::table::tests::row;
    use ratatui::backend::TestBackend;
    use ratatui::Terminal;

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
        );
        app.meshes.push(MeshEntry {
            source: "assets/meshes/broken.obj".into(),
            label: "broken.obj".into(),
            mesh: Err("broken.obj: line 3: face uses vertex 9 of 4".into()),
            warning: false,
        });
        app.method.key = 5;
        let mut flat = row("builtin:icosphere:2", "flat", 10.0, 40_000);
        flat.angle_mean_deg = Some(4.12);
        app.table.push(flat);
        app.table
            .push(row("builtin:icosphere:2", "phong", 12.5, 52_000));
        app.table.push(row("builtin:cube", "flat", 3.0, 9_000));
        app.current = Some(Shot {
            label: "icosphere:2 phong".into(),
            image: Image {
                width: 4,
                height: 4,
                pixels: (0..16u8).map(|i| [i * 16, 255 - i * 16, 128]).collect(),
            },
            coarse: false,
        });
        app.status.text = "rendered icosphere:2 phong in 12.5 ms (320 triangles)".into();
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
        app.filter = "o".into();
        app.filtering = true;
        app.selected = 2;
        app.status.text =
            "assets/meshes/broken.obj:3: face index 9 is out of range (4 vertices so far)".into();
        app.status.error = true;
        app.active = Some(9);
        app.active_label = "torus:24x12 lagrange-curve:16".into();
        app.progress = Some(crate::tui::app::ProgressView {
            stage: Stage::Full,
            done: 3,
            total: 12,
            rays_per_second: 2_000_000.0,
            elapsed: std::time::Duration::from_millis(1250),
        });
        insta::assert_snapshot!("error_80x24", screen(&app, 80, 24));
        insta::assert_snapshot!("error_160x48", screen(&app, 160, 48));
    }

    #[test]
    fn the_gauge_shows_the_experiment_while_no_render_runs() {
        let mut app = session();
        let x = crate::tui::app::ExperimentRun {
            out_dir: "results/paper".into(),
            cancel: Default::default(),
            progress: Default::default(),
        };
        {
            let mut p = x.progress.lock().unwrap();
            p.jobs = 40;
            p.done = 3;
            p.label = "ico phong".into();
            p.eta_s = Some(125.0);
        }
        app.experiment = Some(x);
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
        app.apply(crate::tui::app::Action::MarkA);
        if let Some(b) = app.current.as_mut() {
            b.label = "icosphere:2 flat".into();
            b.image.pixels[5] = [0, 0, 0];
        }
        app.apply(crate::tui::app::Action::Diff);
        insta::assert_snapshot!("diff_80x24", screen(&app, 80, 24));
        app.apply(crate::tui::app::Action::Diff);
        app.apply(crate::tui::app::Action::Flip);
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
