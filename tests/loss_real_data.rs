//! The loss and the warp on real Middlebury and Motorcycle data with their ground truth: the
//! photometric terms are lowest at the true disparity, warping by it reproduces the other view,
//! and gradients reach every parameter.

use std::path::{Path, PathBuf};

use sssmnet::dataset::{PairSpec, StereoSample};
use sssmnet::image_io::{DisparityMap, RgbImage};
use sssmnet::losses::{loop_consistency_term, proxy_term, smoothness_term, total_loss, unary_term};
use sssmnet::matcher::SgmConfig;
use sssmnet::metrics::non_occluded;
use sssmnet::proxy::ProxyLabels;
use sssmnet::warp::{warp, Lookup};
use sssmnet::{LossConfig, Model, NetConfig};
use tch::{Device, Kind, Tensor};

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data")
}

/// A Middlebury scene's pair with ground truth (views 1-5), resized by `scale`.
fn middlebury(scene: &str, scale: f64) -> StereoSample {
    let specs = sssmnet::dataset::discover(&data().join("middlebury").join(scene)).expect("scene folder");
    let spec: &PairSpec = specs.iter().find(|p| p.gt_left.is_some()).expect("pair 1-5 has ground truth");
    spec.load(scale).unwrap()
}

fn art() -> (RgbImage, RgbImage, DisparityMap, DisparityMap) {
    let s = middlebury("Art", 1.0);
    (s.left, s.right, s.gt_left.unwrap(), s.gt_right.unwrap())
}

/// [1, 1, H, W] disparity tensor with unknown pixels set to 0, and the known-pixel mask.
fn disparity_tensor(d: &DisparityMap) -> (Tensor, Tensor) {
    let t = Tensor::from_slice(&d.data).view([1, 1, d.height as i64, d.width as i64]);
    let known = t.isfinite().to_kind(Kind::Float);
    (t.nan_to_num(0.0, None, None), known)
}

fn masked_l1(a: &Tensor, b: &Tensor, mask: &Tensor) -> f64 {
    let m = mask.expand_as(a);
    ((a - b).abs() * &m).sum(Kind::Float).double_value(&[]) / m.sum(Kind::Float).double_value(&[])
}

#[test]
fn warping_by_ground_truth_reproduces_the_left_view() {
    let (left, right, gt_left, gt_right) = art();
    let (l, r) = (left.to_tensor(), right.to_tensor());
    let (d, _) = disparity_tensor(&gt_left);
    // Occluded pixels have no correspondence to reproduce: compare on the non-occluded ones.
    let noc: Vec<f32> = non_occluded(&gt_left, &gt_right).into_iter().map(|b| b as u8 as f32).collect();
    let noc = Tensor::from_slice(&noc).view([1, 1, gt_left.height as i64, gt_left.width as i64]);
    let (rec, valid) = warp(&r, &d, Lookup::Left);
    let mask = noc * valid;
    let at_truth = masked_l1(&rec, &l, &mask);
    let (rec_off, _) = warp(&r, &(&d + 4.0), Lookup::Left);
    let off = masked_l1(&rec_off, &l, &mask);
    let (rec_zero, _) = warp(&r, &d.zeros_like(), Lookup::Left);
    let zero = masked_l1(&rec_zero, &l, &mask);
    assert!(at_truth < 0.5 * off, "L1 at truth {at_truth:.4} vs +4 px {off:.4}");
    assert!(at_truth < 0.25 * zero, "L1 at truth {at_truth:.4} vs d = 0 {zero:.4}");
}

#[test]
fn motorcycle_warp_by_ground_truth_beats_a_wrong_disparity() {
    let specs = sssmnet::dataset::discover(&data().join("motorcycle")).unwrap();
    let s = specs[0].load(1.0).unwrap();
    let (l, r) = (s.left.to_tensor(), s.right.to_tensor());
    let (d, known) = disparity_tensor(s.gt_left.as_ref().unwrap());
    let (rec, valid) = warp(&r, &d, Lookup::Left);
    let mask = known * valid;
    let truth = masked_l1(&rec, &l, &mask);
    let wrong = masked_l1(&warp(&r, &(&d * 0.8), Lookup::Left).0, &l, &mask);
    assert!(truth < 0.6 * wrong, "L1 at truth {truth:.4}, at 0.8 x truth {wrong:.4}");
}

#[test]
fn each_loss_term_is_lower_at_the_true_disparity() {
    let (left, right, gt_left, gt_right) = art();
    let (l, r) = (left.to_tensor(), right.to_tensor());
    let (dl, kl) = disparity_tensor(&gt_left);
    let (dr, kr) = disparity_tensor(&gt_right);
    let cfg = LossConfig::default();
    let mask = |d: &Tensor, k: &Tensor| warp(&r, d, Lookup::Left).1 * k;
    let unary = |d: &Tensor| unary_term(&l, &warp(&r, d, Lookup::Left).0, &mask(d, &kl), &cfg).double_value(&[]);
    let truth = unary(&dl);
    for off in [-3.0, -1.5, 1.5, 3.0] {
        let u = unary(&(&dl + off));
        assert!(truth < u, "unary at truth {truth:.4} not below {u:.4} at {off:+} px");
    }
    // Loop consistency with both true maps vs. a right map that disagrees.
    let looped = |dr: &Tensor| warp(&warp(&l, dr, Lookup::Right).0, &dl, Lookup::Left).0;
    let lc_truth = loop_consistency_term(&l, &looped(&dr), &(mask(&dl, &kl) * &kl)).double_value(&[]);
    let lc_off = loop_consistency_term(&l, &looped(&(&dr + 3.0)), &(mask(&dl, &kl) * &kl)).double_value(&[]);
    assert!(lc_truth < lc_off, "loop term at truth {lc_truth:.4} vs {lc_off:.4}");
    // Smoothness: noise on the true map raises it.
    tch::manual_seed(0);
    let noisy = &dl + Tensor::randn_like(&dl) * 2.0;
    let (s_truth, s_noisy) =
        (smoothness_term(&dl, &l).double_value(&[]), smoothness_term(&noisy, &l).double_value(&[]));
    assert!(s_truth < s_noisy, "smoothness at truth {s_truth:.4} vs noisy {s_noisy:.4}");
    // The whole equation (6), with unknown pixels filled by the other map's value at 0 weight.
    let _ = kr;
    let total = |a: &Tensor, b: &Tensor| total_loss(&l, &r, a, b, &cfg, 0.001, 0.001).1.total;
    assert!(total(&dl, &dr) < total(&(&dl + 2.0), &(&dr + 2.0)));
}

#[test]
fn gradients_reach_every_parameter() {
    let (left, right, _, _) = art();
    let crop = |t: Tensor| t.narrow(2, 100, 64).narrow(3, 200, 128);
    let (l, r) = (crop(left.to_tensor()), crop(right.to_tensor()));
    let model = Model::new(&NetConfig::fast(), Device::Cpu, 0).unwrap();
    // The refinement's output layer starts at zero (the identity), so before the first step only
    // that layer has a gradient; give it the small values a first step would.
    let mut out = model.vs.variables()["refinement.output.weight"].shallow_clone();
    tch::no_grad(|| out.copy_(&(out.randn_like() * 1e-2)));
    let (pl, pr) = model.net.forward_stereo(&l, &r).unwrap();
    let (loss, _) = total_loss(&l, &r, &pl.disparity, &pr.disparity, &LossConfig::default(), 0.001, 0.001);
    loss.backward();
    for (name, var) in model.vs.variables() {
        let g = var.grad();
        assert!(g.defined(), "no gradient for {name}");
        assert!(g.abs().sum(Kind::Float).double_value(&[]) > 0.0, "zero gradient for {name}");
    }
}

#[test]
fn the_proxy_term_is_lowest_at_the_matchers_labels_and_near_the_truth() {
    let s = middlebury("Art", 0.6667);
    let labels = ProxyLabels::from_images(&s.left, &s.right, &SgmConfig::default()).unwrap();
    let at = |d: &Tensor| proxy_term(d, &labels.left).double_value(&[]);
    let exact = labels.left.nan_to_num(0.0, 0.0, 0.0);
    assert!(at(&exact) < 1e-6, "{}", at(&exact));
    assert!(at(&(&exact + 1.0)) > 0.99, "1 px off everywhere: {}", at(&(&exact + 1.0)));
    // The labels agree with the ground truth: where both exist, the term prefers the truth to the
    // truth shifted.
    let (gt, known) = disparity_tensor(s.gt_left.as_ref().unwrap());
    let checked = labels.left.where_self(&known.to_kind(Kind::Bool), &Tensor::from(f32::NAN));
    let at_checked = |d: &Tensor| proxy_term(d, &checked).double_value(&[]);
    let (truth, shifted) = (at_checked(&gt), at_checked(&(&gt + 2.0)));
    assert!(truth < 1.5 && truth < 0.6 * shifted, "truth {truth:.3} vs truth + 2 px {shifted:.3}");
}

#[test]
fn gradients_reach_every_parameter_through_the_proxy_term() {
    let s = middlebury("Art", 0.6667);
    let labels = ProxyLabels::from_images(&s.left, &s.right, &SgmConfig::default()).unwrap().crop(60, 120, 64, 128);
    let crop = |t: Tensor| t.narrow(2, 60, 64).narrow(3, 120, 128);
    let (l, r) = (crop(s.left.to_tensor()), crop(s.right.to_tensor()));
    let model = Model::new(&NetConfig::fast(), Device::Cpu, 0).unwrap();
    // As above: the refinement's zero-initialised output layer gets the values of a first step.
    let mut out = model.vs.variables()["refinement.output.weight"].shallow_clone();
    tch::no_grad(|| out.copy_(&(out.randn_like() * 1e-2)));
    let (pl, pr) = model.net.forward_stereo(&l, &r).unwrap();
    (proxy_term(&pl.disparity, &labels.left) + proxy_term(&pr.disparity, &labels.right)).backward();
    for (name, var) in model.vs.variables() {
        let g = var.grad();
        assert!(g.defined() && g.abs().sum(Kind::Float).double_value(&[]) > 0.0, "no gradient for {name}");
    }
}

#[test]
fn the_max_depth_heuristic_at_the_papers_weight_prefers_a_flattened_floor() {
    // Wood2's floor is a plank whose grain runs along the epipolar lines: shifting it matches almost
    // as well as the truth, so per pixel of disparity omega_m = 0.001 outweighs the photometric
    // evidence, and online adaptation with it drove the floor to zero disparity. Without the
    // heuristic the truth is the lower loss. (Why `OnlineConfig` uses w_m = 0.)
    let s = middlebury("Wood2", 0.6667);
    let (l, r) = (s.left.to_tensor(), s.right.to_tensor());
    let (dl, _) = disparity_tensor(s.gt_left.as_ref().unwrap());
    let (dr, _) = disparity_tensor(s.gt_right.as_ref().unwrap());
    let h = s.left.height as i64;
    let floor_start = h * 62 / 100;
    let keep = Tensor::ones_like(&dl);
    let _ = keep.narrow(2, floor_start, h - floor_start).fill_(0.0);
    let (flat_l, flat_r) = (&dl * &keep, &dr * &keep);
    let cfg = LossConfig::default();
    let total = |a: &Tensor, b: &Tensor, w_m: f64| total_loss(&l, &r, a, b, &cfg, 0.001, w_m).1.total;
    let (truth, flat) = (total(&dl, &dr, 0.001), total(&flat_l, &flat_r, 0.001));
    assert!(flat < truth, "with omega_m 0.001: flattened {flat:.4}, truth {truth:.4}");
    let (truth, flat) = (total(&dl, &dr, 0.0), total(&flat_l, &flat_r, 0.0));
    assert!(truth < flat, "without it: truth {truth:.4}, flattened {flat:.4}");
}
