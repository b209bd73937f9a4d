//! The shipped weights (weights/fast.safetensors, made by scripts/pretrain.sh without ground truth)
//! still work: on Motorcycle they beat a bound measured when they were shipped, with margin. A
//! broken checkpoint, a changed network or a regression in the pipeline fails here.

use std::path::Path;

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
