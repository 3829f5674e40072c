//! Where the primary rays of a pixel go: its centre at one sample per pixel, stratified
//! jitter at more.
//!
//! With `N` samples the pixel is cut into a grid of `m = ceil(sqrt N)` columns and
//! `n = ceil(N / m)` rows; `N` of its cells (all of them when `N = m n`, a random choice
//! otherwise) each get one sample at a random point inside. The random numbers are a hash
//! of a fixed seed, the pixel and the sample, so an image is the same on every run and
//! for every thread count.

use std::fmt;
use std::str::FromStr;

use crate::error::{Error, Result};

/// Samples per pixel, 1..=[`Spp::MAX`]; one (the pixel centre) by default.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Spp(u32);

impl Default for Spp {
    fn default() -> Self {
        Spp::ONE
    }
}

impl Spp {
    /// One ray through the pixel centre: the images and tables of the paper's comparison.
    pub const ONE: Spp = Spp(1);
    /// The most samples per pixel.
    pub const MAX: u32 = 64;

    /// `n` samples per pixel, which must lie in 1..=64.
    pub fn new(n: u32) -> Result<Spp> {
        if (1..=Self::MAX).contains(&n) {
            Ok(Spp(n))
        } else {
            Err(Error::new(format!(
                "spp {n} is outside 1..={} (samples per pixel)",
                Self::MAX
            )))
        }
    }

    /// The number of samples.
    pub fn get(self) -> u32 {
        self.0
    }
}

impl fmt::Display for Spp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

impl FromStr for Spp {
    type Err = Error;
    fn from_str(s: &str) -> Result<Spp> {
        let n: u32 = s
            .trim()
            .parse()
            .map_err(|_| Error::new(format!("spp '{s}' is not a whole number")))?;
        Spp::new(n)
    }
}

/// The fixed seed of the jitter.
const SEED: u64 = 0x6c61_6772_745f_6161;

/// A uniform number in [0, 1) from `key` (the SplitMix64 finaliser, 24 bits kept).
#[inline]
fn unit(key: u64) -> f32 {
    let mut z = key.wrapping_add(SEED).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
}

/// The sample positions of pixel `pixel` (its row-major index) with `spp` samples, as
/// offsets in [0, 1)^2 from the pixel's top-left corner; `(0.5, 0.5)` for one sample.
pub fn pixel_offsets(spp: Spp, pixel: u64) -> impl Iterator<Item = (f32, f32)> {
    let count = spp.get() as usize;
    let cols = (spp.get() as f32).sqrt().ceil() as usize;
    let rows = count.div_ceil(cols);
    let key =
        move |s: usize, dim: u64| (pixel << 16 | (s as u64) << 2 | dim).wrapping_mul(0x2545_f491);
    // A random choice of `count` cells out of `cols * rows` (a partial Fisher-Yates
    // shuffle); every cell when they match.
    let mut cells = [0u8; Spp::MAX as usize];
    let total = cols * rows;
    for (i, c) in cells.iter_mut().enumerate().take(total) {
        *c = i as u8;
    }
    if total > count {
        for s in 0..count {
            let j = s + ((unit(key(s, 3)) * (total - s) as f32) as usize).min(total - s - 1);
            cells.swap(s, j);
        }
    }
    (0..count).map(move |s| {
        if count == 1 {
            return (0.5, 0.5);
        }
        let c = cells[s] as usize;
        let (cx, cy) = ((c % cols) as f32, (c / cols) as f32);
        (
            (cx + unit(key(s, 0))) / cols as f32,
            (cy + unit(key(s, 1))) / rows as f32,
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spp_is_checked() {
        assert_eq!("16".parse::<Spp>().unwrap().get(), 16);
        assert_eq!(Spp::default(), Spp::ONE);
        for bad in ["0", "65", "-1", "four"] {
            let e = bad.parse::<Spp>().unwrap_err().0;
            assert!(e.contains("spp"), "{bad}: {e}");
        }
    }

    #[test]
    fn samples_are_stratified_and_repeatable() {
        assert_eq!(pixel_offsets(Spp::ONE, 7).collect::<Vec<_>>(), [(0.5, 0.5)]);
        for n in [2, 4, 5, 16, 63, 64] {
            let spp = Spp::new(n).unwrap();
            let a: Vec<_> = pixel_offsets(spp, 12345).collect();
            assert_eq!(a, pixel_offsets(spp, 12345).collect::<Vec<_>>());
            assert_ne!(a, pixel_offsets(spp, 12346).collect::<Vec<_>>());
            assert_eq!(a.len(), n as usize);
            // One sample per cell of the grid, none outside the pixel.
            let cols = (n as f32).sqrt().ceil() as usize;
            let rows = (n as usize).div_ceil(cols);
            let mut cells: Vec<usize> = a
                .iter()
                .map(|&(x, y)| {
                    assert!((0.0..1.0).contains(&x) && (0.0..1.0).contains(&y));
                    (y * rows as f32) as usize * cols + (x * cols as f32) as usize
                })
                .collect();
            cells.sort_unstable();
            cells.dedup();
            assert_eq!(cells.len(), n as usize, "spp {n}");
        }
    }
}
