//! The online learner's drift guard (src/validation.rs) on real frames: weights that got worse
//! without a loss spike (the shipped weights with noise added, as a slow drift ends up) are
//! discarded at the swap and the published weights come back, while weights that did not change
//! are published. Art and Books at a ninth of full size, the shipped weights.

mod common;

use std::path::Path;

use sssmnet::online::{OnlineConfig, OnlineLearner, StepOutcome};
use sssmnet::replay_buffer::Admission;
use sssmnet::{checkpoint, dataset};
use tch::{Device, Tensor};

use common::weights;

fn pair(scene: &str) -> (Tensor, Tensor) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let specs = dataset::discover(&root.join("../shared/data/middlebury").join(scene)).unwrap();
    let p = specs[0].load(0.3333).unwrap();
    (p.left.to_tensor(), p.right.to_tensor())
}

#[test]
fn drifted_weights_are_discarded_and_unchanged_ones_published() {
    tch::set_num_threads(1);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let shipped = checkpoint::load(&root.join("weights/fast.safetensors"), Device::Cpu).unwrap();
    let config = OnlineConfig {
        // Steps that change nothing: only the injected drift moves the weights.
        learning_rate: 0.0,
        novelty_gate: false,
        steps_per_swap: 1,
        validation_frames: 2,
        max_crop: (192, 320),
        ..OnlineConfig::default()
    };
    let mut learner = OnlineLearner::new(&shipped, config).unwrap();
    let (art, books) = (pair("Art"), pair("Books"));
    assert_eq!(learner.observe(&art.0, &art.1, 0).unwrap(), Admission::Admitted);
    // The second admitted frame is held back, with the matcher's labels.
    assert_eq!(learner.observe(&books.0, &books.1, 1).unwrap(), Admission::HeldOut);
    assert_eq!(learner.buffer.len(), 1);
    assert_eq!(learner.validation_frames(), 1);

    match learner.step().unwrap() {
        StepOutcome::Trained { swap_due: true, .. } => {}
        other => panic!("unchanged weights were not published: {other:?}"),
    }
    let ratio = learner.counters.last_validation_ratio;
    assert!((ratio - 1.0).abs() < 1e-6, "unchanged weights: ratio {ratio}");

    let published = weights(learner.model());
    tch::manual_seed(0);
    tch::no_grad(|| {
        for (_, mut t) in learner.model().vs.variables() {
            let noise = t.randn_like() * 0.5 * (t.abs().mean(tch::Kind::Float) + 1e-3);
            let _ = t.g_add_(&noise);
        }
    });
    match learner.step().unwrap() {
        StepOutcome::Discarded { ratio, ratio_to_initial } => {
            assert!(ratio > 1.02 && ratio_to_initial > 1.02, "ratios {ratio}, {ratio_to_initial}");
        }
        other => {
            panic!("drifted weights were not discarded: {other:?}, ratio {}", learner.counters.last_validation_ratio)
        }
    }
    assert_eq!(learner.counters.validation_rejections, 1);
    assert_eq!(learner.counters.rollbacks, 0, "a discard is not a spike rollback");
    for (a, b) in published.iter().zip(weights(learner.model())) {
        assert!(a.equal(&b), "the published weights were not restored");
    }
}
