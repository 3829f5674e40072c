//! The preview pane: the current render (coarse while it runs), A or the difference heat
//! map, drawn with half blocks or a terminal graphics protocol. Owns the current shot and
//! the graphics state, and draws itself.

use ratatui::layout::{Alignment, Constraint, Layout, Rect};
use ratatui::text::Line;
use ratatui::widgets::{Block, Paragraph};
use ratatui::Frame;

use super::camera::Orbit;
use super::compare::{Compare, Shot, View};
use super::graphics::Graphics;
use super::picture::{ColorMode, HalfBlocks, Picture};

/// The preview component.
#[derive(Debug, Clone)]
pub struct Preview {
    pub current: Option<Shot>,
    pub color_mode: ColorMode,
    /// A graphics protocol; `None` draws half blocks.
    pub graphics: Option<Graphics>,
    /// The pane's inner size in cells.
    pub cells: (u16, u16),
}

impl Preview {
    pub fn new(color_mode: ColorMode, graphics: Option<Graphics>) -> Preview {
        Preview {
            current: None,
            color_mode,
            graphics,
            cells: (0, 0),
        }
    }

    /// The render size in pixels: the pane at the protocol's pixels per cell (two rows
    /// per cell for half blocks).
    pub fn pixels(&self) -> (u32, u32) {
        let (cw, ch) = self
            .graphics
            .as_ref()
            .map(Graphics::pixels_per_cell)
            .unwrap_or((1, 2));
        (self.cells.0 as u32 * cw, self.cells.1 as u32 * ch)
    }

    /// Draw the view `compare` selects, titled with what it shows; the orbit at the
    /// bottom; `busy` says a render is on its way when there is no image yet.
    pub fn draw(&self, f: &mut Frame, area: Rect, compare: &Compare, orbit: &Orbit, busy: bool) {
        let (picture, title): (Option<&Picture>, Option<String>) = match compare.view {
            View::A => (
                compare.a.as_ref().map(|s| &s.picture),
                compare.a.as_ref().map(|s| format!(" A: {} ", s.label)),
            ),
            View::Diff => (
                compare.diff.as_ref().map(|d| &d.picture),
                compare.diff.as_ref().map(|d| {
                    format!(
                        " |A-B| max {:.3} RMSE {:.4} PSNR {:.2} dB ",
                        d.max, d.rmse, d.psnr
                    )
                }),
            ),
            View::Current => (
                self.current.as_ref().map(|s| &s.picture),
                self.current.as_ref().map(|s| {
                    format!(
                        " {}{}{} ",
                        if compare.a.is_some() { "B: " } else { "" },
                        s.label,
                        if s.coarse { " (coarse)" } else { "" }
                    )
                }),
            ),
        };
        let camera = format!(" yaw {:.0} tilt {:.0} ", orbit.yaw_deg, orbit.pitch_deg);
        // How the preview reaches the terminal, so a user (and the tmux test) can tell a
        // real-pixel protocol from the half-block fallback.
        let protocol = self.graphics.as_ref().map_or("halfblocks", |g| {
            super::graphics::protocol_name(g.protocol())
        });
        let block = Block::bordered()
            .title(title.unwrap_or_else(|| " Preview ".into()))
            .title_bottom(Line::from(format!(" preview: {protocol} ")).left_aligned())
            .title_bottom(Line::from(camera).right_aligned());
        let inner = block.inner(area);
        f.render_widget(block, area);
        match picture {
            Some(p) => {
                let drawn = self
                    .graphics
                    .as_ref()
                    .is_some_and(|g| g.draw(p, inner, f.buffer_mut()));
                if !drawn {
                    f.render_widget(HalfBlocks { picture: p }, inner);
                }
            }
            None => {
                let text = if busy {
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
}
