//! A semi-global matcher (Hirschmüller, PAMI 2008) whose confident disparities are the proxy labels
//! of the network's loss (MAD++, Poggi et al., TPAMI 2021): census cost (`census`), aggregation over
//! 4 or 8 paths (`aggregation`), winner-take-all with sub-pixel interpolation, uniqueness and
//! left-right check (`selection`), speckle filter (`speckle`). What survives every test is kept;
//! the rest is NaN, and the loss leaves it to the photometric terms.

pub mod aggregation;
pub mod census;
pub mod local;
mod local_avx2;
mod row_chunks;
pub mod selection;
pub mod speckle;

use serde::{Deserialize, Serialize};

pub use aggregation::Paths;

use crate::error::{Error, Result};
use crate::image_io::{DisparityMap, RgbImage};

/// Settings of the matcher.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SgmConfig {
    /// Disparities searched: 0..levels (input pixels).
    pub levels: usize,
    pub paths: Paths,
    /// Penalty of a one-level change between path neighbours (census cost units, 0..62).
    pub p1: u16,
    /// Penalty of a larger jump.
    pub p2: u16,
    /// The winner must be cheaper than every non-adjacent level by this fraction.
    pub uniqueness: f32,
    /// Largest |d_L(u) - d_R(u - d_L(u))| kept by the left-right check, in pixels.
    pub lr_max_diff: f32,
    /// Blobs of fewer pixels are removed by the speckle filter (0 disables it).
    pub speckle_size: usize,
    /// Largest disparity step inside one blob, in pixels.
    pub speckle_range: f32,
    /// Worker threads (the two aggregation sweeps and the cost rows); 1 runs everything in line.
    pub threads: usize,
}

impl Default for SgmConfig {
    fn default() -> Self {
        Self {
            levels: 128,
            paths: Paths::Eight,
            p1: 10,
            p2: 120,
            uniqueness: 0.10,
            lr_max_diff: 1.0,
            speckle_size: 100,
            speckle_range: 1.0,
            threads: 2,
        }
    }
}

impl SgmConfig {
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(format!("matcher: {m}")));
        if self.levels < 2 || self.levels > 1024 {
            return bad(format!("levels must be in [2, 1024], got {}", self.levels));
        }
        if self.p1 == 0 || self.p2 < self.p1 || self.p2 > 4000 {
            return bad(format!("penalties need 0 < p1 <= p2 <= 4000, got p1 {} p2 {}", self.p1, self.p2));
        }
        if !(0.0..1.0).contains(&self.uniqueness) {
            return bad(format!("uniqueness must be in [0, 1), got {}", self.uniqueness));
        }
        let non_negative = |x: f32| x.is_finite() && x >= 0.0;
        if !non_negative(self.lr_max_diff) || !non_negative(self.speckle_range) {
            return bad("lr_max_diff and speckle_range must be finite and >= 0".into());
        }
        Ok(())
    }
}

/// Confident disparities of both views (pixels; NaN where the matcher is not confident).
#[derive(Debug, Clone, PartialEq)]
pub struct ProxyDisparity {
    pub left: DisparityMap,
    pub right: DisparityMap,
}

impl ProxyDisparity {
    /// Fraction of left-view pixels that carry a label.
    pub fn density(&self) -> f64 {
        let n = self.left.data.len().max(1);
        self.left.data.iter().filter(|d| d.is_finite()).count() as f64 / n as f64
    }
}

/// Matches a rectified pair. Both images must have the same size; images narrower or lower than
/// the census window give an empty (all-NaN) result rather than an error: there is nothing to match.
pub fn match_pair(left: &RgbImage, right: &RgbImage, cfg: &SgmConfig) -> Result<ProxyDisparity> {
    cfg.validate()?;
    let (w, h) = (left.width, left.height);
    if (right.width, right.height) != (w, h) || left.data.len() != w * h * 3 || right.data.len() != w * h * 3 {
        return Err(Error::Input(format!(
            "matcher: left is {}x{} and right {}x{} (with {} and {} values)",
            w,
            h,
            right.width,
            right.height,
            left.data.len(),
            right.data.len()
        )));
    }
    let empty = || DisparityMap { width: w, height: h, data: vec![f32::NAN; w * h] };
    if w < census::WINDOW.0 || h < census::WINDOW.1 {
        return Ok(ProxyDisparity { left: empty(), right: empty() });
    }
    let threads = cfg.threads.max(1);
    let (cl, cr) = (census::of_image(left, threads), census::of_image(right, threads));
    let levels = cfg.levels.min(w);
    let cost = census::cost_volume(&cl, &cr, w, h, levels, threads);
    let problem =
        aggregation::Problem { cost: &cost, width: w, height: h, levels, paths: cfg.paths, p1: cfg.p1, p2: cfg.p2 };
    let s = aggregation::aggregate(problem, threads);
    drop(cost);
    let mut dl = selection::left_winners(&s, w, h, cfg.uniqueness, threads);
    let mut dr = selection::right_winners(&s, w, h, cfg.uniqueness, threads);
    drop(s);
    speckle::filter(&mut dl, w, h, cfg.speckle_size, cfg.speckle_range);
    speckle::filter(&mut dr, w, h, cfg.speckle_size, cfg.speckle_range);
    selection::left_right_check(&mut dl, &mut dr, w, cfg.lr_max_diff);
    Ok(ProxyDisparity {
        left: DisparityMap { width: w, height: h, data: dl },
        right: DisparityMap { width: w, height: h, data: dr },
    })
}
