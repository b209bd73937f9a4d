//! `sssmnet eval`: accuracy of weights on pairs with ground truth, optionally after the
//! self-improving protocol (N self-supervised steps on each pair alone, section 4).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use serde_json::json;
use sssmnet::dataset;
use sssmnet::image_io::DisparityMap;
use sssmnet::metrics::{self, Evaluation};
use sssmnet::model::{Model, Views};
use sssmnet::online::{OnlineConfig, OnlineLearner};
use sssmnet::proxy::{labeller_for, ProxyLabels};
use sssmnet::validation;
use sssmnet::LossConfig;

use sssmnet_node::pipeline::settings::PipelineSettings;
use sssmnet_node::replay::report;

use super::common;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Weights to score (default: the shipped weights of --preset).
    #[arg(long)]
    weights: Option<PathBuf>,
    #[arg(long)]
    preset: Option<String>,
    /// A scene folder, a folder of scenes, or a manifest; only pairs with ground truth are scored.
    #[arg(long, required = true)]
    data: Vec<PathBuf>,
    /// Resize factor before evaluation: 0.6667 is the paper's third size for the half-size
    /// Middlebury scenes.
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// Self-supervised steps on each pair before predicting it (100: the paper's protocol).
    #[arg(long, default_value_t = 0)]
    adapt_steps: usize,
    /// Learning rate of the adaptation steps (the per-scene protocol's; results of 3e-3 and 1e-3
    /// in README.md).
    #[arg(long, default_value_t = 3e-3)]
    adapt_lr: f64,
    /// Smoothness weight omega_s of the adaptation steps (the per-scene protocol's, as in
    /// `OnlineConfig::default()`; the node's stream uses `online_learning.smoothness_weight`).
    #[arg(long, default_value_t = OnlineConfig::default().smoothness_weight)]
    adapt_smoothness: f64,
    #[arg(long, default_value = "auto")]
    device: String,
    #[arg(long)]
    threads: Option<usize>,
    #[command(flatten)]
    bits: common::Bits,
    /// Write per-pair and mean metrics as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Weight of the hypothesis-level term during adaptation (0: the paper's loss alone; 1: the
    /// node's default, `online_learning.hypothesis_weight`).
    #[arg(long, default_value_t = OnlineConfig::default().loss.w_volume)]
    adapt_w_volume: f64,
    /// Weight omega_m of the maximum-depth heuristic (equation 10) during adaptation (0: the
    /// node's default, `online_learning.max_depth_weight`; the paper's 0.001 flattens scenes
    /// that are ambiguous along the epipolar line).
    #[arg(long, default_value_t = OnlineConfig::default().loss.w_m)]
    adapt_w_max_depth: f64,
    /// Weight of the proxy term during adaptation: L1 to the semi-global matcher's confident
    /// disparities of the pair (0: the photometric loss alone; default: the node's
    /// `online_learning.proxy_weight`).
    #[arg(long, default_value_t = OnlineConfig::default().loss.w_proxy)]
    adapt_w_proxy: f64,
    /// Weight of the photometric terms (omega_p, omega_c) during adaptation (0 with a proxy weight:
    /// the proxy term and smoothness alone).
    #[arg(long, default_value_t = OnlineConfig::default().loss.w_p)]
    adapt_w_photometric: f64,
    /// Weight of the anchor term during adaptation: L1 to the initial weights' disparities where
    /// the matcher gives no label (default: the node's `online_learning.anchor_weight`).
    #[arg(long, default_value_t = OnlineConfig::default().loss.w_anchor)]
    adapt_w_anchor: f64,
    /// Score inference without the refinement (`model.refinement: false`); adaptation still trains it.
    #[arg(long)]
    no_refinement: bool,
    /// Guided inference (Poggi et al., CVPR 2019): the semi-global matcher's confident disparities
    /// of the pair sharpen the cost volume around them (`guidance`).
    #[arg(long)]
    guided: bool,
    /// Score the network's estimate without the local matching around it (`model.local_match`,
    /// on by default as in the node).
    #[arg(long)]
    no_local_match: bool,
    /// Fill the runs of each estimate that lose their match with the background
    /// (`model.visibility_fill`; default the node's).
    #[arg(long, default_value_t = PipelineSettings::default().visibility_fill, action = clap::ArgAction::Set)]
    visibility_fill: bool,
    /// Coarse-to-fine stages run at inference (`model.inference_stages`; 0 = all; default the
    /// node's).
    #[arg(long, default_value_t = PipelineSettings::default().inference_stages)]
    inference_stages: i64,
    /// Write each pair's disparity, ground truth and error PNGs here.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Crop of each adaptation step, drawn at random from the pair as the node's online steps are
    /// (`online_learning.crop_height` x `crop_width`); default the whole pair, the paper's protocol.
    #[arg(long, num_args = 2, value_names = ["HEIGHT", "WIDTH"])]
    adapt_crop: Option<Vec<usize>>,
    /// The adaptation steps leave the feature extractor as it is (`online_learning.freeze_features`).
    #[arg(long)]
    adapt_freeze_features: bool,
    /// Decay of the moving average of the trained weights that is scored
    /// (`online_learning.weight_average`; 0, the learning core's default, scores the trained
    /// weights).
    #[arg(long, default_value_t = OnlineConfig::default().weight_average)]
    adapt_weight_average: f64,
    /// Ceiling of that average's decay as the steps accumulate (`online_learning.weight_average_max`;
    /// at or below the decay, none).
    #[arg(long, default_value_t = OnlineConfig::default().weight_average_max)]
    adapt_weight_average_max: f64,
    /// The matcher's labels filled along rows between labels within this many pixels of each
    /// other during adaptation (`online_learning.label_fill`; 0 = the matcher's labels alone).
    #[arg(long, default_value_t = OnlineConfig::default().label_fill)]
    adapt_label_fill: f64,
    /// Flat image segments whose labels agree, for at least this share of them, on one surface get
    /// it during adaptation (`online_learning.label_segments`; 0 = no segment fill).
    #[arg(long, default_value_t = OnlineConfig::default().label_segments)]
    adapt_label_segments: f64,
    /// Labels whose match lies within this many pixels of the other view's edge are dropped during
    /// adaptation (`online_learning.label_edge_margin`; 0 = none).
    #[arg(long, default_value_t = OnlineConfig::default().label_edge_margin)]
    adapt_label_edge_margin: f64,
}

fn row(name: &str, e: &Evaluation) -> String {
    let (n, a) = (&e.noc, &e.all);
    format!(
        "{name:<28} {:>6.2} {:>6.2} {:>6.2} {:>6.2} {:>6.3} {:>6.2} | {:>6.2} {:>6.2} {:>6.3}",
        n.bad_0_5, n.bad_1, n.bad_2, n.bad_3, n.epe, n.d1, a.bad_1, a.bad_3, a.epe
    )
}

pub fn run(args: Args) -> Result<()> {
    common::set_threads(args.threads);
    let device = common::device(&args.device)?;
    let mut base = common::load_model(args.weights.as_deref(), args.preset.as_deref(), device)?;
    // Inference as the node runs it, with this command's switches.
    let inference = PipelineSettings {
        refinement: !args.no_refinement,
        guided: args.guided,
        local_match: PipelineSettings::default().local_match && !args.no_local_match,
        visibility_fill: args.visibility_fill,
        inference_stages: args.inference_stages,
        ..PipelineSettings::default()
    };
    inference.configure_inference(&mut base);
    let mut pairs = Vec::new();
    for d in &args.data {
        pairs.extend(dataset::with_ground_truth(dataset::discover(d)?));
    }
    anyhow::ensure!(!pairs.is_empty(), "no pair with ground truth in {:?}", args.data);
    println!(
        "{:<28} {:>6} {:>6} {:>6} {:>6} {:>6} {:>6} | {:>6} {:>6} {:>6}",
        "pair (noc | all)", "bad.5", "bad1", "bad2", "bad3", "EPE", "D1", "bad1", "bad3", "EPE"
    );
    let mut results = Vec::new();
    for spec in &pairs {
        let sample = spec.load(args.scale).with_context(|| format!("loading {}", spec.name))?;
        let sample = args.bits.apply(sample);
        let gt = sample.gt_left.as_ref().context("ground truth vanished")?;
        let t = Instant::now();
        let before = base.predict_images(&sample.left, &sample.right)?.0;
        let (disparity, adapt_s, guard) = if args.adapt_steps > 0 {
            // The same online learner the node and `replay --adapt-steps` run, on this pair alone.
            let config = OnlineConfig {
                learning_rate: args.adapt_lr,
                smoothness_weight: args.adapt_smoothness,
                novelty_gate: false,
                max_crop: match args.adapt_crop.as_deref() {
                    Some(&[h, w]) => (h, w),
                    _ => (sample.left.height, sample.left.width),
                },
                loss: LossConfig {
                    w_volume: args.adapt_w_volume,
                    w_m: args.adapt_w_max_depth,
                    w_proxy: args.adapt_w_proxy,
                    w_anchor: args.adapt_w_anchor,
                    w_p: args.adapt_w_photometric,
                    w_c: args.adapt_w_photometric,
                    ..OnlineConfig::default().loss
                },
                seed: args.seed,
                // The stages inference runs, as the node trains them.
                stages: inference.online_config().stages,
                freeze_features: args.adapt_freeze_features,
                weight_average: args.adapt_weight_average,
                weight_average_max: args.adapt_weight_average_max,
                label_fill: args.adapt_label_fill,
                label_segments: args.adapt_label_segments,
                label_edge_margin: args.adapt_label_edge_margin,
                ..Default::default()
            };
            let (l, r) = (sample.left.to_tensor(), sample.right.to_tensor());
            let mut learner = OnlineLearner::new(&base, config)?;
            learner.observe(&l, &r, 0)?;
            for _ in 0..args.adapt_steps {
                learner.step()?;
            }
            let adapt_s = t.elapsed().as_secs_f64();
            let mut tuned = learner.adapted().duplicate()?;
            inference.configure_inference(&mut tuned);
            let after = tuned.predict_images(&sample.left, &sample.right)?.0;
            // What the drift guard would see of the adaptation, without ground truth, next to what
            // the ground truth says of it: the guard's signal is only as good as their agreement.
            let matcher = labeller_for(&inference.online.matcher, base.config());
            let labels = ProxyLabels::from_images(&sample.left, &sample.right, &matcher)?;
            let label_map = DisparityMap::from_tensor(&labels.left)?;
            let stages = inference.online_config().stages;
            let unlabelled_mask = labels.left.isnan();
            let signals = |m: &Model, d: &DisparityMap| -> Result<serde_json::Value> {
                // The network's two views, once for both masks.
                let (pl, pr) = m.predict_stages(&l, &r, Views::Both, stages)?;
                let inconsistency = |mask| validation::disparity_inconsistency(&pl.disparity, &pr.disparity, mask);
                Ok(json!({
                    "proxy_distance": validation::probe_error(m, &l, &r, Some(&labels), stages)?,
                    "proxy_bad_1": validation::proxy_bad1(d, &label_map),
                    "lr_inconsistency": inconsistency(None),
                    "lr_inconsistency_unlabelled": inconsistency(Some(&unlabelled_mask.to_device(m.device()))),
                }))
            };
            // The ground truth where the guard can see (labelled pixels) and where it cannot.
            let labelled: Vec<bool> = label_map.data.iter().map(|v| v.is_finite()).collect();
            let unlabelled: Vec<bool> = labelled.iter().map(|l| !l).collect();
            let split = |d: &DisparityMap| {
                json!({"labelled": metrics::evaluate(d, gt, Some(&labelled)).bad_1,
                       "unlabelled": metrics::evaluate(d, gt, Some(&unlabelled)).bad_1})
            };
            let guard = json!({"before": signals(&base, &before)?, "after": signals(&tuned, &after)?,
                "ground_truth_before": metrics::evaluate_pair(&before, gt, sample.gt_right.as_ref()),
                "ground_truth_split": {"before": split(&before), "after": split(&after)}});
            (after, adapt_s, guard)
        } else {
            (before, 0.0, serde_json::Value::Null)
        };
        let e = metrics::evaluate_pair(&disparity, gt, sample.gt_right.as_ref());
        if let Some(dir) = &args.png {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            let stem = spec.name.replace('/', "_");
            let max = gt.data.iter().copied().filter(|v| v.is_finite()).fold(1f32, f32::max);
            report::disparity_png(&disparity, max, &dir.join(format!("{stem}_disparity.png")))?;
            report::disparity_png(gt, max, &dir.join(format!("{stem}_ground_truth.png")))?;
            report::error_png(&disparity, gt, &dir.join(format!("{stem}_error.png")))?;
        }
        println!("{}", row(&spec.name, &e));
        results.push((spec.name.clone(), e, adapt_s, sample.left.width, sample.left.height, guard));
    }
    let noc: Vec<_> = results.iter().map(|r| r.1.noc).collect();
    let all: Vec<_> = results.iter().map(|r| r.1.all).collect();
    let mean = Evaluation { noc: metrics::mean(&noc), all: metrics::mean(&all) };
    println!("{}", row("MEAN", &mean));
    if let Some(path) = &args.json {
        let out = json!({
            "weights": args.weights, "scale": args.scale, "bits": args.bits.name(),
            "adapt_steps": args.adapt_steps,
            "adapt_crop": args.adapt_crop,
            "guided": args.guided, "local_match": inference.local_match, "visibility_fill": inference.visibility_fill, "inference_stages": args.inference_stages,
            "pairs": results.iter().map(|(n, e, s, w, h, g)| json!({"name": n, "size": [w, h], "adapt_seconds": s, "metrics": e, "guard": g})).collect::<Vec<_>>(),
            "mean": mean,
        });
        std::fs::write(path, serde_json::to_string_pretty(&out)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
