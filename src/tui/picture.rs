//! Pictures for the terminal and the half-block encoder: two pixels per terminal cell,
//! the upper half block `▀` with the top pixel as foreground and the bottom pixel as
//! background colour.
//!
//! Truecolor where the terminal says so (`COLORTERM=truecolor|24bit`), otherwise the
//! nearest entry of the xterm 256-colour palette (its 6x6x6 cube and grey ramp; the 16
//! system colours are left out because every terminal theme redefines them). A
//! [`Picture`] quantises its pixels once, when it is made: a redraw only samples.

use std::sync::atomic::{AtomicU64, Ordering};

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::Color;
use ratatui::widgets::Widget;

use crate::render::image_io::to_srgb8;
use crate::render::Frame;

/// The upper half block: foreground paints the top half of the cell.
pub const UPPER_HALF: &str = "▀";

/// How colours reach the terminal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColorMode {
    /// 24-bit RGB escapes.
    TrueColor,
    /// The nearest xterm-256 palette index.
    Palette256,
}

impl ColorMode {
    /// The mode a terminal announces through `COLORTERM`.
    pub fn from_colorterm(colorterm: Option<&str>) -> ColorMode {
        match colorterm {
            Some(v) if v.eq_ignore_ascii_case("truecolor") || v.eq_ignore_ascii_case("24bit") => {
                ColorMode::TrueColor
            }
            _ => ColorMode::Palette256,
        }
    }

    /// The mode of the terminal this process runs in.
    pub fn from_env() -> ColorMode {
        ColorMode::from_colorterm(std::env::var("COLORTERM").ok().as_deref())
    }

    /// The terminal colour for an sRGB pixel.
    pub fn color(self, [r, g, b]: [u8; 3]) -> Color {
        match self {
            ColorMode::TrueColor => Color::Rgb(r, g, b),
            ColorMode::Palette256 => Color::Indexed(nearest_xterm256([r, g, b])),
        }
    }
}

/// The channel levels of the xterm 6x6x6 colour cube.
const CUBE_LEVELS: [u8; 6] = [0, 95, 135, 175, 215, 255];

/// The sRGB colour of xterm-256 palette entry `index` (16..=255).
pub fn xterm256_rgb(index: u8) -> [u8; 3] {
    match index {
        16..=231 => {
            let i = index - 16;
            [i / 36, (i / 6) % 6, i % 6].map(|l| CUBE_LEVELS[l as usize])
        }
        232..=255 => [8 + 10 * (index - 232); 3],
        _ => panic!("xterm-256 index {index} is a theme colour, not a fixed one"),
    }
}

/// The xterm-256 entry (16..=255) nearest to `rgb` in squared sRGB distance.
pub fn nearest_xterm256(rgb: [u8; 3]) -> u8 {
    let dist = |i: u8| {
        xterm256_rgb(i)
            .iter()
            .zip(rgb)
            .map(|(&a, b)| (a as i32 - b as i32).pow(2))
            .sum::<i32>()
    };
    (16..=255u8).min_by_key(|&i| dist(i)).unwrap_or(16)
}

/// An 8-bit sRGB image, row-major, top row first, with its terminal colours.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Picture {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<[u8; 3]>,
    /// The terminal colour of each pixel, computed once for the colour mode.
    colors: Vec<Color>,
    /// Tells pictures apart for the caches of encoded images.
    serial: u64,
}

impl Picture {
    /// A picture of `pixels` (`width` x `height`), quantised for `mode`.
    pub fn new(width: u32, height: u32, pixels: Vec<[u8; 3]>, mode: ColorMode) -> Picture {
        static SERIAL: AtomicU64 = AtomicU64::new(0);
        let colors = pixels.iter().map(|&p| mode.color(p)).collect();
        Picture {
            width,
            height,
            pixels,
            colors,
            serial: SERIAL.fetch_add(1, Ordering::Relaxed),
        }
    }

    /// The displayed (sRGB) picture of a linear frame.
    pub fn from_frame(frame: &Frame, mode: ColorMode) -> Picture {
        let pixels = frame.rgb.iter().map(|&c| to_srgb8(c)).collect();
        Picture::new(frame.width, frame.height, pixels, mode)
    }

    /// The pixel at `(x, y)`.
    pub fn at(&self, x: u32, y: u32) -> [u8; 3] {
        self.pixels[(y * self.width + x) as usize]
    }

    /// The terminal colour of the pixel at `(x, y)`.
    pub fn color_at(&self, x: u32, y: u32) -> Color {
        self.colors[(y * self.width + x) as usize]
    }

    /// A number no other picture of this process has.
    pub fn serial(&self) -> u64 {
        self.serial
    }
}

/// A picture drawn with half blocks, scaled (nearest pixel) to fill the area: a coarse
/// preview fills the pane as the full render will.
pub struct HalfBlocks<'a> {
    pub picture: &'a Picture,
}

impl Widget for HalfBlocks<'_> {
    fn render(self, area: Rect, buf: &mut Buffer) {
        let img = self.picture;
        if img.width == 0 || img.height == 0 || area.is_empty() {
            return;
        }
        let rows_px = area.height as u32 * 2;
        let cols = area.width as u32;
        let sample = |x: u32, y_px: u32| {
            let sx = (x * img.width / cols).min(img.width - 1);
            let sy = (y_px * img.height / rows_px).min(img.height - 1);
            img.color_at(sx, sy)
        };
        for row in 0..area.height {
            for col in 0..area.width {
                let (x, y) = (col as u32, row as u32 * 2);
                buf[(area.x + col, area.y + row)]
                    .set_symbol(UPPER_HALF)
                    .set_fg(sample(x, y))
                    .set_bg(sample(x, y + 1));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_by_two_image_is_two_half_block_cells() {
        let pixels = vec![[255, 0, 0], [0, 255, 0], [0, 0, 255], [10, 20, 30]];
        let image = Picture::new(2, 2, pixels.clone(), ColorMode::TrueColor);
        let mut buf = Buffer::empty(Rect::new(0, 0, 2, 1));
        HalfBlocks { picture: &image }.render(buf.area, &mut buf);
        let left = &buf[(0, 0)];
        let right = &buf[(1, 0)];
        assert_eq!(left.symbol(), "▀");
        assert_eq!(right.symbol(), "▀");
        assert_eq!(left.fg, Color::Rgb(255, 0, 0));
        assert_eq!(left.bg, Color::Rgb(0, 0, 255));
        assert_eq!(right.fg, Color::Rgb(0, 255, 0));
        assert_eq!(right.bg, Color::Rgb(10, 20, 30));

        let image = Picture::new(2, 2, pixels, ColorMode::Palette256);
        HalfBlocks { picture: &image }.render(buf.area, &mut buf);
        assert_eq!(buf[(0, 0)].fg, Color::Indexed(196));
        assert_eq!(buf[(0, 0)].bg, Color::Indexed(21));
        assert_eq!(buf[(1, 0)].fg, Color::Indexed(46));
        assert_eq!(buf[(1, 0)].bg, Color::Indexed(233));
    }

    #[test]
    fn palette_quantisation_picks_the_nearest_entry() {
        // Exact cube and ramp entries map to themselves.
        assert_eq!(nearest_xterm256([0, 0, 0]), 16);
        assert_eq!(nearest_xterm256([255, 255, 255]), 231);
        assert_eq!(nearest_xterm256([95, 135, 175]), 16 + 36 + 2 * 6 + 3);
        assert_eq!(nearest_xterm256([128, 128, 128]), 244);
        // Off-grid colours go to the closest one, checked against every entry.
        for rgb in [[200, 30, 90], [12, 13, 14], [90, 100, 110], [250, 240, 5]] {
            let best = nearest_xterm256(rgb);
            let d = |i: u8| {
                xterm256_rgb(i)
                    .iter()
                    .zip(rgb)
                    .map(|(&a, b)| (a as i32 - b as i32).pow(2))
                    .sum::<i32>()
            };
            assert!((16..=255u8).all(|i| d(best) <= d(i)), "{rgb:?} -> {best}");
        }
        assert_eq!(nearest_xterm256([200, 30, 90]), 161);
    }

    #[test]
    fn colorterm_selects_truecolor() {
        assert_eq!(
            ColorMode::from_colorterm(Some("truecolor")),
            ColorMode::TrueColor
        );
        assert_eq!(
            ColorMode::from_colorterm(Some("24bit")),
            ColorMode::TrueColor
        );
        assert_eq!(ColorMode::from_colorterm(None), ColorMode::Palette256);
        assert_eq!(
            ColorMode::from_colorterm(Some("yes")),
            ColorMode::Palette256
        );
    }

    #[test]
    fn coarse_images_are_scaled_to_fill_the_area() {
        let image = Picture::new(1, 1, vec![[1, 2, 3]], ColorMode::TrueColor);
        let mut buf = Buffer::empty(Rect::new(0, 0, 3, 2));
        HalfBlocks { picture: &image }.render(buf.area, &mut buf);
        for c in buf.content() {
            assert_eq!((c.fg, c.bg), (Color::Rgb(1, 2, 3), Color::Rgb(1, 2, 3)));
        }
    }

    #[test]
    fn drawing_uses_the_colours_quantised_when_the_picture_was_made() {
        let mut p = Picture::new(
            1,
            2,
            vec![[200, 30, 90], [12, 13, 14]],
            ColorMode::Palette256,
        );
        assert_eq!(p.color_at(0, 0), Color::Indexed(161));
        // Change the pixels behind the picture's back: a draw must not look at them.
        p.pixels = vec![[0, 0, 0]; 2];
        let mut buf = Buffer::empty(Rect::new(0, 0, 1, 1));
        HalfBlocks { picture: &p }.render(buf.area, &mut buf);
        assert_eq!(buf[(0, 0)].fg, Color::Indexed(161));
        assert_eq!(
            buf[(0, 0)].bg,
            Color::Indexed(nearest_xterm256([12, 13, 14]))
        );
        let q = Picture::new(1, 1, vec![[1, 2, 3]], ColorMode::TrueColor);
        assert_ne!(p.serial(), q.serial());
    }
}
