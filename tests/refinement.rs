//! The refinement learns from the photometric loss alone: given a coarse, offset disparity of a real
//! Middlebury pair (what a 1/8 volume and bilinear upsampling give), training only the refinement on
//! the unary term moves its output towards the ground truth it never sees.

use std::path::Path;

use sssmnet::config::RefinementConfig;
use sssmnet::losses::unary_term;
use sssmnet::metrics::non_occluded;
use sssmnet::refinement::Refinement;
use sssmnet::warp::{warp, Lookup};
use sssmnet::{LossConfig, SsSMnet};
use tch::nn::{self, OptimizerConfig};
use tch::{Device, Kind, Tensor};

#[test]
fn refinement_trained_on_the_photometric_loss_approaches_the_ground_truth() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/middlebury/Art");
    let specs = sssmnet::dataset::discover(&root).unwrap();
    let s = specs.iter().find(|p| p.gt_left.is_some()).unwrap().load(0.25).unwrap();
    let (gt, gt_r) = (s.gt_left.unwrap(), s.gt_right.unwrap());
    let (h, w) = (gt.height as i64, gt.width as i64);
    let truth = Tensor::from_slice(&gt.data).view([1, 1, h, w]);
    let noc: Vec<f32> = non_occluded(&gt, &gt_r).into_iter().map(|b| b as u8 as f32).collect();
    let noc = Tensor::from_slice(&noc).view([1, 1, h, w]) * truth.isfinite().to_kind(Kind::Float);
    let truth = truth.nan_to_num(0.0, Some(0.0), Some(0.0));
    // A coarse estimate: the truth at 1/8 resolution, upsampled, 1.5 px too far.
    let coarse =
        truth.avg_pool2d([8, 8], [8, 8], [0, 0], true, true, None).upsample_bilinear2d([h, w], false, None, None) - 1.5;
    let coarse = coarse.clamp_min(0.0);
    let epe = |d: &Tensor| {
        ((d - &truth).abs() * &noc).sum(Kind::Float).double_value(&[]) / noc.sum(Kind::Float).double_value(&[])
    };

    tch::manual_seed(0);
    let vs = nn::VarStore::new(Device::Cpu);
    let cfg = RefinementConfig { channels: 16, dilations: vec![1, 2, 4, 8, 1], downsample: 1 };
    let refinement = Refinement::new(&vs.root(), &cfg).unwrap();
    let mut opt = nn::Adam::default().build(&vs, 1e-3).unwrap();
    let (l, r) = (s.left.to_tensor(), s.right.to_tensor());
    // Standardised as the network feeds them to its refinement.
    let (ln, rn) = (SsSMnet::normalize(&l), SsSMnet::normalize(&r));
    let loss_cfg = LossConfig::default();
    let before = epe(&coarse);
    for _ in 0..100 {
        let d = refinement.forward(&ln, &rn, &coarse);
        let (rec, valid) = warp(&r, &d, Lookup::Left);
        let loss = unary_term(&l, &rec, &valid, &loss_cfg);
        opt.zero_grad();
        loss.backward();
        opt.step();
    }
    let after = epe(&tch::no_grad(|| refinement.forward(&ln, &rn, &coarse)));
    println!("EPE on non-occluded pixels: coarse {before:.3} px, refined {after:.3} px");
    assert!(after < 0.8 * before, "EPE on non-occluded pixels: coarse {before:.3} px, refined {after:.3} px");
}
