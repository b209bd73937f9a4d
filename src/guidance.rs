//! Guided stereo matching (Poggi, Pallotti, Tosi and Mattoccia, CVPR 2019): sparse, reliable
//! disparity hints steer the network's answer. Our hints are the semi-global matcher's confident
//! disparities (`proxy`): the network fills in what the classical matcher leaves out (occlusions,
//! textureless regions) and follows it where it is sure. The paper's modulation (its equation 1),
//! per pixel with a hint h and per disparity level d,
//!
//! G(d) = 1 - v + v * k * exp(-(d - h)^2 / (2 c^2))      (v = 1 where there is a hint)
//!
//! is applied to the regularised volume's distribution over disparities, as a prior on the
//! network's answer, not to the feature volume before the 3D convolutions: weights trained without
//! guidance turn an amplified feature volume into nonsense (BENCHMARKS.md), while the distribution
//! takes it without retraining. At input resolution the hints then replace the estimate where
//! there is one, before the refinement and again after it: the refinement, trained on the
//! network's own estimates, improves the pixels without a hint but moves sub-pixel-accurate hints
//! off by a pixel or more.

use tch::{Kind, Tensor};

use crate::matcher::SgmConfig;

/// The modulation's gain k and width c (volume levels). The paper's k = 10, c = 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuidanceConfig {
    pub gain: f64,
    pub width: f64,
    /// A volume cell takes a hint when at least this fraction of its input pixels has one.
    pub min_coverage: f64,
}

impl Default for GuidanceConfig {
    fn default() -> Self {
        Self { gain: 10.0, width: 1.0, min_coverage: 0.5 }
    }
}

/// Guided inference: where the hints come from and how they modulate.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Guidance {
    /// The semi-global matcher that labels each pair (capped at the network's range, as for the
    /// proxy term: `proxy::labeller_for`).
    pub matcher: SgmConfig,
    pub modulation: GuidanceConfig,
}

/// Hints at the volume's resolution: the mean of the labelled input pixels of each
/// `factor` x `factor` cell, in volume levels ([B, 1, H / factor, W / factor]), and where a cell
/// has one (1) or not (0). `labels` [B, 1, H, W] are input pixels, NaN without a label; H and W
/// must be multiples of `factor` (the network's padded size).
pub fn hints_at(labels: &Tensor, factor: i64, cfg: &GuidanceConfig) -> (Tensor, Tensor) {
    let valid = labels.isfinite().to_kind(Kind::Float);
    let zeroed = labels.nan_to_num(0.0, 0.0, 0.0) * &valid;
    let pool = |t: &Tensor| t.avg_pool2d([factor, factor], [factor, factor], [0, 0], false, true, None::<i64>);
    let coverage = pool(&valid);
    let mean = pool(&zeroed) / coverage.clamp_min(1e-6);
    let has = coverage.ge(cfg.min_coverage).to_kind(Kind::Float);
    (mean / factor as f64 * &has, has)
}

/// The modulation (1 - v + v * k * exp(-(d - h)^2 / (2 c^2))) for `levels` disparity levels:
/// [B, D, h, w] from hints [B, 1, h, w] (levels) and their mask.
fn factor(levels: i64, hints: &Tensor, has: &Tensor, cfg: &GuidanceConfig) -> Tensor {
    let d = Tensor::arange(levels, (Kind::Float, hints.device())).view([1, levels, 1, 1]);
    let peak = ((d - hints).square() / (-2.0 * cfg.width * cfg.width)).exp() * cfg.gain;
    1.0 - has + has * peak
}

/// The modulation applied to the regularised volume's distribution over disparities [B, D, h, w]
/// (renormalised).
pub fn reweigh(probabilities: &Tensor, hints: &Tensor, has: &Tensor, cfg: &GuidanceConfig) -> Tensor {
    let p = probabilities * factor(probabilities.size()[1], hints, has, cfg);
    &p / p.sum_dim_intlist([1i64].as_slice(), true, Kind::Float).clamp_min(1e-12)
}

/// `disparity` [B, 1, H, W] with the hints (same size, NaN without one) where there is one.
pub fn take_hints(disparity: &Tensor, labels: &Tensor) -> Tensor {
    labels.where_self(&labels.isfinite(), disparity)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    #[test]
    fn hints_are_cell_means_in_levels_where_covered() {
        let nan = f32::NAN;
        #[rustfmt::skip]
        let labels = Tensor::from_slice(&[
            8.0f32, 16.0, nan, nan,
            8.0,    16.0, nan, 40.0,
        ]).view([1, 1, 2, 4]);
        let (h, has) = hints_at(&labels, 2, &GuidanceConfig::default());
        assert_eq!(Vec::<f32>::try_from(has.flatten(0, -1)).unwrap(), [1.0, 0.0]);
        assert_eq!(Vec::<f32>::try_from(h.flatten(0, -1)).unwrap(), [6.0, 0.0]);
    }

    #[test]
    fn reweighing_peaks_at_the_hint_and_leaves_unhinted_pixels_alone() {
        let o = (Kind::Float, Device::Cpu);
        let flat = Tensor::full([1, 8, 1, 2], 1.0 / 8.0, o);
        let hints = Tensor::from_slice(&[3.0f32, 0.0]).view([1, 1, 1, 2]);
        let has = Tensor::from_slice(&[1.0f32, 0.0]).view([1, 1, 1, 2]);
        let p = reweigh(&flat, &hints, &has, &GuidanceConfig::default());
        let hinted: Vec<f32> = Vec::try_from(p.select(3, 0).flatten(0, -1)).unwrap();
        let best = hinted.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap().0;
        assert_eq!(best, 3);
        assert!((hinted.iter().sum::<f32>() - 1.0).abs() < 1e-5 && hinted[3] > 0.35);
        assert!(p.select(3, 1).allclose(&flat.select(3, 1), 1e-6, 1e-7, false));
    }

    #[test]
    fn hints_replace_the_estimate_only_where_there_is_one() {
        let d = Tensor::from_slice(&[1.0f32, 2.0, 3.0]).view([1, 1, 1, 3]);
        let hints = Tensor::from_slice(&[f32::NAN, 7.5, f32::NAN]).view([1, 1, 1, 3]);
        assert_eq!(Vec::<f32>::try_from(take_hints(&d, &hints).flatten(0, -1)).unwrap(), [1.0, 7.5, 3.0]);
    }
}
