//! The uniqueness constraint (src/visibility.rs) on real Middlebury data at third size; ground
//! truth only scores. Bounds measured (BENCHMARKS.md, "The visibility fill"), with margin.

use std::path::Path;

use sssmnet::dataset::StereoSample;
use sssmnet::image_io::{matched_column, DisparityMap};
use sssmnet::matcher::census;
use sssmnet::matcher::local::LocalMatchConfig;
use sssmnet::metrics::{evaluate, non_occluded};
use sssmnet::visibility::{conflicts, fill_conflicts, COST_WINDOW_HALF};
use sssmnet::{checkpoint, dataset};
use tch::Device;

fn middlebury(scene: &str) -> StereoSample {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/middlebury").join(scene);
    dataset::with_ground_truth(dataset::discover(&dir).unwrap())[0].load(0.6667).unwrap()
}

/// Per pixel, whether another pixel of its row claims the same right-view pixel at a disparity
/// more than 1 px larger: a depth conflict, not two samples of one surface.
fn nearer_claimant(d: &DisparityMap) -> Vec<bool> {
    let mut out = vec![false; d.data.len()];
    for (row, o) in d.data.chunks_exact(d.width).zip(out.chunks_exact_mut(d.width)) {
        let mut nearest = vec![f32::NEG_INFINITY; d.width];
        for (x, &v) in row.iter().enumerate() {
            if let Some(m) = matched_column(x, v, d.width) {
                nearest[m] = nearest[m].max(v);
            }
        }
        for (x, (&v, o)) in row.iter().zip(o.iter_mut()).enumerate() {
            *o = matched_column(x, v, d.width).is_some_and(|m| nearest[m] > v + 1.0);
        }
    }
    out
}

#[test]
fn where_the_ground_truth_loses_its_match_to_a_nearer_surface_the_right_view_does_not_see_it() {
    for scene in ["Books", "Monopoly", "Wood1"] {
        let s = middlebury(scene);
        let (gl, gr) = (s.gt_left.as_ref().unwrap(), s.gt_right.as_ref().unwrap());
        let noc = non_occluded(gl, gr);
        let cost = census::Pair::of(&s.left, &s.right, 1).unwrap().cost_at(&gl.data, COST_WINDOW_HALF).unwrap();
        let lost = conflicts(gl, &cost).unwrap();
        let nearer = nearer_claimant(gl);
        // Pixels with ground truth that lose their match to a nearer surface, and whether the right
        // view's ground truth disagrees with them; and the share of those in conflict that lose.
        let conflicted: Vec<(bool, bool)> =
            (0..lost.len()).filter(|&i| nearer[i] && gl.data[i].is_finite()).map(|i| (lost[i], !noc[i])).collect();
        let losing: Vec<bool> = conflicted.iter().filter(|(l, _)| *l).map(|(_, o)| *o).collect();
        let share = |v: &[bool]| v.iter().filter(|b| **b).count() as f64 / v.len().max(1) as f64;
        let precision = share(&losing);
        let lose = share(&conflicted.iter().map(|(l, _)| *l).collect::<Vec<_>>());
        // Measured: 3536 of 3707 lose at 97.1 % occluded (Books), 11584 of 11724 at 99.2 %
        // (Monopoly), 9256 of 9299 at 98.1 % (Wood1).
        assert!(
            losing.len() > 3000 && precision > MIN_PRECISION && lose > MIN_LOSING,
            "{scene}: {} of {} in conflict with a nearer surface lose ({lose:.3}), {precision:.3} of them occluded",
            losing.len(),
            conflicted.len()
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
    let cost = census::Pair::of(&s.left, &s.right, 1).unwrap().cost_at(&d.data, COST_WINDOW_HALF).unwrap();
    let which = fill_conflicts(&mut filled, &cost).unwrap();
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
const MIN_LOSING: f64 = 0.9;
/// Measured on Wood1: 17.21 % -> 10.68 % bad-1 over all pixels with ground truth (27818 pixels
/// filled).
const MIN_GAIN_BAD1: f64 = 5.0;
