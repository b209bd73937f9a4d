//! The anchor term (src/anchor.rs) on a real frame: its labels are the initial weights' own
//! disparities exactly where the matcher gave none, and steps with it keep the unlabelled pixels
//! nearer the initial output than steps without it. Wood2 (the dev scene where, without it, 8 steps
//! lose most on the unlabelled pixels) at a third of its half size, the shipped realtime weights
//! through the one stage the node runs.

use std::path::Path;

use sssmnet::anchor::anchor_labels;
use sssmnet::model::Views;
use sssmnet::online::{OnlineConfig, OnlineLearner};
use sssmnet::profile::Laps;
use sssmnet::proxy::{labeller_for, ProxyLabels};
use sssmnet::{checkpoint, dataset, LossConfig, Model};
use tch::{Device, Kind, Tensor};

const STAGES: Option<usize> = Some(1);

fn wood2() -> (Tensor, Tensor) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let specs = dataset::discover(&root.join("../shared/data/middlebury/Wood2")).unwrap();
    let p = specs[0].load(0.3333).unwrap();
    (p.left.to_tensor(), p.right.to_tensor())
}

fn shipped() -> Model {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    checkpoint::load(&root.join("weights/realtime.safetensors"), Device::Cpu).unwrap()
}

fn left_disparity(m: &Model, l: &Tensor, r: &Tensor) -> Tensor {
    let stages = STAGES.unwrap_or(usize::MAX);
    tch::no_grad(|| m.net.forward_stereo_stages(l, r, Views::Both, stages, &mut Laps::off()).unwrap().0.disparity)
}

#[test]
fn anchor_labels_are_the_initial_output_where_the_matcher_gives_none() {
    tch::set_num_threads(1);
    let (model, (l, r)) = (shipped(), wood2());
    let matcher = labeller_for(&OnlineConfig::default().matcher, model.config());
    let proxy = ProxyLabels::compute(&l, &r, &matcher, OnlineConfig::default().shaping()).unwrap();
    let anchor = anchor_labels(&model, &l, &r, Some(&proxy), STAGES).unwrap();
    let labelled = proxy.left.isfinite();
    let anchored = anchor.left.isfinite();
    // Complementary masks: every pixel has exactly one of the two labels.
    assert!(bool::try_from(labelled.logical_xor(&anchored).all()).unwrap());
    let free = labelled.logical_not().to_kind(Kind::Float).sum(Kind::Float).double_value(&[]);
    assert!(free > 0.0, "the matcher labelled every pixel: nothing to anchor");
    let d = left_disparity(&model, &l, &r);
    let gap = (d - anchor.left.nan_to_num(0.0, 0.0, 0.0)).abs() * anchored.to_kind(Kind::Float);
    assert!(gap.max().double_value(&[]) < 1e-4);
    // Without labels, every pixel is anchored.
    let all = anchor_labels(&model, &l, &r, None, STAGES).unwrap();
    assert!(bool::try_from(all.left.isfinite().all()).unwrap());
}

#[test]
fn steps_with_the_anchor_term_move_the_unlabelled_pixels_less() {
    tch::set_num_threads(1);
    let (initial, (l, r)) = (shipped(), wood2());
    let matcher = labeller_for(&OnlineConfig::default().matcher, initial.config());
    let shaping = OnlineConfig::default().shaping();
    let unlabelled = ProxyLabels::compute(&l, &r, &matcher, shaping).unwrap().left.isnan().to_kind(Kind::Float);
    let before = left_disparity(&initial, &l, &r);
    let drift = |w_anchor: f64| -> f64 {
        let config = OnlineConfig {
            learning_rate: 1e-3,
            novelty_gate: false,
            validation_frames: 0,
            max_crop: (1024, 1024),
            stages: STAGES,
            loss: LossConfig { w_anchor, ..OnlineConfig::default().loss },
            ..OnlineConfig::default()
        };
        let mut learner = OnlineLearner::new(&initial, config).unwrap();
        learner.observe(&l, &r, 0).unwrap();
        for _ in 0..6 {
            learner.step().unwrap();
        }
        let after = left_disparity(learner.model(), &l, &r);
        let moved = (after - &before).abs() * &unlabelled;
        moved.sum(Kind::Float).double_value(&[]) / unlabelled.sum(Kind::Float).double_value(&[])
    };
    let (free, anchored) = (drift(0.0), drift(1.0));
    assert!(free > 0.0, "six steps did not move the unlabelled pixels");
    assert!(anchored < 0.7 * free, "anchored {anchored:.4} px vs free {free:.4} px");
}
