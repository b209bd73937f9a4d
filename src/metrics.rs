//! Disparity accuracy against ground truth: bad-t (percent of pixels off by more than t px, a
//! missing prediction counts as bad), end-point error, and KITTI's D1 (> 3 px and > 5 %), over all
//! pixels with ground truth and over non-occluded ones.

use serde::Serialize;

use crate::image_io::DisparityMap;

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Metrics {
    pub bad_0_5: f64,
    pub bad_1: f64,
    pub bad_2: f64,
    pub bad_3: f64,
    /// Mean |d - d_gt| over pixels that have a prediction.
    pub epe: f64,
    pub d1: f64,
    /// Pixels evaluated.
    pub pixels: usize,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Evaluation {
    /// Every pixel with ground truth.
    pub all: Metrics,
    /// Non-occluded pixels; equal to `all` when there is no right-view ground truth.
    pub noc: Metrics,
}

/// A pixel is non-occluded where both views' ground truth exist and agree within 1 px under the
/// left-right check: |d_L(u) - d_R(u - d_L(u))| <= 1.
pub fn non_occluded(gt_left: &DisparityMap, gt_right: &DisparityMap) -> Vec<bool> {
    let (w, h) = (gt_left.width, gt_left.height);
    let mut mask = vec![false; w * h];
    if gt_right.width != w || gt_right.height != h {
        return mask;
    }
    for v in 0..h {
        for u in 0..w {
            let dl = gt_left.get(u, v);
            if !dl.is_finite() {
                continue;
            }
            let ur = (u as f32 - dl).round();
            if ur < 0.0 || ur >= w as f32 {
                continue;
            }
            let dr = gt_right.get(ur as usize, v);
            mask[v * w + u] = dr.is_finite() && (dl - dr).abs() <= 1.0;
        }
    }
    mask
}

/// Metrics of `pred` against `gt` over pixels with finite ground truth (and `mask`, if given).
/// A non-finite or negative prediction is missing.
pub fn evaluate(pred: &DisparityMap, gt: &DisparityMap, mask: Option<&[bool]>) -> Metrics {
    let mut count = 0usize;
    let mut bad = [0usize; 4];
    let mut d1 = 0usize;
    let (mut epe_sum, mut epe_n) = (0f64, 0usize);
    let same_size = pred.width == gt.width && pred.height == gt.height;
    for (i, &g) in gt.data.iter().enumerate() {
        if !g.is_finite() || g <= 0.0 || mask.is_some_and(|m| !m[i]) {
            continue;
        }
        count += 1;
        let p = if same_size { pred.data[i] } else { f32::NAN };
        if !p.is_finite() || p < 0.0 {
            bad.iter_mut().for_each(|b| *b += 1);
            d1 += 1;
            continue;
        }
        let e = (p - g).abs() as f64;
        epe_sum += e;
        epe_n += 1;
        for (b, t) in bad.iter_mut().zip([0.5, 1.0, 2.0, 3.0]) {
            if e > t {
                *b += 1;
            }
        }
        if e > 3.0 && e > 0.05 * g as f64 {
            d1 += 1;
        }
    }
    let pct = |n: usize| if count == 0 { f64::NAN } else { 100.0 * n as f64 / count as f64 };
    Metrics {
        bad_0_5: pct(bad[0]),
        bad_1: pct(bad[1]),
        bad_2: pct(bad[2]),
        bad_3: pct(bad[3]),
        epe: if epe_n == 0 { f64::NAN } else { epe_sum / epe_n as f64 },
        d1: pct(d1),
        pixels: count,
    }
}

/// Both the all-pixel and the non-occluded evaluation.
pub fn evaluate_pair(pred: &DisparityMap, gt_left: &DisparityMap, gt_right: Option<&DisparityMap>) -> Evaluation {
    let all = evaluate(pred, gt_left, None);
    let noc = match gt_right {
        Some(r) => evaluate(pred, gt_left, Some(&non_occluded(gt_left, r))),
        None => all,
    };
    Evaluation { all, noc }
}

/// Mean of several evaluations' metrics (unweighted, per frame, like the paper's tables).
pub fn mean(items: &[Metrics]) -> Metrics {
    let n = items.len().max(1) as f64;
    let avg = |f: fn(&Metrics) -> f64| items.iter().map(f).sum::<f64>() / n;
    Metrics {
        bad_0_5: avg(|m| m.bad_0_5),
        bad_1: avg(|m| m.bad_1),
        bad_2: avg(|m| m.bad_2),
        bad_3: avg(|m| m.bad_3),
        epe: avg(|m| m.epe),
        d1: avg(|m| m.d1),
        pixels: items.iter().map(|m| m.pixels).sum(),
    }
}

/// Quality of sparse labels (NaN = no label): how many of the evaluated pixels carry one, and how
/// accurate those are. Unlike [`evaluate`], a missing label is not counted as an error.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct LabelQuality {
    /// Percent of the evaluated pixels (finite ground truth, inside `mask`) that carry a label.
    pub density: f64,
    /// bad-0.5 and bad-1 (percent) over the labelled ones.
    pub bad_0_5: f64,
    pub bad_1: f64,
    pub epe: f64,
    /// Pixels evaluated (the density's denominator).
    pub pixels: usize,
}

pub fn label_quality(labels: &DisparityMap, gt: &DisparityMap, mask: Option<&[bool]>) -> LabelQuality {
    let (mut count, mut kept, mut bad_half, mut bad_one, mut epe) = (0usize, 0usize, 0usize, 0usize, 0f64);
    let same_size = labels.width == gt.width && labels.height == gt.height;
    for (i, &g) in gt.data.iter().enumerate() {
        if !g.is_finite() || g <= 0.0 || mask.is_some_and(|m| !m[i]) {
            continue;
        }
        count += 1;
        let p = if same_size { labels.data[i] } else { f32::NAN };
        if !p.is_finite() {
            continue;
        }
        kept += 1;
        let e = (p - g).abs() as f64;
        epe += e;
        bad_half += usize::from(e > 0.5);
        bad_one += usize::from(e > 1.0);
    }
    let pct = |n: usize, of: usize| if of == 0 { f64::NAN } else { 100.0 * n as f64 / of as f64 };
    LabelQuality {
        density: pct(kept, count),
        bad_0_5: pct(bad_half, kept),
        bad_1: pct(bad_one, kept),
        epe: if kept == 0 { f64::NAN } else { epe / kept as f64 },
        pixels: count,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn label_quality_counts_missing_labels_as_sparsity_not_error() {
        let gt = map(5, vec![10.0, 10.0, 10.0, 10.0, f32::NAN]);
        let labels = map(5, vec![10.2, 11.5, f32::NAN, f32::NAN, 3.0]);
        let q = label_quality(&labels, &gt, None);
        assert_eq!((q.pixels, q.density, q.bad_1), (4, 50.0, 50.0));
    }

    fn map(w: usize, data: Vec<f32>) -> DisparityMap {
        DisparityMap { width: w, height: data.len() / w, data }
    }

    #[test]
    fn thresholds_and_missing() {
        let gt = map(5, vec![10.0, 10.0, 10.0, 10.0, f32::NAN]);
        let pred = map(5, vec![10.2, 10.7, 11.5, f32::NAN, 0.0]);
        let m = evaluate(&pred, &gt, None);
        assert_eq!(m.pixels, 4);
        assert_eq!(m.bad_0_5, 75.0); // 0.7, 1.5 and the missing one
        assert_eq!(m.bad_1, 50.0);
        assert_eq!(m.bad_3, 25.0);
        assert!((m.epe - (0.2 + 0.7 + 1.5) / 3.0).abs() < 1e-5);
    }

    #[test]
    fn occluded_pixels_are_excluded() {
        // Left pixel 3 (d=2) maps to right pixel 1, which disagrees (d=5): occluded.
        let gl = map(4, vec![f32::NAN, 1.0, 1.0, 2.0]);
        let gr = map(4, vec![1.0, 5.0, 1.0, f32::NAN]);
        assert_eq!(non_occluded(&gl, &gr), vec![false, true, false, false]);
    }
}
