//! Image metrics of the accuracy experiments: RMSE and PSNR against a reference image, the
//! smoothness number, and the statistics of angular errors.
//!
//! Colour metrics work on display values: each linear channel through the sRGB curve,
//! clamped to [0, 1], as the PNG files show them. An object pixel is one whose ray hit the
//! mesh (not the background, not the ground plane).

use glam::{DVec3, Vec3};

use crate::render::image_io::linear_to_srgb;
use crate::render::{Frame, GROUND_FACE, NO_FACE};

/// True when the pixel's ray hit the object (not the background or the ground).
#[inline]
pub fn is_object(face: u32) -> bool {
    face != NO_FACE && face != GROUND_FACE
}

fn display(c: Vec3) -> Vec3 {
    Vec3::new(
        linear_to_srgb(c.x),
        linear_to_srgb(c.y),
        linear_to_srgb(c.z),
    )
}

/// Root-mean-square difference of display values over all pixels and channels of two
/// frames of the same size; `None` when the sizes differ or the frames are empty.
pub fn rmse(a: &Frame, b: &Frame) -> Option<f64> {
    if a.width != b.width || a.height != b.height || a.rgb.is_empty() {
        return None;
    }
    let sum: f64 = a
        .rgb
        .iter()
        .zip(&b.rgb)
        .map(|(x, y)| {
            let d = (display(*x) - display(*y)).as_dvec3();
            d.length_squared()
        })
        .sum();
    Some((sum / (a.rgb.len() as f64 * 3.0)).sqrt())
}

/// Root-mean-square difference of display values over the pixels where both frames hit
/// the object, and how many there are; `None` when the sizes differ or no pixel is shared.
///
/// The accuracy experiment compares images this way: over all pixels a shifted silhouette
/// dominates the number (the silhouette error measures that apart), so a method whose
/// outline shrinks would score below `flat` for its outline alone.
pub fn rmse_shared(a: &Frame, b: &Frame) -> Option<(f64, usize)> {
    if a.width != b.width || a.height != b.height {
        return None;
    }
    let (mut sum, mut n) = (0.0f64, 0usize);
    for i in 0..a.rgb.len() {
        if is_object(a.face[i]) && is_object(b.face[i]) {
            sum += (display(a.rgb[i]) - display(b.rgb[i]))
                .as_dvec3()
                .length_squared();
            n += 1;
        }
    }
    (n > 0).then(|| ((sum / (n as f64 * 3.0)).sqrt(), n))
}

/// Peak signal-to-noise ratio in dB for an RMSE of display values (peak 1): infinite for
/// identical images.
pub fn psnr(rmse: f64) -> f64 {
    if rmse <= 0.0 {
        f64::INFINITY
    } else {
        -20.0 * rmse.log10()
    }
}

/// The smoothness number: the mean magnitude of the discrete image Laplacian of display
/// luminance over the object's interior pixels.
///
/// Luminance is `0.2126 R + 0.7152 G + 0.0722 B` of the display (sRGB-encoded, clamped)
/// channels. The Laplacian at pixel p is `4 Y(p) - Y(left) - Y(right) - Y(up) - Y(down)`.
/// Only pixels that hit the object and whose four neighbours all hit the object count, so
/// silhouettes (object against background or ground) are excluded; edges between faces
/// of the object are not, and that is what the number measures: a faceted image has large
/// Laplacians along every edge, a smooth one small Laplacians everywhere. Lower is
/// smoother. Highlights and shadow boundaries add to it too, equally for every method of
/// the same scene, so compare numbers of one scene only. `None` when no pixel qualifies.
pub fn smoothness(frame: &Frame) -> Option<f64> {
    let (w, h) = (frame.width as usize, frame.height as usize);
    if w < 3 || h < 3 {
        return None;
    }
    let lum: Vec<f64> = frame
        .rgb
        .iter()
        .map(|c| {
            let d = display(*c);
            0.2126 * d.x as f64 + 0.7152 * d.y as f64 + 0.0722 * d.z as f64
        })
        .collect();
    let obj = |i: usize| is_object(frame.face[i]);
    let (mut sum, mut n) = (0.0, 0usize);
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let i = y * w + x;
            let nb = [i - 1, i + 1, i - w, i + w];
            if !obj(i) || !nb.iter().all(|&j| obj(j)) {
                continue;
            }
            let lap = 4.0 * lum[i] - nb.iter().map(|&j| lum[j]).sum::<f64>();
            sum += lap.abs();
            n += 1;
        }
    }
    (n > 0).then(|| sum / n as f64)
}

/// Statistics of angular errors in degrees over a set of pixels or samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AngularError {
    /// Mean angle in degrees.
    pub mean_deg: f64,
    /// 95th percentile (nearest rank) in degrees.
    pub p95_deg: f64,
    /// Largest angle in degrees.
    pub max_deg: f64,
    /// Angles measured.
    pub pixels: usize,
}

/// The angle in degrees between two vectors (not necessarily unit; 180 when one is zero),
/// in f64 by atan2: acos of a dot product cannot resolve angles below about 0.02 degrees
/// in f32.
pub fn angle_deg(a: DVec3, b: DVec3) -> f64 {
    if a.length_squared() == 0.0 || b.length_squared() == 0.0 {
        return 180.0;
    }
    a.cross(b).length().atan2(a.dot(b)).to_degrees()
}

impl AngularError {
    /// Mean, 95th percentile and maximum of `angles` (degrees); `None` when empty.
    pub fn from_angles(mut angles: Vec<f64>) -> Option<AngularError> {
        if angles.is_empty() {
            return None;
        }
        angles.sort_by(|a, b| a.total_cmp(b));
        let n = angles.len();
        let mean_deg = angles.iter().sum::<f64>() / n as f64;
        // Nearest rank: the smallest value with at least 95 % of the values at or below it.
        let rank = ((0.95 * n as f64).ceil() as usize).clamp(1, n);
        Some(AngularError {
            mean_deg,
            p95_deg: angles[rank - 1],
            max_deg: angles[n - 1],
            pixels: n,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(w: u32, h: u32, f: impl Fn(u32, u32) -> (Vec3, u32)) -> Frame {
        let mut fr = Frame::new(w, h, Vec3::ZERO);
        for y in 0..h {
            for x in 0..w {
                let (c, id) = f(x, y);
                fr.rgb[(y * w + x) as usize] = c;
                fr.face[(y * w + x) as usize] = id;
            }
        }
        fr
    }

    #[test]
    fn rmse_and_psnr() {
        let a = frame(4, 4, |_, _| (Vec3::ZERO, 0));
        let b = frame(4, 4, |_, _| (Vec3::ONE, 0));
        assert_eq!(rmse(&a, &a), Some(0.0));
        assert_eq!(psnr(0.0), f64::INFINITY);
        assert!((rmse(&a, &b).unwrap() - 1.0).abs() < 1e-6);
        assert!((psnr(0.1) - 20.0).abs() < 1e-12);
        assert!(rmse(&a, &frame(2, 2, |_, _| (Vec3::ZERO, 0))).is_none());
    }

    #[test]
    fn smoothness_sees_edges_not_silhouettes() {
        // A uniform object on background: silhouette only, so zero.
        let flat = frame(8, 8, |x, y| {
            if (2..6).contains(&x) && (2..6).contains(&y) {
                (Vec3::splat(0.5), 0)
            } else {
                (Vec3::ZERO, NO_FACE)
            }
        });
        assert_eq!(smoothness(&flat), Some(0.0));
        // A step inside the object counts.
        let step = frame(8, 8, |x, _| (Vec3::splat(if x < 4 { 0.2 } else { 0.8 }), 0));
        assert!(smoothness(&step).unwrap() > 0.0);
        // A linear ramp has zero Laplacian in display space only if linear there; a
        // constant image is exactly smooth.
        let constant = frame(8, 8, |_, _| (Vec3::splat(0.3), 1));
        assert_eq!(smoothness(&constant), Some(0.0));
        assert!(smoothness(&frame(8, 8, |_, _| (Vec3::ZERO, NO_FACE))).is_none());
    }

    #[test]
    fn shared_rmse_and_angle_statistics() {
        // Two pixels: the first is shared, the second is object in one frame only.
        let a = frame(2, 1, |x, _| (Vec3::ZERO, if x == 0 { 0 } else { NO_FACE }));
        let b = frame(2, 1, |_, _| (Vec3::ONE, 0));
        let (r, n) = rmse_shared(&a, &b).unwrap();
        assert_eq!(n, 1);
        assert!((r - 1.0).abs() < 1e-6, "{r}");
        assert_eq!(rmse_shared(&a, &a).map(|x| x.1), Some(1));
        assert!(rmse_shared(&frame(1, 1, |_, _| (Vec3::ZERO, NO_FACE)), &b).is_none());
        let e = AngularError::from_angles(vec![45.0, 0.0, 90.0]).unwrap();
        assert_eq!(
            (e.mean_deg, e.p95_deg, e.max_deg, e.pixels),
            (45.0, 90.0, 90.0, 3)
        );
        assert!(AngularError::from_angles(Vec::new()).is_none());
        assert!((angle_deg(DVec3::Z, DVec3::new(0.0, 1.0, 1.0)) - 45.0).abs() < 1e-9);
        assert!(angle_deg(DVec3::X, DVec3::X).abs() < 1e-12);
        assert!((angle_deg(DVec3::X, -DVec3::X) - 180.0).abs() < 1e-9);
        assert_eq!(angle_deg(DVec3::ZERO, DVec3::X), 180.0);
    }
}
