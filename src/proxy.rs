//! Proxy labels for the loss (MAD++, Poggi et al., TPAMI 2021): the semi-global matcher's confident
//! disparities of a training pair, for both views, as tensors the trainer crops and batches with
//! the images. NaN marks a pixel without a label.

use tch::{Kind, Tensor};

use crate::config::NetConfig;
use crate::error::Result;
use crate::image_io::{DisparityMap, RgbImage};
use crate::matcher::{self, ProxyDisparity, SgmConfig};
use crate::plane_fill::fill_segments;

/// How the matcher's labels are shaped before they train: densified along rows ([`fill_rows`]) and
/// over flat image segments ([`fill_segments`]), then thinned at the views' edges
/// ([`drop_near_edges`]), where filled labels are as unfittable as the matcher's.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shaping {
    /// Labels whose match lies within this many pixels of the other view's edge are dropped; 0 =
    /// none.
    pub edge_margin: f32,
    /// Labels within this many pixels of each other fill the run between them; 0 = none.
    pub rows: f32,
    /// Share of a flat segment's labels that must agree on one surface for the segment to get
    /// it; 0 = none.
    pub segments: f32,
}

impl Shaping {
    /// The matcher's labels alone.
    pub const NONE: Shaping = Shaping { edge_margin: 0.0, rows: 0.0, segments: 0.0 };
}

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

/// Drops the labels whose match in the other view lies within `margin` pixels of its edge: x - d <
/// margin in the left view, x + d > W - 1 - margin in the right. At column x the network's cost
/// volume has no feature beyond disparity x, so it cannot fit a label there as it fits one
/// elsewhere, and fitting it dragged its first columns (Books' pair 1-2 on the stream,
/// BENCHMARKS.md, "2026-12-24, evening"). `margin` <= 0 or NaN drops nothing.
pub fn drop_near_edges(p: &mut ProxyDisparity, margin: f32) {
    if margin.is_nan() || margin <= 0.0 {
        return;
    }
    let drop = |map: &mut DisparityMap, outside: &dyn Fn(f32, f32) -> bool| {
        let w = map.width.max(1);
        for (i, d) in map.data.iter_mut().enumerate() {
            if outside((i % w) as f32, *d) {
                *d = f32::NAN;
            }
        }
    };
    let last = (p.right.width.max(1) - 1) as f32;
    drop(&mut p.left, &|x, d| x - d < margin);
    drop(&mut p.right, &|x, d| x + d > last - margin);
}

/// The labels of a pair as the online learner makes them: the matcher's confident disparities of
/// both views, shaped by `shaping` (densified along rows and over each view's flat segments, then
/// thinned at the edges).
pub fn label_pair(left: &RgbImage, right: &RgbImage, cfg: &SgmConfig, shaping: Shaping) -> Result<ProxyDisparity> {
    let mut p = matcher::match_pair(left, right, cfg)?;
    fill_rows(&mut p.left, shaping.rows);
    fill_rows(&mut p.right, shaping.rows);
    fill_segments(&mut p.left, left, shaping.segments);
    fill_segments(&mut p.right, right, shaping.segments);
    drop_near_edges(&mut p, shaping.edge_margin);
    Ok(p)
}

impl ProxyLabels {
    /// Labels a pair of [1, 3, H, W] images in [0, 1], shaped by `shaping` ([`label_pair`]).
    pub fn compute(left: &Tensor, right: &Tensor, cfg: &SgmConfig, shaping: Shaping) -> Result<Self> {
        let cpu = tch::Device::Cpu;
        let (l, r) = (RgbImage::from_tensor(&left.to_device(cpu))?, RgbImage::from_tensor(&right.to_device(cpu))?);
        Self::matched(&l, &r, cfg, shaping)
    }

    /// The matcher's labels of a pair alone (no fill).
    pub fn from_images(left: &RgbImage, right: &RgbImage, cfg: &SgmConfig) -> Result<Self> {
        Self::matched(left, right, cfg, Shaping::NONE)
    }

    fn matched(left: &RgbImage, right: &RgbImage, cfg: &SgmConfig, shaping: Shaping) -> Result<Self> {
        let p = label_pair(left, right, cfg, shaping)?;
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
    fn labels_matched_within_the_margin_of_the_other_views_edge_are_dropped() {
        // Left x - d: 0, NaN, 1.5, 3, 2, 4; right x + d: 0, 2, 4, 3.5, 4, NaN; the last column is 5.
        let mut p =
            ProxyDisparity { left: row(&[0.0, N, 0.5, 0.0, 2.0, 1.0]), right: row(&[0.0, 1.0, 2.0, 0.5, 0.0, N]) };
        drop_near_edges(&mut p, 1.6);
        let kept = |m: &DisparityMap| m.data.iter().map(|d| d.is_finite()).collect::<Vec<_>>();
        assert_eq!(kept(&p.left), vec![false, false, false, true, true, true]);
        assert_eq!(kept(&p.right), vec![true, true, false, false, false, false]);
        for margin in [0.0, -3.0, f32::NAN] {
            let mut q = ProxyDisparity { left: row(&[0.0, 1.0]), right: row(&[5.0, 0.0]) };
            drop_near_edges(&mut q, margin);
            assert!(q.left.data.iter().chain(&q.right.data).all(|d| d.is_finite()), "margin {margin}");
        }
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
