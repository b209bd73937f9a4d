//! The shipped weights (weights/fast.safetensors, made by scripts/pretrain.sh, and
//! weights/realtime.safetensors, by scripts/pretrain_realtime.sh, without ground truth) still work:
//! on Motorcycle they beat a bound measured when they were shipped, with margin. A broken
//! checkpoint, a changed network or a regression in the pipeline fails here.

use std::path::Path;

use sssmnet::matcher::local::LocalMatchConfig;
use sssmnet::metrics::evaluate_pair;
use sssmnet::{checkpoint, NetConfig};
use tch::Device;

/// Measured on the shipped weights: see weights/README.md (bad-3 over all pixels with ground
/// truth, Motorcycle 741x500, no adaptation), plus margin.
const MAX_BAD3: f64 = 17.0;
const MAX_EPE: f64 = 3.2;

#[test]
fn shipped_fast_weights_beat_the_measured_bound_on_motorcycle() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = checkpoint::load(&root.join("weights/fast.safetensors"), Device::Cpu).expect("shipped weights load");
    assert_eq!(model.config(), &NetConfig::fast(), "the shipped weights are the fast preset");
    let pair =
        sssmnet::dataset::discover(&root.join("../shared/data/motorcycle")).unwrap().remove(0).load(1.0).unwrap();
    let (disparity, confidence) = model.predict_images(&pair.left, &pair.right).unwrap();
    assert!(disparity.data.iter().all(|d| d.is_finite()));
    assert!(confidence.data.iter().all(|c| (0.0..=1.0).contains(c)));
    let e = evaluate_pair(&disparity, pair.gt_left.as_ref().unwrap(), None);
    assert!(e.all.bad_3 < MAX_BAD3, "bad-3 {:.2} % (bound {MAX_BAD3} %)", e.all.bad_3);
    assert!(e.all.epe < MAX_EPE, "EPE {:.3} px (bound {MAX_EPE} px)", e.all.epe);
}

/// `realtime` with local matching, all stages at inference (the node skips the finest). Measured:
/// weights/README.md, the Motorcycle table.
const REALTIME_MAX_BAD1: f64 = 23.0;
const REALTIME_MAX_BAD3: f64 = 18.5;
const REALTIME_MAX_EPE: f64 = 3.1;

#[test]
fn shipped_realtime_weights_with_local_matching_beat_the_measured_bound_on_motorcycle() {
    tch::set_num_threads(2);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut model =
        checkpoint::load(&root.join("weights/realtime.safetensors"), Device::Cpu).expect("shipped weights load");
    assert_eq!(model.config(), &NetConfig::realtime(), "the shipped weights are the realtime preset");
    model.set_local_match(Some(LocalMatchConfig::default()));
    let pair =
        sssmnet::dataset::discover(&root.join("../shared/data/motorcycle")).unwrap().remove(0).load(1.0).unwrap();
    let (disparity, _) = model.predict_images(&pair.left, &pair.right).unwrap();
    assert!(disparity.data.iter().all(|d| d.is_finite()));
    let e = evaluate_pair(&disparity, pair.gt_left.as_ref().unwrap(), None);
    assert!(e.all.bad_1 < REALTIME_MAX_BAD1, "bad-1 {:.2} % (bound {REALTIME_MAX_BAD1} %)", e.all.bad_1);
    assert!(e.all.bad_3 < REALTIME_MAX_BAD3, "bad-3 {:.2} % (bound {REALTIME_MAX_BAD3} %)", e.all.bad_3);
    assert!(e.all.epe < REALTIME_MAX_EPE, "EPE {:.3} px (bound {REALTIME_MAX_EPE} px)", e.all.epe);
}
