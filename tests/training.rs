//! A few hundred self-supervised steps on a real pair lower the loss (the trend, not a time).

use std::path::Path;

use sssmnet::config::{LossConfig, OptimConfig};
use sssmnet::trainer::{random_crop, Rng};
use sssmnet::{Model, NetConfig, Trainer};
use tch::Device;

#[test]
fn training_on_a_real_pair_lowers_the_loss() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/motorcycle");
    let pair = sssmnet::dataset::discover(&dir).unwrap().remove(0).load(0.5).unwrap();
    let model = Model::new(&NetConfig::fast(), Device::Cpu, 0).unwrap();
    let loss = LossConfig { scales: vec![1, 2, 4], w_volume: 1.0, w_m_hold: u64::MAX, ..Default::default() };
    let optim = OptimConfig { optimizer: "adam".into(), ..Default::default() };
    let mut trainer = Trainer::new(model, loss, optim).unwrap();
    let mut rng = Rng::new(0);
    // Fixed evaluation crops, measured before and after.
    let evals: Vec<_> = (0..4).map(|_| random_crop(&pair.left, &pair.right, 96, 160, &mut rng)).collect();
    let measure = |t: &Trainer| evals.iter().map(|(l, r)| t.evaluate_loss(l, r).unwrap().total).sum::<f64>() / 4.0;
    let before = measure(&trainer);
    let mut curve = Vec::new();
    for step in 0..200 {
        let (l, r) = random_crop(&pair.left, &pair.right, 96, 160, &mut rng);
        let report = trainer.train_step(&l, &r).unwrap();
        assert!(report.terms.total.is_finite(), "step {step}: loss {}", report.terms.total);
        curve.push(report.terms.total);
    }
    let after = measure(&trainer);
    let early: f64 = curve[..20].iter().sum::<f64>() / 20.0;
    let late: f64 = curve[180..].iter().sum::<f64>() / 20.0;
    assert!(after < 0.9 * before, "held-out loss {before:.4} -> {after:.4}");
    assert!(late < early, "training loss {early:.4} (first 20 steps) -> {late:.4} (last 20)");
}
