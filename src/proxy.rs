//! Proxy labels for the loss (MAD++, Poggi et al., TPAMI 2021): the semi-global matcher's confident
//! disparities of a training pair, for both views, as tensors the trainer crops and batches with
//! the images. NaN marks a pixel without a label.

use tch::{Kind, Tensor};

use crate::config::NetConfig;
use crate::error::Result;
use crate::image_io::{DisparityMap, RgbImage};
use crate::matcher::{self, SgmConfig};

/// Left- and right-view labels, each [B, 1, H, W] (pixels; NaN where the matcher is not confident).
#[derive(Debug)]
pub struct ProxyLabels {
    pub left: Tensor,
    pub right: Tensor,
}

/// `matcher` with its disparity range capped at what `net` can output: labels beyond it could
/// never be matched by the network, only pull it to its limit.
pub fn labeller_for(matcher: &SgmConfig, net: &NetConfig) -> SgmConfig {
    SgmConfig { levels: matcher.levels.min(net.output_max_disparity() as usize + 1), ..matcher.clone() }
}

fn to_tensor(map: &DisparityMap) -> Tensor {
    Tensor::from_slice(&map.data).view([1, 1, map.height as i64, map.width as i64])
}

/// Labels the runs of unlabelled pixels along each row that lie between two labels within `agree`
/// pixels of each other, by the two labels' linear interpolation: what lies between two points of
/// one surface, on a textureless wall or plane, is taken to be that surface. No matcher labels
/// such a region (its cost is flat), and the photometric error leaves it free, so without labels
/// adaptation moves it at will (BENCHMARKS.md, "2026-12-23, later" and "evening"). Runs that reach
/// the row's ends, or whose ends disagree (an occlusion, a depth edge), stay unlabelled; `agree`
/// <= 0 or NaN fills nothing.
pub fn fill_rows(map: &mut DisparityMap, agree: f32) {
    if agree.is_nan() || agree <= 0.0 || map.width == 0 {
        return;
    }
    for row in map.data.chunks_mut(map.width) {
        let mut last: Option<usize> = None;
        for x in 0..row.len() {
            if !row[x].is_finite() {
                continue;
            }
            if let Some(a) = last.filter(|&a| x > a + 1) {
                let (da, db) = (row[a], row[x]);
                if (da - db).abs() <= agree {
                    let span = (x - a) as f32;
                    for (k, v) in row[a + 1..x].iter_mut().enumerate() {
                        *v = da + (k + 1) as f32 / span * (db - da);
                    }
                }
            }
            last = Some(x);
        }
    }
}

/// How much wider than its depth step a run of unlabelled pixels may be and still be taken for the
/// occlusion that step casts: the matcher's left-right check also drops a pixel or two beside it.
pub const OCCLUSION_SLACK: f32 = 2.0;

/// Bounds on the disparities of the left-view pixels a depth edge hides from the right view, from
/// the labels around them: (lower, upper), NaN where there is none. Just left of a foreground edge
/// the right view sees the foreground instead, so no label exists there, in a run about as wide as
/// the step from the background label `d_b` on its left to the foreground label `d_f` on its
/// right; what it hides is behind the foreground and no nearer than the background. A run no
/// wider than `d_f - d_b` + [`OCCLUSION_SLACK`] lies within [`d_b` - 1, `d_f` + 1]. The image's
/// edge hides the first `d` columns the same way: a run from the row's start to a first label `d`,
/// no wider than `d` + the slack, lies above `d` - 1. A wider run may hide foreground pixels and
/// gets no bound. On the ground truth itself the bounds hold for 94 to 100 % of the bounded
/// pixels of nine of the dev scenes (`scripts/dev/occlusion_fill.py`), where the background's
/// value as a label is up to 66 % bad-1; from the matcher's labels of Art, for 78 % of them
/// (`tests/matcher_real_data.rs`).
pub fn occlusion_bounds(labels: &DisparityMap) -> (DisparityMap, DisparityMap) {
    let blank = || DisparityMap { width: labels.width, height: labels.height, data: vec![f32::NAN; labels.data.len()] };
    let (mut lower, mut upper) = (blank(), blank());
    if labels.width == 0 {
        return (lower, upper);
    }
    let rows = labels.data.chunks(labels.width).zip(lower.data.chunks_mut(labels.width));
    for ((row, lo), hi) in rows.zip(upper.data.chunks_mut(labels.width)) {
        let mut last: Option<usize> = None;
        for (x, &d_f) in row.iter().enumerate() {
            if !d_f.is_finite() {
                continue;
            }
            let start = last.map_or(0, |a| a + 1);
            let (d_b, step) = match last {
                Some(a) => (row[a], d_f - row[a]),
                None => (d_f, d_f),
            };
            if x > start && step > 0.0 && (x - start) as f32 <= step + OCCLUSION_SLACK {
                lo[start..x].fill(d_b - 1.0);
                if last.is_some() {
                    hi[start..x].fill(d_f + 1.0);
                }
            }
            last = Some(x);
        }
    }
    (lower, upper)
}

impl ProxyLabels {
    /// Labels a pair of [1, 3, H, W] images in [0, 1]; then, with `fill` > 0, the rows of both
    /// views' labels are filled between labels within `fill` pixels of each other ([`fill_rows`]).
    pub fn compute(left: &Tensor, right: &Tensor, cfg: &SgmConfig, fill: f32) -> Result<Self> {
        let cpu = tch::Device::Cpu;
        let (l, r) = (RgbImage::from_tensor(&left.to_device(cpu))?, RgbImage::from_tensor(&right.to_device(cpu))?);
        Self::matched(&l, &r, cfg, fill)
    }

    /// The matcher's labels of a pair alone (no fill).
    pub fn from_images(left: &RgbImage, right: &RgbImage, cfg: &SgmConfig) -> Result<Self> {
        Self::matched(left, right, cfg, 0.0)
    }

    fn matched(left: &RgbImage, right: &RgbImage, cfg: &SgmConfig, fill: f32) -> Result<Self> {
        let mut p = matcher::match_pair(left, right, cfg)?;
        fill_rows(&mut p.left, fill);
        fill_rows(&mut p.right, fill);
        Ok(Self { left: to_tensor(&p.left), right: to_tensor(&p.right) })
    }

    /// No label anywhere: the proxy term is zero for such a frame.
    pub fn none(batch: i64, height: i64, width: i64) -> Self {
        let t = Tensor::full([batch, 1, height, width], f64::NAN, (Kind::Float, tch::Device::Cpu));
        Self { left: t.copy(), right: t }
    }

    /// The same window of both views' labels.
    pub fn crop(&self, y: i64, x: i64, height: i64, width: i64) -> Self {
        let c = |t: &Tensor| t.narrow(2, y, height).narrow(3, x, width);
        Self { left: c(&self.left), right: c(&self.right) }
    }

    pub fn cat(items: &[Self]) -> Self {
        let (l, r): (Vec<_>, Vec<_>) = items.iter().map(|p| (p.left.shallow_clone(), p.right.shallow_clone())).unzip();
        Self { left: Tensor::cat(&l, 0), right: Tensor::cat(&r, 0) }
    }

    pub fn to_device(&self, device: tch::Device) -> Self {
        Self { left: self.left.to_device(device), right: self.right.to_device(device) }
    }

    pub fn bytes(&self) -> usize {
        (self.left.numel() + self.right.numel()) * 4
    }

    /// [`occlusion_bounds`] of the left view's labels of a single frame, as [1, 1, H, W] tensors.
    pub fn left_occlusion_bounds(&self) -> Result<(Tensor, Tensor)> {
        let (lower, upper) = occlusion_bounds(&DisparityMap::from_tensor(&self.left.to_device(tch::Device::Cpu))?);
        Ok((to_tensor(&lower), to_tensor(&upper)))
    }

    /// Fraction of left-view pixels with a label.
    pub fn density(&self) -> f64 {
        self.left.isfinite().to_kind(Kind::Float).mean(Kind::Float).double_value(&[])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(values: &[f32]) -> DisparityMap {
        DisparityMap { width: values.len(), height: 1, data: values.to_vec() }
    }

    const N: f32 = f32::NAN;

    /// (lower, upper) of one row, NaN as None.
    fn bounds_of(values: &[f32]) -> (Vec<Option<f32>>, Vec<Option<f32>>) {
        let (lo, hi) = occlusion_bounds(&row(values));
        let some = |m: DisparityMap| m.data.iter().map(|v| v.is_finite().then_some(*v)).collect();
        (some(lo), some(hi))
    }

    #[test]
    fn a_run_before_a_foreground_edge_as_wide_as_its_step_lies_between_background_and_foreground() {
        let (lo, hi) = bounds_of(&[10.0, N, N, N, 13.0]);
        assert_eq!(lo, vec![None, Some(9.0), Some(9.0), Some(9.0), None]);
        assert_eq!(hi, vec![None, Some(14.0), Some(14.0), Some(14.0), None]);
        // The slack: 5 columns before a step of 3.
        assert!(bounds_of(&[10.0, N, N, N, N, N, 13.0]).0[1..6].iter().all(Option::is_some));
    }

    #[test]
    fn wider_runs_runs_after_a_foreground_edge_and_labelled_pixels_get_no_bound() {
        // 6 columns before a step of 3: wider than it plus the slack.
        assert!(bounds_of(&[10.0, N, N, N, N, N, N, 13.0]).0.iter().all(Option::is_none));
        // A run after the foreground (its right side): not an occlusion of the left view.
        assert!(bounds_of(&[13.0, N, N, 10.0]).0.iter().all(Option::is_none));
        // A run between agreeing labels is the row fill's, and the row's end is no edge of it.
        assert!(bounds_of(&[10.0, N, N, 10.0, N]).0.iter().all(Option::is_none));
    }

    #[test]
    fn the_columns_the_image_s_edge_hides_lie_above_the_first_label() {
        let (lo, hi) = bounds_of(&[N, N, N, 2.0, 2.0]);
        assert_eq!(lo, vec![Some(1.0), Some(1.0), Some(1.0), None, None]);
        assert!(hi.iter().all(Option::is_none));
        // More columns than the first label's disparity and the slack: no bound.
        assert!(bounds_of(&[N, N, N, N, N, 2.0]).0.iter().all(Option::is_none));
        // Empty, unlabelled and 1x1 rows.
        assert!(bounds_of(&[]).0.is_empty());
        assert!(bounds_of(&[N, N]).0.iter().all(Option::is_none));
        assert_eq!(bounds_of(&[4.0]).0, vec![None]);
    }

    #[test]
    fn a_run_between_agreeing_labels_is_their_interpolation() {
        let mut m = row(&[10.0, N, N, N, 11.0]);
        fill_rows(&mut m, 1.0);
        assert_eq!(m.data, vec![10.0, 10.25, 10.5, 10.75, 11.0]);
    }

    #[test]
    fn runs_at_a_depth_edge_or_the_rows_ends_stay_unlabelled() {
        let mut m = row(&[N, 10.0, N, N, 20.0, N, 20.5, N]);
        fill_rows(&mut m, 1.0);
        let labelled: Vec<bool> = m.data.iter().map(|v| v.is_finite()).collect();
        assert_eq!(labelled, vec![false, true, false, false, true, true, true, false]);
        assert_eq!(m.data[5], 20.25);
    }

    #[test]
    fn rows_are_filled_each_on_its_own_and_no_fill_changes_nothing() {
        // Two rows: a label at the end of the first and one at the start of the second are not
        // the ends of one run.
        let mut m = DisparityMap { width: 3, height: 2, data: vec![N, N, 5.0, 5.0, N, N] };
        fill_rows(&mut m, 1.0);
        assert_eq!(m.data.iter().filter(|v| v.is_finite()).count(), 2);
        for agree in [0.0, -1.0, f32::NAN] {
            let mut m = row(&[3.0, N, 3.0]);
            fill_rows(&mut m, agree);
            assert!(m.data[1].is_nan(), "agree {agree} filled");
        }
        // Degenerate maps.
        fill_rows(&mut DisparityMap { width: 0, height: 0, data: vec![] }, 1.0);
        let mut one = row(&[N]);
        fill_rows(&mut one, 1.0);
        assert!(one.data[0].is_nan());
    }
}
