//! Held-out validation of the online learner's weights: the drift guard. The collapse guard of
//! [`crate::online`] watches the training loss for spikes; a slow drift (weights that fit the replay
//! buffer a little better and the world a little worse, step after step) never spikes. So one
//! admitted frame in [`HOLD_OUT_EVERY`] is held back from training, and before weights are
//! published their error on the held-back frames is compared with the lowest that published
//! weights had on them and with that of the initial weights: worse than either by more than the
//! tolerance and they are discarded. The held-back frames are the scene's (`crate::scene_memory`):
//! a revisit is judged against what its adaptation had reached. Ground truth plays no part: the error is the distance to the matcher's
//! confident labels where the frame has them (the proxy term, whose labels are far more accurate
//! than the network), else the self-supervised loss.

use std::collections::VecDeque;

use tch::{Kind, Tensor};

use crate::error::Result;
use crate::image_io::DisparityMap;
use crate::losses::{proxy_term, total_loss};
use crate::model::{Model, Views};
use crate::online::centre_window;
use crate::proxy::ProxyLabels;
use crate::replay_buffer::ReplayFrame;
use crate::warp::{warp, Lookup};

/// One admitted frame in this many is held back (the second admitted frame is the first).
pub const HOLD_OUT_EVERY: u64 = 4;

/// A held-back frame and the error on it of the weights it is compared against.
#[derive(Debug)]
struct Probe {
    /// The centre crops of the frame's views and labels.
    left: Tensor,
    right: Tensor,
    labels: Option<ProxyLabels>,
    /// Error of the initial weights.
    initial: f64,
    /// The lowest error of the weights accepted since the frame was held back (the published
    /// weights' at the time, then any lower): the reference does not creep up by the tolerance at
    /// every acceptance, so published weights stay within it of the best published on the frame.
    accepted: f64,
}

/// What validation said of a set of weights.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// No frame held back yet: nothing to judge on.
    Unjudged,
    /// `ratio`: mean error relative to the best accepted weights' (below 1 = better).
    Accepted {
        ratio: f64,
    },
    /// Within the tolerance but not better than the best accepted by the margin: neither
    /// published nor discarded.
    Withheld {
        ratio: f64,
    },
    Rejected {
        ratio: f64,
        ratio_to_initial: f64,
    },
}

/// The error of `model` through its first `stages` coarse-to-fine stages (None: all) on a
/// held-back pair: mean |d - d_proxy| on the labelled pixels of the left view when there are
/// labels, the paper's loss (equation 6) otherwise.
pub fn probe_error(
    model: &Model,
    left: &Tensor,
    right: &Tensor,
    labels: Option<&ProxyLabels>,
    stages: Option<usize>,
) -> Result<f64> {
    let device = model.device();
    let (l, r) = (left.to_device(device), right.to_device(device));
    match labels {
        Some(p) => {
            let (pl, _) = model.predict_stages(&l, &r, Views::Left, stages)?;
            Ok(proxy_term(&pl.disparity, &p.left.to_device(device)).double_value(&[]))
        }
        None => {
            let (pl, pr) = model.predict_stages(&l, &r, Views::Both, stages)?;
            let cfg = crate::config::LossConfig::default();
            Ok(total_loss(&l, &r, &pl.disparity, &pr.disparity, &cfg, 0.01, 0.0).1.total)
        }
    }
}

/// The bad-1 of `disparity` against the matcher's labels (NaN where it is not confident): the share
/// of labelled pixels more than 1 px away, in percent; NaN without any label. Unlike the distance of
/// [`probe_error`], it scores the output as inference delivers it (after local matching) with the
/// metric the user reads.
pub fn proxy_bad1(disparity: &DisparityMap, labels: &DisparityMap) -> f64 {
    let (mut bad, mut n) = (0usize, 0usize);
    for (d, l) in disparity.data.iter().zip(&labels.data) {
        if l.is_finite() {
            n += 1;
            // As `metrics::evaluate` counts: more than 1 px off, or no finite output.
            if !d.is_finite() || (d - l).abs() > 1.0 {
                bad += 1;
            }
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        100.0 * bad as f64 / n as f64
    }
}

/// The share (percent) of the pixels in `mask` (None: all) where d_L(u) and d_R(u - d_L(u)) [B, 1,
/// H, W] differ by more than 1 px, pixels whose lookup leaves the image excluded; NaN where no
/// pixel counts. Of the network's own two views, a signal without ground truth or labels for the
/// pixels the matcher leaves unlabelled, recorded by `sssmnet eval --json` (`guard`); it does not
/// tell a drift there (BENCHMARKS.md, "Live adaptation", 2026-12-17, evening): the loss's loop
/// consistency term trains it down.
pub fn disparity_inconsistency(left: &Tensor, right: &Tensor, mask: Option<&Tensor>) -> f64 {
    let (right_at_left, inside) = warp(right, left, Lookup::Left);
    let mut counted = inside.gt(0.5);
    if let Some(m) = mask {
        counted = counted.logical_and(m);
    }
    let bad = (left - right_at_left).abs().gt(1.0).logical_and(&counted);
    let n = counted.sum(Kind::Float).double_value(&[]);
    if n > 0.0 {
        100.0 * bad.sum(Kind::Float).double_value(&[]) / n
    } else {
        f64::NAN
    }
}

/// The held-back frames, newest last.
#[derive(Debug)]
pub struct HeldOut {
    capacity: usize,
    crop: (usize, usize),
    stages: Option<usize>,
    probes: VecDeque<Probe>,
    admitted: u64,
}

impl HeldOut {
    /// Up to `capacity` frames (0 = no validation), each judged on its centre crop of at most
    /// `crop` (height, width), through the first `stages` stages of the network (None: all).
    pub fn new(capacity: usize, crop: (usize, usize), stages: Option<usize>) -> Self {
        Self { capacity, crop, stages, probes: VecDeque::new(), admitted: 0 }
    }

    pub fn len(&self) -> usize {
        self.probes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.probes.is_empty()
    }

    pub fn set_capacity(&mut self, capacity: usize, crop: (usize, usize)) {
        self.capacity = capacity;
        self.crop = crop;
        while self.probes.len() > capacity {
            self.probes.pop_front();
        }
    }

    /// `set_capacity`, and a fresh start when the stages judged change (the reference errors
    /// were another network's output).
    pub fn reconfigure(&mut self, capacity: usize, crop: (usize, usize), stages: Option<usize>) {
        if stages != self.stages {
            *self = Self::new(capacity, crop, stages);
        }
        self.set_capacity(capacity, crop);
    }

    /// Counts an admission; true when this admitted frame is to be held back.
    pub fn claims_next(&mut self) -> bool {
        self.admitted += 1;
        self.claims(self.admitted)
    }

    /// Whether the next frame admitted will be held back ([`HeldOut::claims_next`], without
    /// counting it): its labels are made before the admission is known.
    pub fn would_claim_next(&self) -> bool {
        self.claims(self.admitted + 1)
    }

    fn claims(&self, admitted: u64) -> bool {
        self.capacity > 0 && admitted >= 2 && (admitted - 2).is_multiple_of(HOLD_OUT_EVERY)
    }

    /// Holds `frame` back (its centre crop), judged from now on against `initial` and `accepted`.
    pub fn hold(&mut self, frame: &ReplayFrame, initial: &Model, accepted: &Model) -> Result<()> {
        if self.capacity == 0 {
            return Ok(());
        }
        let (y, x, h, w) = centre_window(&frame.left, self.crop);
        let c = |t: &Tensor| t.narrow(2, y, h).narrow(3, x, w).contiguous();
        let (left, right) = (c(&frame.left), c(&frame.right));
        let labels = frame.proxy.as_ref().map(|p| p.crop(y, x, h, w));
        let initial = probe_error(initial, &left, &right, labels.as_ref(), self.stages)?;
        let accepted = probe_error(accepted, &left, &right, labels.as_ref(), self.stages)?;
        self.probes.push_back(Probe { left, right, labels, initial, accepted });
        while self.probes.len() > self.capacity {
            self.probes.pop_front();
        }
        Ok(())
    }

    /// Judges `candidate`: rejected when its mean error relative to the best accepted weights', or
    /// to the initial weights', exceeds 1 + `tolerance`. Accepted weights lower the reference
    /// where they did better.
    /// With a `margin` > 0, accepted only below 1 - `margin` of the best accepted (else withheld).
    pub fn judge(&mut self, candidate: &Model, tolerance: f64, margin: f64) -> Result<Verdict> {
        if self.probes.is_empty() {
            return Ok(Verdict::Unjudged);
        }
        let mut errors = Vec::with_capacity(self.probes.len());
        for p in &self.probes {
            errors.push(probe_error(candidate, &p.left, &p.right, p.labels.as_ref(), self.stages)?);
        }
        Ok(self.decide(&errors, tolerance, margin))
    }

    /// The verdict on a candidate of `errors` on the held-back frames (in their order).
    fn decide(&mut self, errors: &[f64], tolerance: f64, margin: f64) -> Verdict {
        // Relative errors, so that frames of different difficulty weigh alike; a reference error
        // of 0 (a perfect fit) admits only another perfect fit.
        let relative = |reference: &dyn Fn(&Probe) -> f64| -> f64 {
            let n = errors.len() as f64;
            self.probes.iter().zip(errors).map(|(p, e)| ratio(*e, reference(p))).sum::<f64>() / n
        };
        let to_accepted = relative(&|p| p.accepted);
        let to_initial = relative(&|p| p.initial);
        if !(to_accepted <= 1.0 + tolerance && to_initial <= 1.0 + tolerance) {
            return Verdict::Rejected { ratio: to_accepted, ratio_to_initial: to_initial };
        }
        // A margin of 0 is none: the tolerance alone decides.
        if margin > 0.0 && to_accepted > 1.0 - margin {
            return Verdict::Withheld { ratio: to_accepted };
        }
        for (p, e) in self.probes.iter_mut().zip(errors) {
            p.accepted = p.accepted.min(*e);
        }
        Verdict::Accepted { ratio: to_accepted }
    }
}

/// `error / reference`, where non-finite errors are infinitely worse and 0/0 is no change.
fn ratio(error: f64, reference: f64) -> f64 {
    if !error.is_finite() {
        f64::INFINITY
    } else if reference > 0.0 {
        error / reference
    } else if error > 0.0 {
        f64::INFINITY
    } else {
        1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inconsistency_counts_the_left_pixels_whose_right_match_disagrees_inside_the_image() {
        // d_L = 3 everywhere; d_R = 3 left of column 8 and 6 from there: left pixels 3..=10 look
        // up consistent right pixels, 11..=15 inconsistent ones, 0..=2 fall outside.
        let left = Tensor::full([1, 1, 4, 16], 3.0, (Kind::Float, tch::Device::Cpu));
        let columns = Tensor::arange(16, (Kind::Float, tch::Device::Cpu)).view([1, 1, 1, 16]);
        let right = columns.ge(8.0).to_kind(Kind::Float) * 3.0 + 3.0;
        let right = right.expand([1, 1, 4, 16], false).contiguous();
        assert_eq!(disparity_inconsistency(&left, &left, None), 0.0);
        let share = disparity_inconsistency(&left, &right, None);
        assert!((share - 100.0 * 5.0 / 13.0).abs() < 1e-4, "{share}");
        let from_11 = columns.ge(11.0).expand([1, 1, 4, 16], false);
        assert_eq!(disparity_inconsistency(&left, &right, Some(&from_11)), 100.0);
        let none = columns.lt(0.0).expand([1, 1, 4, 16], false);
        assert!(disparity_inconsistency(&left, &right, Some(&none)).is_nan());
    }

    #[test]
    fn ratios_treat_non_finite_and_zero_errors_conservatively() {
        assert_eq!(ratio(1.0, 2.0), 0.5);
        assert_eq!(ratio(f64::NAN, 2.0), f64::INFINITY);
        assert_eq!(ratio(0.0, 0.0), 1.0);
        assert_eq!(ratio(0.1, 0.0), f64::INFINITY);
    }

    /// One held-back frame whose initial and accepted errors are given (its image unused).
    fn one_probe(initial: f64, accepted: f64) -> HeldOut {
        let mut h = HeldOut::new(1, (8, 8), None);
        let t = Tensor::zeros([1, 3, 8, 8], (tch::Kind::Float, tch::Device::Cpu));
        h.probes.push_back(Probe { left: t.copy(), right: t, labels: None, initial, accepted });
        h
    }

    #[test]
    fn the_reference_is_the_best_accepted_error_so_it_does_not_creep_up() {
        let mut h = one_probe(2.0, 1.0);
        // 1.5 % worse than the published weights: within the 2 % tolerance.
        assert_eq!(h.decide(&[1.015], 0.02, 0.0), Verdict::Accepted { ratio: 1.015 });
        // Another 1.5 %: within 2 % of the last accepted, but not of the best one.
        assert!(matches!(h.decide(&[1.030], 0.02, 0.0), Verdict::Rejected { .. }));
        // Better weights lower the reference.
        assert!(matches!(h.decide(&[0.9], 0.02, 0.0), Verdict::Accepted { .. }));
        assert!(matches!(h.decide(&[0.93], 0.02, 0.0), Verdict::Rejected { .. }));
    }

    #[test]
    fn a_margin_withholds_weights_not_better_by_it_without_discarding_them() {
        let mut h = one_probe(1.0, 1.0);
        assert_eq!(h.decide(&[0.99], 0.02, 0.02), Verdict::Withheld { ratio: 0.99 });
        assert!(matches!(h.decide(&[1.03], 0.02, 0.02), Verdict::Rejected { .. }));
        assert!(matches!(h.decide(&[0.97], 0.02, 0.02), Verdict::Accepted { .. }));
        // The reference is now 0.97: 0.96 is not 2 % better.
        assert!(matches!(h.decide(&[0.96], 0.02, 0.02), Verdict::Withheld { .. }));
    }

    #[test]
    fn proxy_bad1_scores_the_labelled_pixels_only_and_a_non_finite_output_as_bad() {
        let map = |data: Vec<f32>| DisparityMap { width: data.len(), height: 1, data };
        let labels = map(vec![10.0, 10.0, f32::NAN, 10.0]);
        // 0.5 px off (good), 1.5 px off (bad), unlabelled (ignored), NaN (bad).
        let d = map(vec![10.5, 11.5, 99.0, f32::NAN]);
        assert!((proxy_bad1(&d, &labels) - 200.0 / 3.0).abs() < 1e-9);
        assert!(proxy_bad1(&d, &map(vec![f32::NAN; 4])).is_nan());
    }

    #[test]
    fn every_fourth_admission_from_the_second_is_held_back() {
        let mut h = HeldOut::new(3, (64, 64), None);
        let claimed: Vec<bool> = (0..11).map(|_| h.claims_next()).collect();
        let at: Vec<usize> = claimed.iter().enumerate().filter(|(_, c)| **c).map(|(i, _)| i + 1).collect();
        assert_eq!(at, vec![2, 6, 10]);
        let mut off = HeldOut::new(0, (64, 64), None);
        assert!((0..10).all(|_| !off.claims_next()));
        let mut peek = HeldOut::new(3, (64, 64), None);
        let foreseen: Vec<bool> =
            (0..11).map(|_| (peek.would_claim_next(), peek.claims_next())).map(|(w, c)| w == c).collect();
        assert!(foreseen.iter().all(|&same| same), "would_claim_next foresees claims_next");
    }
}
