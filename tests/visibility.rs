//! The visibility constraint (src/visibility.rs) on real Middlebury data at third size; ground
//! truth only scores. Bounds measured (BENCHMARKS.md, "Occlusions at inference"), with margin.

use std::path::Path;

use sssmnet::dataset::StereoSample;
use sssmnet::matcher::local::LocalMatchConfig;
use sssmnet::metrics::{evaluate, non_occluded};
use sssmnet::visibility::{covered, fill_covered};
use sssmnet::{checkpoint, dataset};
use tch::Device;

fn middlebury(scene: &str) -> StereoSample {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/middlebury").join(scene);
    dataset::with_ground_truth(dataset::discover(&dir).unwrap())[0].load(0.6667).unwrap()
}

#[test]
fn what_the_ground_truth_covers_the_right_view_does_not_see() {
    for scene in ["Books", "Monopoly", "Wood1"] {
        let s = middlebury(scene);
        let (gl, gr) = (s.gt_left.as_ref().unwrap(), s.gt_right.as_ref().unwrap());
        let noc = non_occluded(gl, gr);
        let c = covered(gl);
        // Covered pixels with ground truth, and those the right view's ground truth disagrees with.
        let hits: Vec<bool> =
            c.iter().zip(&gl.data).zip(&noc).filter(|((c, g), _)| **c && g.is_finite()).map(|(_, n)| !n).collect();
        let precision = hits.iter().filter(|o| **o).count() as f64 / hits.len().max(1) as f64;
        // Measured: 4742 covered at 98.2 % (Books), 12113 at 99.4 % (Monopoly), 9933 at 99.9 % (Wood1).
        assert!(
            hits.len() > 3000 && precision > MIN_PRECISION,
            "{scene}: {} covered, {precision:.3} occluded",
            hits.len()
        );
    }
}

#[test]
fn the_fill_lowers_the_error_of_the_shipped_weights_over_all_pixels() {
    tch::set_num_threads(1);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut model = checkpoint::load(&root.join("weights/realtime.safetensors"), Device::Cpu).unwrap();
    // As the node infers by default (`model.inference_stages` 1, `model.local_match`).
    model.set_inference_stages(Some(1));
    model.set_local_match(Some(LocalMatchConfig::default()));
    let s = middlebury("Wood1");
    let gt = s.gt_left.as_ref().unwrap();
    let (d, confidence) = model.predict_images(&s.left, &s.right).unwrap();
    let before = evaluate(&d, gt, None).bad_1;
    let mut filled = d.clone();
    let which = fill_covered(&mut filled);
    let n = which.iter().filter(|f| **f).count();
    let after = evaluate(&filled, gt, None).bad_1;
    assert!(n > 0 && after < before - MIN_GAIN_BAD1, "bad-1 {before:.2} % -> {after:.2} % ({n} pixels filled)");
    // Through the model, as the node runs it: the same disparities, and confidence 0 where filled.
    model.set_visibility_fill(true);
    let (d_node, c_node) = model.predict_images(&s.left, &s.right).unwrap();
    assert_eq!(d_node.data, filled.data);
    for ((c, c_before), f) in c_node.data.iter().zip(&confidence.data).zip(&which) {
        assert_eq!(*c, if *f { 0.0 } else { *c_before });
    }
}

const MIN_PRECISION: f64 = 0.95;
/// Measured on Wood1: 17.21 % -> 13.78 % bad-1 over all pixels with ground truth.
const MIN_GAIN_BAD1: f64 = 2.0;
