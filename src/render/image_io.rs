//! Writing frames: sRGB PNG for viewing, linear EXR for measuring. Written to a temporary
//! file and renamed, so an interrupted write never leaves a half image.

use std::path::Path;

use glam::Vec3;

use super::{Frame, Pass, GROUND_FACE, NO_FACE};
use crate::error::{Error, Result};

/// The sRGB transfer function of a linear value, clamped to [0, 1].
#[inline]
pub fn linear_to_srgb(x: f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// 8-bit sRGB of a linear colour: per channel `linear_to_srgb(x) * 255 + 0.5` truncated,
/// the rounding of the transfer function to the nearest step, with the same result for
/// every input (a test compares them). Looked up rather than computed: a PNG of a frame
/// takes three of these a pixel, and `powf` was most of the time of writing it.
#[inline]
pub fn to_srgb8(c: Vec3) -> [u8; 3] {
    // Written out: a `map` whose closure searches (and so indexes) compiles to an
    // out-of-line `try_map` call a pixel.
    let t = srgb8_thresholds();
    [code_of(t, c.x), code_of(t, c.y), code_of(t, c.z)]
}

/// The number of codes whose threshold `x` reaches; NaN reaches none, as the formula gives
/// 0 for it.
#[inline(always)]
fn code_of(thresholds: &[f32; 255], x: f32) -> u8 {
    thresholds.partition_point(|&t| t <= x) as u8
}

/// The formula [`to_srgb8`] looks up.
fn srgb8_by_formula(x: f32) -> u8 {
    (linear_to_srgb(x) * 255.0 + 0.5) as u8
}

/// For each code `k` in 1..=255, the least `x` in (0, 1] whose [`srgb8_by_formula`] is at
/// least `k`: the formula is non-decreasing in `x`, so a bisection over the bit patterns of
/// the floats in [0, 1] (which order as the floats do) finds it exactly.
fn srgb8_thresholds() -> &'static [f32; 255] {
    static THRESHOLDS: std::sync::OnceLock<[f32; 255]> = std::sync::OnceLock::new();
    THRESHOLDS.get_or_init(|| {
        std::array::from_fn(|k| {
            let code = k as u8 + 1;
            let (mut lo, mut hi) = (0u32, 1f32.to_bits());
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if srgb8_by_formula(f32::from_bits(mid)) >= code {
                    hi = mid;
                } else {
                    lo = mid + 1;
                }
            }
            f32::from_bits(lo)
        })
    })
}

/// A stable, distinct display colour for a polygon id.
pub fn id_colour(id: u32) -> Vec3 {
    if id == NO_FACE {
        return Vec3::ZERO;
    }
    if id == GROUND_FACE {
        return Vec3::splat(0.2);
    }
    let mut h = id.wrapping_mul(0x9E37_79B9) ^ 0x5bd1_e995;
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    Vec3::new(
        (h & 0xff) as f32,
        ((h >> 8) & 0xff) as f32,
        ((h >> 16) & 0xff) as f32,
    ) / 255.0
        * 0.8
        + Vec3::splat(0.2)
}

/// The 8-bit sRGB image of a frame as a pass would display it in PNG: normals mapped to
/// `(n + 1) / 2`, depth normalised to the nearest and farthest hit, ids as colours.
pub fn display_rgb8(frame: &Frame, pass: Pass) -> Vec<u8> {
    let (near, far) = frame
        .rgb
        .iter()
        .zip(&frame.face)
        .filter(|(_, &f)| f != NO_FACE)
        .fold((f32::INFINITY, 0f32), |(a, b), (c, _)| {
            (a.min(c.x), b.max(c.x))
        });
    let mut out = Vec::with_capacity(frame.rgb.len() * 3);
    for (c, &face) in frame.rgb.iter().zip(&frame.face) {
        let px = match pass {
            Pass::Shaded => to_srgb8(*c),
            // Normals and depth are data, not light: written without the sRGB curve.
            Pass::Normal | Pass::GeometricNormal => {
                let n = (*c + Vec3::ONE) * 0.5;
                [n.x, n.y, n.z].map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8)
            }
            Pass::Depth => {
                let v = if face == NO_FACE {
                    0.0
                } else {
                    1.0 - (c.x - near) / (far - near).max(f32::MIN_POSITIVE)
                };
                [(v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8; 3]
            }
            Pass::FaceId => to_srgb8(id_colour(face)),
        };
        out.extend_from_slice(&px);
    }
    out
}

/// Write `frame` to `path`: EXR (linear, raw values) when the name ends in `.exr`, PNG
/// otherwise.
pub fn write(frame: &Frame, pass: Pass, path: &Path) -> Result<()> {
    let shown = path.display();
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let tmp = path.with_extension(format!("{ext}.tmp"));
    let result = match ext.as_str() {
        "exr" => {
            let data: Vec<f32> = frame.rgb.iter().flat_map(|c| c.to_array()).collect();
            image::Rgb32FImage::from_raw(frame.width, frame.height, data)
                .ok_or_else(|| Error::new("frame size mismatch"))
                .and_then(|img| {
                    img.save_with_format(&tmp, image::ImageFormat::OpenExr)
                        .map_err(|e| Error::new(format!("{shown}: {e}")))
                })
        }
        "png" => image::RgbImage::from_raw(frame.width, frame.height, display_rgb8(frame, pass))
            .ok_or_else(|| Error::new("frame size mismatch"))
            .and_then(|img| {
                img.save_with_format(&tmp, image::ImageFormat::Png)
                    .map_err(|e| Error::new(format!("{shown}: {e}")))
            }),
        _ => Err(Error::new(format!(
            "{shown}: unknown image type (use .png or .exr)"
        ))),
    };
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|e| Error::new(format!("{shown}: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb8_lookup_is_the_formula() {
        let same = |x: f32| {
            let want = srgb8_by_formula(x);
            assert_eq!(
                to_srgb8(Vec3::splat(x)),
                [want; 3],
                "{x:e} ({:#x})",
                x.to_bits()
            );
        };
        // Every code's threshold and the floats around it, where a wrong table would differ.
        for &t in srgb8_thresholds() {
            let mut x = t;
            for _ in 0..4 {
                x = x.next_down();
            }
            for _ in 0..9 {
                same(x);
                x = x.next_up();
            }
        }
        // A dense sample of [0, 1] by bit pattern (every 64th float), and what lies outside.
        for bits in (0..=1f32.to_bits()).step_by(64) {
            same(f32::from_bits(bits));
        }
        for x in [
            -0.0,
            -1e-30,
            -1.0,
            1.0,
            1.5,
            1e30,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ] {
            same(x);
        }
        assert_eq!(to_srgb8(Vec3::new(0.0, 0.5, 1.0)), [0, 188, 255]);
        assert_eq!(to_srgb8(Vec3::new(f32::NAN, -1.0, 2.0)), [0, 0, 255]);
    }
}
