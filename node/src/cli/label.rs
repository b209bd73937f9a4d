//! `sssmnet label`: the semi-global matcher's proxy labels on pairs with ground truth: their density
//! over non-occluded pixels, their accuracy where they exist, and the matcher's time. Ground truth
//! only scores the labels here; training never sees it. The pairs are matched at 8 bits a channel,
//! as the node receives them, unless `--float`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use serde_json::json;
use sssmnet::matcher::SgmConfig;
use sssmnet::{dataset, metrics};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// A scene folder, a folder of scenes, or a manifest; only pairs with ground truth are scored.
    #[arg(long, required = true)]
    data: Vec<PathBuf>,
    /// Resize factor before matching (0.6667: the paper's third size of the Middlebury scenes).
    #[arg(long, default_value_t = 1.0)]
    scale: f64,
    /// Matcher settings as YAML, e.g. `{p2: 150, uniqueness: 0.15}` (fields of `SgmConfig`).
    #[arg(long, default_value = "{}")]
    matcher: String,
    /// Fill the labels' rows between labels within this many pixels of each other, as the online
    /// learner does (`sssmnet::proxy::label_pair`; default: the learning core's `label_fill`, which
    /// the node's stream keeps; 0: the matcher's labels alone).
    #[arg(long)]
    fill: Option<f64>,
    /// Fill flat image segments whose labels agree, for at least this share of them, on one
    /// surface (default: the learning core's `label_segments`, off; the node's stream sets its
    /// own, `online_learning.label_segments`; 0: no segment fill).
    #[arg(long)]
    segments: Option<f64>,
    /// Drop the labels whose match lies within this many pixels of the other view's edge
    /// (default: the learning core's `label_edge_margin`, none; the node's stream sets its own,
    /// `online_learning.label_edge_margin`; 0: none).
    #[arg(long)]
    edge_margin: Option<f64>,
    #[command(flatten)]
    bits: super::common::Bits,
    /// Write per-pair and mean figures as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let cfg = sgm_config(&args.matcher)?;
    let core = sssmnet::online::OnlineConfig::default();
    let shaping = sssmnet::online::OnlineConfig {
        label_fill: args.fill.unwrap_or(core.label_fill),
        label_segments: args.segments.unwrap_or(core.label_segments),
        label_edge_margin: args.edge_margin.unwrap_or(core.label_edge_margin),
        ..core
    }
    .shaping();
    let mut pairs = Vec::new();
    for d in &args.data {
        pairs.extend(dataset::with_ground_truth(dataset::discover(d)?));
    }
    anyhow::ensure!(!pairs.is_empty(), "no pair with ground truth in {:?}", args.data);
    println!("{:<28} {:>8} {:>7} {:>7} {:>7} {:>8}", "pair (non-occluded)", "density", "bad.5", "bad1", "EPE", "ms");
    let mut rows = Vec::new();
    for spec in &pairs {
        let sample = spec.load(args.scale).with_context(|| format!("loading {}", spec.name))?;
        let sample = args.bits.apply(sample);
        let gt = sample.gt_left.as_ref().context("ground truth vanished")?;
        let t = Instant::now();
        let proxy = sssmnet::proxy::label_pair(&sample.left, &sample.right, &cfg, shaping)?;
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let mask = sample.gt_right.as_ref().map(|r| metrics::non_occluded(gt, r));
        let q = metrics::label_quality(&proxy.left, gt, mask.as_deref());
        println!(
            "{:<28} {:>7.2}% {:>7.2} {:>7.2} {:>7.3} {:>8.1}",
            spec.name, q.density, q.bad_0_5, q.bad_1, q.epe, ms
        );
        rows.push((spec.name.clone(), q, ms));
    }
    let n = rows.len() as f64;
    let mean = |f: fn(&metrics::LabelQuality) -> f64| rows.iter().map(|r| f(&r.1)).sum::<f64>() / n;
    let (density, bad_0_5, bad_1) = (mean(|q| q.density), mean(|q| q.bad_0_5), mean(|q| q.bad_1));
    let ms = rows.iter().map(|r| r.2).sum::<f64>() / n;
    println!("{:<28} {:>7.2}% {:>7.2} {:>7.2} {:>7} {:>8.1}", "MEAN", density, bad_0_5, bad_1, "", ms);
    if let Some(path) = &args.json {
        let out = json!({
            "matcher": cfg, "fill": shaping.rows, "segments": shaping.segments, "edge_margin": shaping.edge_margin, "scale": args.scale,
            "bits": args.bits.name(),
            "pairs": rows.iter().map(|(name, q, ms)| json!({"name": name, "labels": q, "ms": ms})).collect::<Vec<_>>(),
            "mean": {"density": density, "bad_0_5": bad_0_5, "bad_1": bad_1, "ms": ms},
        });
        std::fs::write(path, serde_json::to_string_pretty(&out)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// The default matcher with the fields given in YAML replaced.
pub fn sgm_config(overrides: &str) -> Result<SgmConfig> {
    let mut value = serde_yaml::to_value(SgmConfig::default())?;
    let given: serde_yaml::Value = serde_yaml::from_str(overrides).context("--matcher is not YAML")?;
    if let (Some(base), Some(over)) = (value.as_mapping_mut(), given.as_mapping()) {
        for (k, v) in over {
            anyhow::ensure!(base.contains_key(k), "--matcher: unknown field {k:?}");
            base.insert(k.clone(), v.clone());
        }
    }
    let cfg: SgmConfig = serde_yaml::from_value(value).context("--matcher")?;
    cfg.validate()?;
    Ok(cfg)
}
