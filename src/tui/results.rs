//! The results component: the session's table of finished renders, the newest at the
//! bottom, with as many columns as the width allows.

use ratatui::layout::{Constraint, Rect};
use ratatui::style::{Modifier, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Cell, Row as TableRow, Table as TableWidget};
use ratatui::Frame;

use super::table::{human_bytes, Row, Table};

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
                let m = &r.record.mesh;
                m.strip_prefix("builtin:").unwrap_or(m).to_string()
            },
        },
        Column {
            header: "method",
            width: method_w,
            cell: |r| r.record.method.clone(),
        },
    ];
    if wide {
        cols.push(Column {
            header: "faces",
            width: 7,
            cell: |r| r.record.faces.to_string(),
        });
    }
    cols.push(Column {
        header: "tris",
        width: 7,
        cell: |r| r.record.triangles.to_string(),
    });
    if wide {
        cols.push(Column {
            header: "prep ms",
            width: 8,
            cell: |r| format!("{:.1}", r.record.prepare_ms),
        });
        cols.push(Column {
            header: "bvh ms",
            width: 8,
            cell: |r| format!("{:.1}", r.record.bvh_ms),
        });
        cols.push(Column {
            header: "spp",
            width: 3,
            cell: |r| r.record.spp.to_string(),
        });
    }
    cols.extend([
        Column {
            header: if wide { "render ms" } else { "rend ms" },
            width: if wide { 9 } else { 8 },
            cell: |r| format!("{:.1}", r.record.render_ms),
        },
        Column {
            header: "heap",
            width: 9,
            cell: |r| human_bytes(r.record.heap_peak_bytes),
        },
        Column {
            header: "+time",
            width: 7,
            cell: |r| opt(r.versus.total_increase_pct, pct),
        },
        Column {
            header: "+heap",
            width: 7,
            cell: |r| opt(r.versus.heap_peak_increase_pct, pct),
        },
        Column {
            header: if wide { "err deg" } else { "err" },
            width: if wide { 7 } else { 5 },
            cell: |r| opt(r.versus.normal_err_mean_deg, |v| format!("{v:.2}")),
        },
    ]);
    cols
}

/// Draw the newest rows that fit, with the columns the width allows.
pub fn draw(f: &mut Frame, table: &Table, area: Rect) {
    let block = Block::bordered().title(format!(" Results ({} renders) ", table.rows.len()));
    let inner = block.inner(area);
    let cols = columns(inner.width);
    let fit = (inner.height as usize).saturating_sub(1);
    let rows = &table.rows[table.rows.len().saturating_sub(fit)..];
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
