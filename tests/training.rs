//! A few hundred self-supervised steps on a real pair lower the loss (the trend, not a time), and a
//! short run with the proxy term lowers the error of a scene the run never saw.

use std::path::Path;

use sssmnet::config::{LossConfig, OptimConfig, Optimizer};
use sssmnet::matcher::SgmConfig;
use sssmnet::online::OnlineConfig;
use sssmnet::proxy::ProxyLabels;
use sssmnet::trainer::{random_crop, Rng};
use sssmnet::{Model, NetConfig, Trainer};
use tch::Device;

#[test]
fn training_on_a_real_pair_lowers_the_loss() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/motorcycle");
    let pair = sssmnet::dataset::discover(&dir).unwrap().remove(0).load(0.5).unwrap();
    // Stage 1 of scripts/pretrain.sh, shortened: the network without its refinement (which stage 2
    // adds), the hypothesis-level term alone first, then the paper's terms too.
    let config = NetConfig { refinement: Default::default(), ..NetConfig::fast() };
    let model = Model::new(&config, Device::Cpu, 0).unwrap();
    let loss = LossConfig {
        scales: vec![1, 2, 4],
        w_volume: 1.0,
        photometric_hold: 60,
        w_m_hold: u64::MAX,
        ..Default::default()
    };
    let optim = OptimConfig { optimizer: Optimizer::Adam, ..Default::default() };
    let mut trainer = Trainer::new(model, loss, optim).unwrap();
    let mut rng = Rng::new(0);
    // Fixed evaluation crops, measured before and after.
    let evals: Vec<_> =
        (0..4).map(|_| random_crop(&pair.left, &pair.right, None, 96, 160, &mut rng)).map(|(l, r, _)| (l, r)).collect();
    let measure = |t: &Trainer| evals.iter().map(|(l, r)| t.evaluate_loss(l, r).unwrap().total).sum::<f64>() / 4.0;
    let before = measure(&trainer);
    let mut curve = Vec::new();
    let mut at_hold_end = f64::NAN;
    for step in 0..200 {
        if step == 60 {
            at_hold_end = measure(&trainer);
        }
        let (l, r, _) = random_crop(&pair.left, &pair.right, None, 96, 160, &mut rng);
        let report = trainer.train_step(&l, &r, None, None).unwrap();
        assert!(report.terms.total.is_finite(), "step {step}: loss {}", report.terms.total);
        curve.push(report.terms.total);
    }
    let after = measure(&trainer);
    // The training objective changes at the end of the hold, and single random crops are noisy:
    // the trend is asserted on the fixed held-out crops, overall and over the full-loss phase.
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let (hold_start, hold_end) = (mean(&curve[..20]), mean(&curve[40..60]));
    assert!(after < 0.9 * before, "held-out loss {before:.4} -> {after:.4}");
    assert!(after < at_hold_end, "full-loss phase: held-out loss {at_hold_end:.4} -> {after:.4}");
    assert!(hold_end < hold_start, "hypothesis-term phase: {hold_start:.4} -> {hold_end:.4}");
}

#[test]
fn a_short_run_with_the_proxy_term_lowers_the_error_of_an_unseen_scene() {
    // The realtime preset from scratch, 200 steps on crops of Art with the proxy term and the
    // paper's photometric terms (the online learner's loss), scored on Books, never seen.
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/middlebury");
    let load = |scene: &str| {
        let specs = sssmnet::dataset::discover(&data.join(scene)).unwrap();
        specs.into_iter().find(|p| p.gt_left.is_some()).unwrap().load(0.6667).unwrap()
    };
    let (train, unseen) = (load("Art"), load("Books"));
    let model = Model::new(&NetConfig::realtime(), Device::Cpu, 0).unwrap();
    let score = |m: &Model| {
        let (d, _) = m.predict_images(&unseen.left, &unseen.right).unwrap();
        sssmnet::metrics::evaluate_pair(&d, unseen.gt_left.as_ref().unwrap(), unseen.gt_right.as_ref()).noc
    };
    let before = score(&model);
    let labels = ProxyLabels::from_images(&train.left, &train.right, &SgmConfig::default()).unwrap();
    let loss = LossConfig { w_proxy: 1.0, ..OnlineConfig::default().loss };
    let optim = OptimConfig { optimizer: Optimizer::Adam, ..Default::default() };
    let mut trainer = Trainer::new(model, loss, optim).unwrap();
    let mut rng = Rng::new(1);
    for _ in 0..200 {
        let (l, r, p) = random_crop(&train.left, &train.right, Some(&labels), 160, 288, &mut rng);
        trainer.train_step(&l, &r, p.as_ref(), None).unwrap();
    }
    let after = score(&trainer.model);
    // Measured: EPE 15.81 -> 12.62 px (bad-3 81.6 -> 89.4 %: 200 steps on one scene teach the
    // disparity range before they teach matching; pretraining takes thousands, weights/README.md).
    assert!(after.epe < 0.9 * before.epe, "Books EPE {:.2} -> {:.2} px", before.epe, after.epe);
}
