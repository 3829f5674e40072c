//! The help overlay, drawn from the key map (the table key handling reads) and the keys
//! of the filter.

use ratatui::layout::Rect;
use ratatui::style::{Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Clear, Paragraph};
use ratatui::Frame;

use super::keymap::KEYMAP;

/// Draw the overlay centred in `area`, cut to fit.
pub fn draw(f: &mut Frame, area: Rect) {
    let key_w = KEYMAP.iter().map(|b| b.label.len()).max().unwrap_or(0) + 2;
    let text_w = KEYMAP.iter().map(|b| b.help.len()).max().unwrap_or(0);
    let w = ((key_w + text_w + 4) as u16).min(area.width);
    let h = (KEYMAP.len() as u16 + 2).min(area.height);
    let popup = Rect::new(
        area.x + (area.width - w) / 2,
        area.y + (area.height - h) / 2,
        w,
        h,
    );
    let lines: Vec<Line> = KEYMAP
        .iter()
        .map(|b| {
            Line::from(vec![
                Span::styled(
                    format!(" {:<key_w$}", b.label),
                    Style::new().add_modifier(Modifier::BOLD),
                ),
                Span::raw(b.help),
            ])
        })
        .collect();
    f.render_widget(Clear, popup);
    f.render_widget(
        Paragraph::new(lines).block(Block::bordered().title(" Keys (any key closes) ")),
        popup,
    );
}
