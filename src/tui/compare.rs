//! A/B comparison: a render marked as A, the flip between A and the current render B,
//! and their difference heat map with RMSE and PSNR from [`crate::measure::metrics`] on
//! the linear frames (display values, as the accuracy experiments measure them).

use std::sync::Arc;

use crate::measure::metrics;
use crate::render::image_io::linear_to_srgb;
use crate::render::Frame;

use super::picture::{ColorMode, Picture};

/// A rendered image with what it shows.
#[derive(Debug, Clone, PartialEq)]
pub struct Shot {
    /// `mesh method` of the render.
    pub label: String,
    /// The linear frame the metrics read.
    pub frame: Arc<Frame>,
    /// What the terminal shows.
    pub picture: Picture,
    /// True for the coarse preview of a render still running.
    pub coarse: bool,
}

impl Shot {
    pub fn new(label: String, frame: Frame, coarse: bool, mode: ColorMode) -> Shot {
        Shot {
            label,
            picture: Picture::from_frame(&frame, mode),
            frame: Arc::new(frame),
            coarse,
        }
    }
}

/// Which image the preview shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum View {
    /// The current render (B).
    #[default]
    Current,
    /// The marked render A.
    A,
    /// The difference heat map of A and B.
    Diff,
}

/// The difference of A and B: a heat map and its measures.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    pub picture: Picture,
    pub rmse: f64,
    /// Peak signal-to-noise ratio in dB (infinite for equal images).
    pub psnr: f64,
    /// The largest per-pixel mean channel difference, the heat map's white point (0..1).
    pub max: f64,
}

/// The heat map, RMSE and PSNR of two frames of the same size.
pub fn difference(a: &Frame, b: &Frame, mode: ColorMode) -> Option<Difference> {
    let rmse = metrics::rmse(a, b)?;
    let display = |c: glam::Vec3| c.to_array().map(linear_to_srgb);
    let per_pixel: Vec<f64> = a
        .rgb
        .iter()
        .zip(&b.rgb)
        .map(|(&p, &q)| {
            let (p, q) = (display(p), display(q));
            (0..3).map(|i| (p[i] - q[i]).abs() as f64).sum::<f64>() / 3.0
        })
        .collect();
    let max = per_pixel.iter().copied().fold(0.0, f64::max);
    let pixels = per_pixel
        .iter()
        .map(|&e| heat(if max > 0.0 { e / max } else { 0.0 }))
        .collect();
    Some(Difference {
        picture: Picture::new(a.width, a.height, pixels, mode),
        rmse,
        psnr: metrics::psnr(rmse),
        max,
    })
}

/// A black-red-yellow-white heat colour for `t` in [0, 1].
pub fn heat(t: f64) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0) * 3.0;
    let c = |x: f64| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    [c(t), c(t - 1.0), c(t - 2.0)]
}

/// The compare component: A, the view and the last difference.
#[derive(Debug, Clone, Default)]
pub struct Compare {
    pub a: Option<Shot>,
    pub diff: Option<Difference>,
    pub view: View,
}

impl Compare {
    /// Mark `b` as A; the error message when there is no finished render.
    pub fn mark(&mut self, b: Option<&Shot>) -> Result<String, String> {
        match b {
            Some(s) if !s.coarse => {
                self.a = Some(s.clone());
                self.diff = None;
                Ok(format!("A = {}", s.label))
            }
            _ => Err("no finished render to mark as A".into()),
        }
    }

    /// Flip between A and B.
    pub fn flip(&mut self) -> Result<(), String> {
        if self.a.is_none() {
            self.view = View::Current;
            return Err("mark a render as A with c first".into());
        }
        self.view = if self.view == View::A {
            View::Current
        } else {
            View::A
        };
        Ok(())
    }

    /// Show the difference of A and `b`, or leave it; the status message.
    pub fn toggle_diff(&mut self, b: Option<&Shot>, mode: ColorMode) -> Result<String, String> {
        if self.view == View::Diff {
            self.view = View::Current;
            return Ok(String::new());
        }
        match (&self.a, b) {
            (Some(a), Some(b)) if !b.coarse => match difference(&a.frame, &b.frame, mode) {
                Some(d) => {
                    let msg = format!("A - B: RMSE {:.4}, PSNR {:.2} dB", d.rmse, d.psnr);
                    self.diff = Some(d);
                    self.view = View::Diff;
                    Ok(msg)
                }
                None => Err("A and B differ in size: render B at A's size".into()),
            },
            (None, _) => Err("mark a render as A with c first".into()),
            _ => Err("no finished render B to compare with A".into()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    fn shot(v: f32) -> Shot {
        let mut f = Frame::new(2, 1, Vec3::ZERO);
        f.rgb[0] = Vec3::splat(v);
        Shot::new(format!("shot {v}"), f, false, ColorMode::TrueColor)
    }

    #[test]
    fn mark_flip_and_diff_with_the_metrics_of_the_linear_frames() {
        let mut c = Compare::default();
        assert!(c.flip().is_err());
        assert!(c.mark(None).is_err());
        let (a, b) = (shot(1.0), shot(0.0));
        assert_eq!(c.mark(Some(&a)).unwrap(), "A = shot 1");
        c.flip().unwrap();
        assert_eq!(c.view, View::A);
        c.flip().unwrap();
        assert_eq!(c.view, View::Current);
        let msg = c.toggle_diff(Some(&b), ColorMode::TrueColor).unwrap();
        assert_eq!(c.view, View::Diff);
        let d = c.diff.clone().unwrap();
        // One of two pixels differs by 1 in every display channel.
        assert_eq!(Some(d.rmse), metrics::rmse(&a.frame, &b.frame));
        assert!((d.rmse - 0.5f64.sqrt()).abs() < 1e-6, "{}", d.rmse);
        assert!((d.psnr - 3.0103).abs() < 1e-3);
        assert_eq!(d.picture.pixels, vec![[255; 3], [0; 3]]);
        assert!(msg.contains("PSNR 3.01 dB"), "{msg}");
        c.toggle_diff(Some(&b), ColorMode::TrueColor).unwrap();
        assert_eq!(c.view, View::Current);
        let small = Shot::new(
            "s".into(),
            Frame::new(1, 1, Vec3::ONE),
            false,
            ColorMode::TrueColor,
        );
        assert!(c.toggle_diff(Some(&small), ColorMode::TrueColor).is_err());
    }
}
