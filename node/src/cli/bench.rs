//! `sssmnet bench`: inference, matcher (proxy labels) and online training-step time for a preset at
//! a given size, on random images or on a real pair (`--pair`: local matching's time depends a
//! little on the content). The figures: BENCHMARKS.md.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use serde_json::json;
use sssmnet::config::Optimizer;
use sssmnet::guidance::GuidanceConfig;
use sssmnet::image_io::{load_rgb, DisparityMap, RgbImage};
use sssmnet::matcher::{self, census, local, local::LocalMatchConfig};
use sssmnet::model::Views;
use sssmnet::modular::{blocks_of, freeze_blocks, frozen_blocks};
use sssmnet::profile::Laps;
use sssmnet::proxy::{labeller_for, ProxyLabels};
use sssmnet::visibility;
use sssmnet::{Model, OptimConfig, Trainer};
use tch::{Kind, Tensor};

use super::common;
use sssmnet_node::pipeline::settings::{stages_of, PipelineSettings, DEFAULT_PRESET};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[arg(long, default_value = DEFAULT_PRESET)]
    preset: String,
    /// A network configuration file (YAML) instead of a preset.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Time these weights' network instead of a fresh preset.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Time on this rectified pair (left and right image files) instead of random images: at its
    /// own size, or area-resized to `--width` x `--height` where they are given (as
    /// `scripts/dev/sgbm.py bench` resizes Motorcycle).
    #[arg(long, num_args = 2, value_names = ["LEFT", "RIGHT"])]
    pair: Option<Vec<PathBuf>>,
    /// Image width [default: 1242, or the pair's].
    #[arg(long)]
    width: Option<i64>,
    /// Image height [default: 375, or the pair's].
    #[arg(long)]
    height: Option<i64>,
    #[arg(long, default_value_t = 3)]
    warmup: usize,
    #[arg(long, default_value_t = 10)]
    runs: usize,
    /// Online training-step runs, at the node's default crop with its loss (0 skips them).
    #[arg(long, default_value_t = 3)]
    train_runs: usize,
    /// Runs of the semi-global matcher that labels admitted frames (0 skips them).
    #[arg(long, default_value_t = 3)]
    matcher_runs: usize,
    /// Coarse-to-fine stages run at inference (`model.inference_stages`; 0 = all; default the
    /// node's). The training step runs and trains the same stages, as the node's trainer does.
    #[arg(long, default_value_t = PipelineSettings::default().inference_stages)]
    inference_stages: i64,
    /// Runs of the local matching around the network's estimate (`model.local_match`; 0 skips them)
    #[arg(long, default_value_t = 5)]
    local_match_runs: usize,
    /// Runs of guided inference (`model.guided`; the network's part, the matcher's is above; 0
    /// skips them).
    #[arg(long, default_value_t = 3)]
    guided_runs: usize,
    #[arg(long, default_value = "auto")]
    device: String,
    #[arg(long)]
    threads: Option<usize>,
    /// Runs of the compressed-input decoding (image_transport `compressed`: JPEG and PNG of one
    /// image at the size; 0 skips them).
    #[arg(long, default_value_t = 5)]
    decode_runs: usize,
    /// Time the two-view pass that training runs (without autograd) instead of inference's
    /// left-view pass.
    #[arg(long)]
    both_views: bool,
    /// Time inference without the refinement (`model.refinement: false`).
    #[arg(long)]
    no_refinement: bool,
    /// Also time the inference pass module by module (median over `runs`), and the full training
    /// step part by part (median over `train_runs`).
    #[arg(long)]
    profile: bool,
    /// Training crop (`online_learning.crop_height` x `crop_width`); default the node's.
    #[arg(long, num_args = 2, value_names = ["HEIGHT", "WIDTH"])]
    crop: Option<Vec<usize>>,
    /// Whether the full step leaves the feature extractor as it is (`online_learning.freeze_features`;
    /// default the node's).
    #[arg(long, default_value_t = PipelineSettings::default().online.freeze_features, action = clap::ArgAction::Set)]
    freeze_features: bool,
}

/// Median wall and CPU milliseconds of each lap of `profiled` over `runs` calls, in pass order.
fn median_laps(runs: usize, mut profiled: impl FnMut() -> Result<Laps>) -> Result<serde_json::Value> {
    let mut laps: Vec<(String, Vec<f64>, Vec<f64>)> = Vec::new();
    for _ in 0..runs.max(1) {
        for (i, lap) in profiled()?.laps().iter().enumerate() {
            if laps.len() <= i {
                laps.push((lap.name.clone(), Vec::new(), Vec::new()));
            }
            laps[i].1.push(lap.wall.as_secs_f64() * 1e3);
            laps[i].2.push(lap.cpu.as_secs_f64() * 1e3);
        }
    }
    Ok(laps
        .into_iter()
        .map(|(name, mut wall, mut cpu)| {
            json!({"module": name, "median_ms": common::median(&mut wall), "median_cpu_ms": common::median(&mut cpu)})
        })
        .collect())
}

pub fn run(args: Args) -> Result<()> {
    common::set_threads(args.threads);
    let device = common::device(&args.device)?;
    let mut model = match &args.weights {
        Some(w) => common::load_model(Some(w), None, device)?,
        None => Model::new(&common::net_config(&args.preset, args.config.as_deref())?, device, 0)?,
    };
    model.set_inference_refinement(!args.no_refinement);
    model.set_inference_stages(stages_of(args.inference_stages));
    let opts = (Kind::Float, device);
    let (left, right) = match &args.pair {
        Some(p) => {
            let load = |path: &PathBuf| -> Result<Tensor> {
                let image = load_rgb(path)?;
                let (w, h) = (image.width, image.height);
                let size = (args.width.map_or(w, |v| v as usize), args.height.map_or(h, |v| v as usize));
                let image = if size == (w, h) { image } else { image.resize_area(size.0, size.1)? };
                Ok(image.to_tensor().to_device(device))
            };
            (load(&p[0])?, load(&p[1])?)
        }
        None => {
            let size = [1, 3, args.height.unwrap_or(375), args.width.unwrap_or(1242)];
            (Tensor::rand(size, opts), Tensor::rand(size, opts))
        }
    };
    anyhow::ensure!(
        left.size() == right.size(),
        "the pair's images differ in size: {:?} and {:?}",
        left.size(),
        right.size()
    );
    let (height, width) = (left.size()[2], left.size()[3]);
    let sync = || {
        if let tch::Device::Cuda(i) = device {
            tch::Cuda::synchronize(i as i64);
        }
    };
    let mut infer_ms = Vec::new();
    for i in 0..args.warmup + args.runs {
        let t = Instant::now();
        let d = if args.both_views {
            tch::no_grad(|| model.net.forward_stereo_refining(&left, &right, Views::Left))?.0.disparity
        } else {
            model.predict(&left, &right)?.disparity
        };
        let _ = d.double_value(&[0, 0, 0, 0]);
        sync();
        if i >= args.warmup {
            infer_ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    let infer_peak = common::peak_rss_mib();
    let profile =
        if args.profile { median_laps(args.runs, || Ok(model.profile(&left, &right)?))? } else { json!(null) };
    let model_has_refinement = model.config().refinement.channels > 0;
    let preset = model.config().preset.clone();
    // The node's online learner as its parameters default.
    let online = PipelineSettings::default().online_config();
    let labeller = labeller_for(&online.matcher, model.config());
    let (cpu_left, cpu_right) = (
        RgbImage::from_tensor(&left.to_device(tch::Device::Cpu))?,
        RgbImage::from_tensor(&right.to_device(tch::Device::Cpu))?,
    );
    let mut matcher_ms = Vec::new();
    for _ in 0..args.matcher_runs {
        let t = Instant::now();
        matcher::match_pair(&cpu_left, &cpu_right, &labeller)?;
        matcher_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let mut guided_ms = Vec::new();
    if args.guided_runs > 0 {
        let hints = ProxyLabels::from_images(&cpu_left, &cpu_right, &labeller)?;
        for _ in 0..args.guided_runs {
            let t = Instant::now();
            let d = model.predict_guided(&left, &right, &hints, &GuidanceConfig::default())?.disparity;
            let _ = d.double_value(&[0, 0, 0, 0]);
            sync();
            guided_ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    // Local matching around the network's estimate of these images (`model.local_match`).
    let local_cfg = LocalMatchConfig { threads: tch::get_num_threads().max(1) as usize, ..Default::default() };
    let estimate = DisparityMap::from_tensor(&model.predict(&left, &right)?.disparity.to_device(tch::Device::Cpu))?;
    let (mut local_ms, mut local_replaced) = (Vec::new(), 0.0);
    for _ in 0..args.local_match_runs {
        let mut d = estimate.clone();
        let t = Instant::now();
        local_replaced = local::refine(&cpu_left, &cpu_right, &mut d, &local_cfg)?.replaced;
        local_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    // The visibility fill of that estimate (`model.visibility_fill`): its census costs and the
    // fill, on census strings computed beforehand, as `predict_images` shares local matching's.
    let (mut fill_ms, mut fill_filled) = (Vec::new(), 0);
    let census = census::Pair::of(&cpu_left, &cpu_right, local_cfg.threads)?;
    for _ in 0..args.local_match_runs {
        let mut d = estimate.clone();
        let t = Instant::now();
        let cost = census.cost_at(&d.data, visibility::COST_WINDOW_HALF)?;
        fill_filled = visibility::fill_conflicts(&mut d, &cost)?.iter().filter(|f| **f).count();
        fill_ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    // What the node does with a pair, as its parameters default: images in, the network, local
    // matching, the disparity map out. The figure to compare with SGBM's.
    let mut node_model = model.duplicate()?;
    let node_settings = PipelineSettings {
        inference_stages: args.inference_stages,
        refinement: !args.no_refinement,
        ..Default::default()
    };
    node_settings.configure_inference(&mut node_model);
    let mut end_to_end_ms = Vec::new();
    for i in 0..args.warmup.min(1) + args.runs {
        let t = Instant::now();
        node_model.predict_images(&cpu_left, &cpu_right)?;
        if i >= args.warmup.min(1) {
            end_to_end_ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    let end_to_end_median = common::median(&mut end_to_end_ms);
    let decode = decode_times(&cpu_left, args.decode_runs)?;
    // One online step as the node's trainer takes it: its crop, its loss, labels of the crop.
    let crop = args.crop.as_deref().map_or(online.max_crop, |c| (c[0], c[1]));
    let (ch, cw) = (crop.0.min(height as usize) as i64, crop.1.min(width as usize) as i64);
    let (crop_left, crop_right) = (left.narrow(2, 0, ch).narrow(3, 0, cw), right.narrow(2, 0, ch).narrow(3, 0, cw));
    let labels = ProxyLabels::compute(&crop_left, &crop_right, &labeller, online.shaping())?;
    let (mut train_ms, mut modular_ms) = (Vec::new(), Vec::new());
    let mut train_profile = json!(null);
    if args.train_runs > 0 {
        let optim =
            OptimConfig { optimizer: Optimizer::Adam, learning_rate: online.learning_rate, ..Default::default() };
        let mut trainer = Trainer::new(model, online.loss.clone(), optim)?;
        trainer.stages = stages_of(args.inference_stages);
        let blocks = blocks_of(&trainer.model);
        // The node's full step leaves the blocks it freezes (a modular step freezes all but its own).
        let node_frozen = frozen_blocks(args.freeze_features);
        // The full step, then each block's modular step (`online_learning.mode: modular`).
        for block in std::iter::once(None).chain(blocks.iter().map(Some)) {
            let mut ms = Vec::new();
            for i in 0..args.train_runs + 1 {
                let t = Instant::now();
                let _frozen = freeze_blocks(&trainer.model, if block.is_none() { node_frozen } else { &[] });
                match block {
                    Some(b) => trainer.train_block_step(&crop_left, &crop_right, Some(&labels), None, b)?,
                    None => trainer.train_step(&crop_left, &crop_right, Some(&labels), None)?,
                };
                sync();
                if i >= 1 {
                    ms.push(t.elapsed().as_secs_f64() * 1e3);
                }
            }
            match block {
                Some(b) => modular_ms.push((b.name, common::median(&mut ms))),
                None => train_ms = ms,
            }
        }
        if args.profile {
            let _frozen = freeze_blocks(&trainer.model, node_frozen);
            train_profile =
                median_laps(args.train_runs, || Ok(trainer.profile_step(&crop_left, &crop_right, Some(&labels))?))?;
        }
    }
    let modular: serde_json::Map<String, serde_json::Value> =
        modular_ms.iter().map(|(n, ms)| (n.to_string(), json!(ms))).collect();
    let infer_median = common::median(&mut infer_ms);
    let out = json!({
        "preset": preset,
        "device": format!("{device:?}"),
        "threads": tch::get_num_threads(),
        "size": [width, height],
        "images": args.pair.as_ref().map_or("random".to_string(), |p| format!("{} {}", p[0].display(), p[1].display())),
        "end_to_end": {"median_ms": end_to_end_median, "fps": 1e3 / end_to_end_median, "runs": end_to_end_ms.len(),
                       "local_match": node_settings.local_match, "visibility_fill": node_settings.visibility_fill,
                       "guided": node_settings.guided,
                       "note": "the node's inference as its parameters default: image pair in, network, local matching, disparity map out"},
        "inference": {"both_views": args.both_views, "refinement": !args.no_refinement && model_has_refinement, "stages": args.inference_stages, "median_ms": infer_median, "fps": 1e3 / infer_median, "runs": args.runs, "peak_rss_mib": infer_peak},
        "inference_profile": profile,
        "matcher": {"median_ms": common::median(&mut matcher_ms), "runs": matcher_ms.len(), "levels": labeller.levels,
                    "paths": labeller.paths, "threads": labeller.threads},
        "train_step": {"median_ms": common::median(&mut train_ms), "runs": train_ms.len(), "crop": [cw, ch],
                       "note": "the online learner's step: both views, its loss with proxy labels, Adam",
                       "freeze_features": args.freeze_features,
                       "modular_median_ms": modular, "profile": train_profile},
        "local_match": {"median_ms": common::median(&mut local_ms), "runs": local_ms.len(), "replaced": local_replaced,
                        "radius": local_cfg.radius, "window": local_cfg.window, "threads": local_cfg.threads,
                        "note": "model.local_match (on in the node by default): its time comes on top of inference's (end_to_end has both)"},
        "visibility_fill": {"median_ms": common::median(&mut fill_ms), "runs": fill_ms.len(), "filled": fill_filled,
                            "note": "model.visibility_fill: the census costs of the estimate and the fill, after local matching when both are on, on its census strings (end_to_end has it when it is on by default)"},
        "guided_network": {"median_ms": common::median(&mut guided_ms), "runs": guided_ms.len(),
                           "note": "guided inference without the matcher's time (add matcher.median_ms)"},
        "decode": decode,
        "peak_rss_mib": common::peak_rss_mib(),
    });
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}

/// Decoding one `CompressedImage` per input image as the node does with `image_transport:
/// compressed`, for JPEG (quality 90) and PNG of `image`. Random pixels: JPEG's worst case; PNG
/// stores them uncompressed, so natural images decode slower than this PNG figure.
fn decode_times(image: &RgbImage, runs: usize) -> Result<serde_json::Value> {
    use sssmnet_msgs::compressed::{compress, decompress, Codec};
    use sssmnet_msgs::sensor_msgs::Image;
    use sssmnet_msgs::std_msgs::Header;
    let bytes = image.to_bytes();
    let raw = Image::from_rgb8(Header::default(), image.width as u32, image.height as u32, &bytes)?;
    let mut out = serde_json::Map::new();
    for (name, codec) in [("jpeg", Codec::Jpeg), ("png", Codec::Png)] {
        let msg = compress(&raw, codec, 90)?;
        let mut ms = Vec::new();
        for _ in 0..runs {
            let t = Instant::now();
            decompress(&msg)?;
            ms.push(t.elapsed().as_secs_f64() * 1e3);
        }
        out.insert(
            name.into(),
            json!({"median_ms": common::median(&mut ms), "runs": runs, "bytes": msg.data.len(), "format": msg.format}),
        );
    }
    out.insert("note".into(), json!("one image (the node decodes two per frame), random pixels (JPEG's worst case; PNG stores them uncompressed), one thread"));
    Ok(serde_json::Value::Object(out))
}
