//! Real pixels in the terminal: sixel, kitty and iTerm2 images through ratatui-image
//! (built without libchafa), chosen from the terminal's answer to ratatui-image's query,
//! with lagrt's own half blocks ([`super::picture`]) wherever no protocol is available,
//! also inside tmux when the outer terminal's protocol cannot pass through it.

use std::cell::RefCell;

use image::{DynamicImage, RgbImage};
use ratatui::buffer::Buffer;
use ratatui::layout::{Rect, Size};
use ratatui::widgets::Widget;
use ratatui_image::picker::{Picker, ProtocolType};
use ratatui_image::protocol::Protocol;
use ratatui_image::{FontSize, Resize};

use super::picture::Picture;

/// How the preview is drawn, as `--preview` spells it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PreviewMode {
    /// The terminal's best: what it answers to the query, else half blocks.
    #[default]
    Auto,
    Halfblocks,
    Sixel,
    Kitty,
    Iterm2,
}

impl PreviewMode {
    /// The protocol to draw with, given what the terminal query found (`None`: no answer
    /// or no graphics). A protocol asked for by name is used as asked.
    pub fn protocol(self, detected: Option<ProtocolType>) -> ProtocolType {
        match self {
            PreviewMode::Auto => detected.unwrap_or(ProtocolType::Halfblocks),
            PreviewMode::Halfblocks => ProtocolType::Halfblocks,
            PreviewMode::Sixel => ProtocolType::Sixel,
            PreviewMode::Kitty => ProtocolType::Kitty,
            PreviewMode::Iterm2 => ProtocolType::Iterm2,
        }
    }
}

/// The name of a protocol as the status line and `--preview` spell it.
pub fn protocol_name(p: ProtocolType) -> &'static str {
    match p {
        ProtocolType::Halfblocks => "halfblocks",
        ProtocolType::Sixel => "sixel",
        ProtocolType::Kitty => "kitty",
        ProtocolType::Iterm2 => "iterm2",
    }
}

/// Most pixels a render makes per cell column (rows get twice as many, as cells are
/// about twice as tall as wide): more would slow every orbit step for detail the
/// preview pane cannot show at its size.
const MAX_PIXELS_PER_COLUMN: u16 = 4;

/// A graphics protocol with the font size it was found with, and the last encoded image.
pub struct Graphics {
    picker: Picker,
    /// The encoding of the last picture drawn: its serial and the area it fits.
    cache: RefCell<Option<(u64, Rect, Protocol)>>,
}

impl std::fmt::Debug for Graphics {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Graphics")
            .field("protocol", &self.picker.protocol_type())
            .field("font_size", &self.picker.font_size())
            .finish()
    }
}

impl Clone for Graphics {
    fn clone(&self) -> Self {
        Graphics {
            picker: self.picker.clone(),
            cache: RefCell::new(None),
        }
    }
}

impl Graphics {
    /// Ask the terminal (before any event is read) and choose as `mode` says; `None` for
    /// half blocks.
    pub fn query(mode: PreviewMode) -> Option<Graphics> {
        if mode == PreviewMode::Halfblocks {
            return None;
        }
        let (detected, picker) = match Picker::from_query_stdio() {
            Ok(p) => {
                let t = p.protocol_type();
                ((t != ProtocolType::Halfblocks).then_some(t), p)
            }
            Err(_) => (None, Picker::halfblocks()),
        };
        Graphics::with_picker(picker, mode.protocol(detected))
    }

    /// Draw with `protocol` at the font size `picker` knows; `None` for half blocks.
    pub fn with_picker(mut picker: Picker, protocol: ProtocolType) -> Option<Graphics> {
        if protocol == ProtocolType::Halfblocks {
            return None;
        }
        picker.set_protocol_type(protocol);
        Some(Graphics {
            picker,
            cache: RefCell::new(None),
        })
    }

    pub fn protocol(&self) -> ProtocolType {
        self.picker.protocol_type()
    }

    /// Render pixels per cell: the font's, scaled down to at most
    /// [`MAX_PIXELS_PER_COLUMN`] across.
    pub fn pixels_per_cell(&self) -> (u32, u32) {
        let FontSize { width, height } = self.picker.font_size();
        let (w, h) = (width.max(1) as u32, height.max(1) as u32);
        let across = w.min(MAX_PIXELS_PER_COLUMN as u32);
        (across, (h * across / w).max(1))
    }

    /// The terminal image of `picture` fitted into `area`, encoded once per picture and
    /// area.
    fn encode(&self, picture: &Picture, area: Rect) -> Option<Protocol> {
        let mut cache = self.cache.borrow_mut();
        if let Some((serial, at, p)) = cache.as_ref() {
            if *serial == picture.serial() && *at == area {
                return Some(p.clone());
            }
        }
        let bytes: Vec<u8> = picture.pixels.iter().flatten().copied().collect();
        let rgb = RgbImage::from_raw(picture.width, picture.height, bytes)?;
        let p = self
            .picker
            .new_protocol(
                DynamicImage::ImageRgb8(rgb),
                Size::new(area.width, area.height),
                Resize::Scale(None),
            )
            .ok()?;
        *cache = Some((picture.serial(), area, p.clone()));
        Some(p)
    }

    /// Draw `picture` into `area`; false when it could not be encoded (the caller draws
    /// half blocks instead).
    pub fn draw(&self, picture: &Picture, area: Rect, buf: &mut Buffer) -> bool {
        match self.encode(picture, area) {
            Some(p) => {
                ratatui_image::Image::new(&p).render(area, buf);
                true
            }
            None => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tui::picture::ColorMode;

    #[test]
    fn auto_takes_the_terminal_answer_and_falls_back_to_half_blocks() {
        use ProtocolType as P;
        assert_eq!(PreviewMode::Auto.protocol(None), P::Halfblocks);
        assert_eq!(PreviewMode::Auto.protocol(Some(P::Kitty)), P::Kitty);
        assert_eq!(PreviewMode::Auto.protocol(Some(P::Sixel)), P::Sixel);
        assert_eq!(
            PreviewMode::Halfblocks.protocol(Some(P::Kitty)),
            P::Halfblocks
        );
        assert_eq!(PreviewMode::Sixel.protocol(None), P::Sixel);
        assert_eq!(PreviewMode::Iterm2.protocol(Some(P::Kitty)), P::Iterm2);
        assert!(Graphics::with_picker(Picker::halfblocks(), P::Halfblocks).is_none());
    }

    fn picture() -> Picture {
        let pixels = (0..64u8).map(|i| [i * 4, 255 - i * 4, 90]).collect();
        Picture::new(8, 8, pixels, ColorMode::TrueColor)
    }

    /// The escape sequence a protocol writes into the first cell of its area.
    fn encoded(protocol: ProtocolType) -> String {
        let g = Graphics::with_picker(Picker::halfblocks(), protocol).unwrap();
        let area = Rect::new(0, 0, 4, 2);
        let mut buf = Buffer::empty(area);
        assert!(g.draw(&picture(), area, &mut buf));
        buf[(0, 0)].symbol().to_string()
    }

    #[test]
    fn the_encoders_write_their_protocols_escape_sequences() {
        let sixel = encoded(ProtocolType::Sixel);
        // DCS P1;P2;P3 q starts sixel data (after erasing the cells), ST ends it.
        assert!(sixel.contains("\x1bP9;1;0q"), "{sixel:?}");
        assert!(sixel.ends_with("\x1b\\"), "{sixel:?}");
        let kitty = encoded(ProtocolType::Kitty);
        assert!(kitty.contains("\x1b_G"), "{kitty:?}");
        let iterm = encoded(ProtocolType::Iterm2);
        assert!(iterm.contains("\x1b]1337;File="), "{iterm:?}");
    }

    #[test]
    fn a_picture_is_encoded_once_per_area() {
        let g = Graphics::with_picker(Picker::halfblocks(), ProtocolType::Sixel).unwrap();
        let p = picture();
        let area = Rect::new(0, 0, 4, 2);
        assert!(g.encode(&p, area).is_some());
        let first = g.cache.borrow().as_ref().map(|c| (c.0, c.1));
        assert_eq!(first, Some((p.serial(), area)));
        g.encode(&p, Rect::new(0, 0, 2, 1));
        assert_eq!(
            g.cache.borrow().as_ref().map(|c| c.1),
            Some(Rect::new(0, 0, 2, 1))
        );
        // 10x20 font cells: 4 x 8 render pixels per cell.
        assert_eq!(g.pixels_per_cell(), (4, 8));
    }
}
