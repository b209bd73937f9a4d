//! Guided inference (src/guidance.rs) on a real scene: the shipped weights guided by the
//! semi-global matcher's confident disparities are far more accurate than alone. Bounds measured on
//! Art at third size (BENCHMARKS.md: 44.84 % bad-1 alone, 18.83 % guided), with margin.

use std::path::Path;

use sssmnet::guidance::Guidance;
use sssmnet::metrics::evaluate_pair;
use sssmnet::{checkpoint, dataset};
use tch::Device;

const MAX_GUIDED_BAD1: f64 = 24.0;
const MIN_GAIN: f64 = 15.0;

#[test]
fn guidance_by_the_matcher_lowers_the_error_of_a_dev_scene() {
    tch::set_num_threads(1);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut model = checkpoint::load(&root.join("weights/fast.safetensors"), Device::Cpu).unwrap();
    let scene = dataset::with_ground_truth(dataset::discover(&root.join("../shared/data/middlebury/Art")).unwrap());
    let pair = scene[0].load(0.6667).unwrap();
    let gt = pair.gt_left.as_ref().unwrap();
    let alone = evaluate_pair(&model.predict_images(&pair.left, &pair.right).unwrap().0, gt, pair.gt_right.as_ref());
    model.set_guidance(Some(Guidance::default()));
    let (disparity, _) = model.predict_images(&pair.left, &pair.right).unwrap();
    assert!(disparity.data.iter().all(|d| d.is_finite()), "guided disparities are finite");
    let guided = evaluate_pair(&disparity, gt, pair.gt_right.as_ref());
    let (a, g) = (alone.noc.bad_1, guided.noc.bad_1);
    assert!(g < MAX_GUIDED_BAD1, "guided bad-1 {g:.2} % (bound {MAX_GUIDED_BAD1} %)");
    assert!(a - g > MIN_GAIN, "guided bad-1 {g:.2} % against {a:.2} % alone: less than {MIN_GAIN} points better");
}
