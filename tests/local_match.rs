//! Local matching around an estimate (src/matcher/local.rs) on real Middlebury data at third size;
//! ground truth only scores. Bounds measured (BENCHMARKS.md, "Local matching"), with margin.

use std::path::Path;

use sssmnet::dataset::StereoSample;
use sssmnet::image_io::DisparityMap;
use sssmnet::matcher::local::{refine, LocalMatchConfig};
use sssmnet::metrics::evaluate_pair;
use sssmnet::{checkpoint, dataset};
use tch::Device;

fn middlebury(scene: &str) -> StereoSample {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/middlebury").join(scene);
    dataset::with_ground_truth(dataset::discover(&dir).unwrap())[0].load(0.6667).unwrap()
}

#[test]
fn an_estimate_pixels_off_the_ground_truth_is_pulled_onto_it() {
    let s = middlebury("Art");
    let gt = s.gt_left.as_ref().unwrap();
    // The ground truth pushed off by up to 6 px either way, pixel by pixel (a fixed pseudo-random
    // pattern), where the network's estimate would be; holes become 0.
    let off = |i: usize| ((i * 2_654_435_761) % 13) as f32 - 6.0;
    let data = gt.data.iter().enumerate().map(|(i, &g)| if g.is_finite() { g + off(i) } else { 0.0 }).collect();
    let mut d = DisparityMap { width: gt.width, height: gt.height, data };
    let before = evaluate_pair(&d, gt, s.gt_right.as_ref()).noc.bad_1;
    let stats = refine(&s.left, &s.right, &mut d, &LocalMatchConfig { threads: 2, ..Default::default() }).unwrap();
    let after = evaluate_pair(&d, gt, s.gt_right.as_ref()).noc.bad_1;
    assert!(before > 75.0, "the perturbed estimate should be mostly wrong: {before:.2} %");
    assert!(after < MAX_BAD1_FROM_PERTURBED, "bad-1 {before:.2} % -> {after:.2} % ({stats:?})");
}

#[test]
fn local_matching_lowers_the_error_of_the_shipped_weights() {
    tch::set_num_threads(1);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut model = checkpoint::load(&root.join("weights/fast.safetensors"), Device::Cpu).unwrap();
    let s = middlebury("Art");
    let gt = s.gt_left.as_ref().unwrap();
    let alone = evaluate_pair(&model.predict_images(&s.left, &s.right).unwrap().0, gt, s.gt_right.as_ref()).noc;
    model.set_local_match(Some(LocalMatchConfig::default()));
    let (d, _) = model.predict_images(&s.left, &s.right).unwrap();
    assert!(d.data.iter().all(|v| v.is_finite()), "disparities stay finite");
    let local = evaluate_pair(&d, gt, s.gt_right.as_ref()).noc;
    assert!(local.bad_1 < MAX_BAD1_SHIPPED, "bad-1 {:.2} % -> {:.2} %", alone.bad_1, local.bad_1);
    assert!(local.bad_0_5 < alone.bad_0_5 - MIN_GAIN_BAD05, "bad-0.5 {:.2} % -> {:.2} %", alone.bad_0_5, local.bad_0_5);
}

/// Measured on Art: 76.90 % -> 15.10 % bad-1 (81 % of the pixels replaced).
const MAX_BAD1_FROM_PERTURBED: f64 = 19.0;
/// Measured on Art: bad-1 44.84 % -> 22.04 %, bad-0.5 61.53 % -> 29.38 %.
const MAX_BAD1_SHIPPED: f64 = 27.0;
const MIN_GAIN_BAD05: f64 = 25.0;
