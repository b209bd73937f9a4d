//! `sssmnet replay`: the node's pipeline run over a rosbag2 bag. Frames come from the bag instead
//! of DDS and time is the bag's; everything else (synchronization, decoding, inference, online
//! learning, output messages) is the same code the live node runs.
//!
//! Every synchronized input pair produces exactly one output message with the input's stamp;
//! nothing is dropped for speed. The output bag holds all input messages plus the outputs.

mod progress;
pub mod report;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use serde_json::json;
use sssmnet::image_io::DisparityMap;
use sssmnet::metrics;
use sssmnet::online::{OnlineLearner, StepOutcome};
use sssmnet::Model;
use sssmnet_msgs::bag::{BagReader, BagWriter, QosProfile, TopicId, WriterOptions};
use sssmnet_msgs::image::to_mono_f32;
use sssmnet_msgs::sensor_msgs::{CameraInfo, Image};
use sssmnet_msgs::stereo_msgs::DisparityImage;
use sssmnet_msgs::RosMessage;

use crate::drops::{DropCounters, DropReason};
use crate::pipeline::frame::{infer, prepare, PreparedFrame};
use crate::pipeline::settings::PipelineSettings;
use crate::sync::{StereoSynchronizer, SyncPolicy, SyncedPair};
use report::FrameRecord;

/// Topic names of one replay.
#[derive(Debug, Clone)]
pub struct Topics {
    pub left_image: String,
    pub right_image: String,
    pub left_info: String,
    pub right_info: String,
    pub disparity: String,
    pub depth: String,
    pub confidence: String,
    pub ground_truth: String,
    pub ground_truth_right: String,
}

impl Topics {
    /// The default names under a namespace, e.g. `/stereo`.
    pub fn under(ns: &str) -> Self {
        let ns = ns.trim_end_matches('/');
        let t = |s: &str| format!("{ns}/{s}");
        Self {
            left_image: t("left/image_rect"),
            right_image: t("right/image_rect"),
            left_info: t("left/camera_info"),
            right_info: t("right/camera_info"),
            disparity: t("disparity"),
            depth: t("depth"),
            confidence: t("confidence"),
            ground_truth: t("disparity_gt"),
            ground_truth_right: t("right/disparity_gt"),
        }
    }
}

#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub bag: PathBuf,
    pub out: PathBuf,
    pub topics: Topics,
    pub settings: PipelineSettings,
    pub sync: SyncPolicy,
    pub queue_size: usize,
    /// N > 0: before predicting each frame, N training steps on the buffer holding it (the paper's
    /// self-improving protocol, deterministic). 0: one step per frame, weights swapped every
    /// `steps_per_swap` steps, as the node does.
    pub adapt_steps: usize,
    pub allow_truncated: bool,
    pub report_dir: Option<PathBuf>,
    pub summary: Option<PathBuf>,
    /// How many frames get disparity and error PNGs in the report.
    pub report_images: usize,
}

/// What a replay did.
#[derive(Debug)]
pub struct ReplayOutcome {
    pub frames_in: u64,
    pub frames_out: u64,
    pub frames: Vec<FrameRecord>,
    pub drops: Vec<(DropReason, u64)>,
    /// Set when the bag ended early (truncated or corrupt).
    pub damage: Option<String>,
}

fn stamp_of(msg: &DisparityImage) -> i64 {
    msg.header.stamp.as_nanos()
}

/// The DisparityImage convention stores d' = d - (cx_l - cx_r); the metrics need raw d.
fn ground_truth_map(msg: &DisparityImage, cx_offset: f64) -> Result<DisparityMap> {
    let mono = to_mono_f32(&msg.image)?;
    let data =
        mono.data.iter().map(|&v| if v.is_finite() && v > 0.0 { v + cx_offset as f32 } else { f32::NAN }).collect();
    Ok(DisparityMap { width: mono.width as usize, height: mono.height as usize, data })
}

/// First pass: the ground truth topics, kept as messages until the geometry of their frame is known.
fn read_ground_truth(
    reader: &BagReader,
    topics: &Topics,
) -> (HashMap<i64, DisparityImage>, HashMap<i64, DisparityImage>) {
    let (mut left, mut right) = (HashMap::new(), HashMap::new());
    for msg in reader.messages_on([&topics.ground_truth, &topics.ground_truth_right]).flatten() {
        if let Ok(d) = DisparityImage::decode(&msg.data) {
            let target = if msg.topic == topics.ground_truth { &mut left } else { &mut right };
            target.insert(stamp_of(&d), d);
        }
    }
    (left, right)
}

struct Outputs {
    disparity: TopicId,
    depth: Option<TopicId>,
    confidence: Option<TopicId>,
}

pub fn run(opts: &ReplayOptions, model: Model) -> Result<ReplayOutcome> {
    let reader = BagReader::open(&opts.bag).with_context(|| format!("opening {}", opts.bag.display()))?;
    for t in [&opts.topics.left_image, &opts.topics.right_image] {
        anyhow::ensure!(reader.topic(t).is_some(), "bag {} has no topic {t}", opts.bag.display());
    }
    let (gt_left_msgs, gt_right_msgs) = read_ground_truth(&reader, &opts.topics);
    let mut writer = BagWriter::create(&opts.out, WriterOptions::default())
        .with_context(|| format!("creating {}", opts.out.display()))?;
    let mut input_ids = HashMap::new();
    for t in reader.topics() {
        let qos = t.qos.first().copied().unwrap_or_default();
        let id = writer.add_topic(&t.name, &t.schema_name, &t.schema_text, &qos, t.type_hash.as_deref())?;
        input_ids.insert(t.name.clone(), id);
    }
    let out_qos = QosProfile::reliable(1);
    let mut add =
        |name: &str, ty: &str, def: String, hash: Option<&str>| writer.add_topic(name, ty, &def, &out_qos, hash);
    let outputs = Outputs {
        disparity: add(
            &opts.topics.disparity,
            DisparityImage::TYPE_NAME,
            DisparityImage::definition(),
            DisparityImage::TYPE_HASH,
        )?,
        depth: if opts.settings.output.publish_depth {
            Some(add(&opts.topics.depth, Image::TYPE_NAME, Image::definition(), Image::TYPE_HASH)?)
        } else {
            None
        },
        confidence: if opts.settings.output.publish_confidence {
            Some(add(&opts.topics.confidence, Image::TYPE_NAME, Image::definition(), Image::TYPE_HASH)?)
        } else {
            None
        },
    };

    let mut inference = model;
    let mut learner = if opts.settings.online_enabled {
        let mut cfg = opts.settings.online.clone();
        // The protocol trains on the frame itself: it must be in the buffer whatever its loss.
        if opts.adapt_steps > 0 {
            cfg.novelty_gate = false;
        }
        Some(OnlineLearner::new(&inference, cfg)?)
    } else {
        None
    };

    let mut sync: StereoSynchronizer<(Image, u64), CameraInfo> = StereoSynchronizer::new(opts.sync, opts.queue_size);
    let mut progress = progress::Progress::new(reader.topic(&opts.topics.left_image).and_then(|t| t.message_count));
    let mut frames: Vec<FrameRecord> = Vec::new();
    let mut frames_in = 0u64;
    let mut damage = None;
    let mut saved_images = 0usize;
    if let Some(dir) = &opts.report_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }

    let mut process = |pair: SyncedPair<(Image, u64), CameraInfo>,
                       writer: &mut BagWriter,
                       frames: &mut Vec<FrameRecord>,
                       sync_drops: &mut DropCounters|
     -> Result<()> {
        let log_time = pair.left.1.max(pair.right.1);
        let plain = SyncedPair {
            left: pair.left.0,
            right: pair.right.0,
            left_info: pair.left_info,
            right_info: pair.right_info,
            stamp_ns: pair.stamp_ns,
            skew_ns: pair.skew_ns,
        };
        let frame = match prepare(&plain) {
            Ok(f) => f,
            Err(e) => {
                eprintln!("replay: frame at {} ns dropped: {e}", plain.stamp_ns);
                // Both images of the pair are lost: count each, as the synchronizer counts its drops.
                sync_drops.add(e.drop_reason(), 2);
                return Ok(());
            }
        };
        let t_train = Instant::now();
        let (steps, loss) = match learner.as_mut() {
            Some(l) => learn(l, &mut inference, &frame, opts.adapt_steps)?,
            None => (0, f64::NAN),
        };
        let train_ms = t_train.elapsed().as_secs_f64() * 1e3;
        let t_infer = Instant::now();
        let result = infer(&inference, &frame, &opts.settings.output)?;
        let infer_ms = t_infer.elapsed().as_secs_f64() * 1e3;
        let stamp = frame.stamp_ns.max(0) as u64;
        writer.write(outputs.disparity, log_time, stamp, &result.messages.disparity.encode())?;
        if let (Some(id), Some(m)) = (outputs.depth, &result.messages.depth) {
            writer.write(id, log_time, stamp, &m.encode())?;
        }
        if let (Some(id), Some(m)) = (outputs.confidence, &result.messages.confidence) {
            writer.write(id, log_time, stamp, &m.encode())?;
        }
        let cx = frame.geometry.cx_offset();
        let gt = gt_left_msgs.get(&frame.stamp_ns).map(|m| ground_truth_map(m, cx)).transpose()?;
        let gt_right = gt_right_msgs.get(&frame.stamp_ns).map(|m| ground_truth_map(m, cx)).transpose()?;
        let evaluation = gt.as_ref().map(|g| metrics::evaluate_pair(&result.raw, g, gt_right.as_ref()));
        if let (Some(dir), Some(g)) = (&opts.report_dir, &gt) {
            if saved_images < opts.report_images {
                saved_images += 1;
                let max = g.data.iter().copied().filter(|v| v.is_finite()).fold(1f32, f32::max);
                let idx = frames.len();
                report::disparity_png(&result.raw, max, &dir.join(format!("frame{idx:04}_disparity.png")))?;
                report::disparity_png(g, max, &dir.join(format!("frame{idx:04}_ground_truth.png")))?;
                report::error_png(&result.raw, g, &dir.join(format!("frame{idx:04}_error.png")))?;
            }
        }
        let record = FrameRecord {
            index: frames.len(),
            stamp_ns: frame.stamp_ns,
            width: frame.left.width,
            height: frame.left.height,
            train_steps: steps,
            loss,
            infer_ms,
            train_ms,
            metrics: evaluation,
        };
        if let Some(e) = &evaluation {
            eprintln!(
                "frame {:4} stamp {} {}x{}: bad-0.5 {:6.2} bad-1 {:6.2} bad-2 {:6.2} bad-3 {:6.2} EPE {:6.3} D1 {:6.2} (non-occluded){}",
                record.index,
                record.stamp_ns,
                record.width,
                record.height,
                e.noc.bad_0_5,
                e.noc.bad_1,
                e.noc.bad_2,
                e.noc.bad_3,
                e.noc.epe,
                e.noc.d1,
                if steps > 0 { format!(", after {steps} steps, loss {loss:.4}") } else { String::new() }
            );
        }
        frames.push(record);
        Ok(())
    };

    let mut extra_drops = DropCounters::default();
    // A read error that is not damage (e.g. an unsupported chunk compression): the rest of the bag
    // is intact but unreadable, which `--allow-truncated` must not accept.
    let mut unreadable = None;
    for item in reader.messages() {
        let msg = match item {
            Ok(m) => m,
            Err(e) if e.is_damage() => {
                damage = Some(e.to_string());
                break;
            }
            Err(e) => {
                unreadable = Some(e);
                break;
            }
        };
        if let Some(id) = input_ids.get(&msg.topic) {
            writer.write(*id, msg.log_time, msg.publish_time, &msg.data)?;
        }
        let t = &opts.topics;
        let pairs = if msg.topic == t.left_image || msg.topic == t.right_image {
            let left = msg.topic == t.left_image;
            if left {
                frames_in += 1;
            }
            match Image::decode(&msg.data) {
                Ok(img) if left => sync.push_left_image((img, msg.log_time)),
                Ok(img) => sync.push_right_image((img, msg.log_time)),
                Err(e) => {
                    eprintln!("replay: undecodable image on {} at {} ns: {e}", msg.topic, msg.log_time);
                    sync.record_drop(DropReason::Decode, 1);
                    Vec::new()
                }
            }
        } else if msg.topic == t.left_info || msg.topic == t.right_info {
            match CameraInfo::decode(&msg.data) {
                Ok(info) if msg.topic == t.left_info => sync.push_left_info(info),
                Ok(info) => sync.push_right_info(info),
                Err(e) => {
                    eprintln!("replay: undecodable camera_info on {}: {e}", msg.topic);
                    Vec::new()
                }
            }
        } else {
            Vec::new()
        };
        for pair in pairs {
            process(pair, &mut writer, &mut frames, &mut extra_drops)?;
            let note =
                frames.last().and_then(|f| f.metrics).map(|e| format!("bad-1 {:.2}%", e.noc.bad_1)).unwrap_or_default();
            progress.update(frames.len() as u64, &note);
        }
    }
    sync.flush();
    progress.finish();
    for (r, n) in extra_drops.iter() {
        sync.record_drop(r, n);
    }
    writer.finish().context("finishing the output bag")?;
    if let Some(e) = unreadable {
        return Err(anyhow::Error::new(e).context(format!(
            "reading the bag (the {} frames before the error were processed and written)",
            frames.len()
        )));
    }
    let drops: Vec<(DropReason, u64)> = sync.drops().iter().filter(|(_, n)| *n > 0).collect();
    let outcome = ReplayOutcome { frames_in, frames_out: frames.len() as u64, frames, drops, damage };
    write_reports(opts, &outcome)?;
    Ok(outcome)
}

/// Training for one frame: offer it to the buffer, then the protocol's steps.
fn learn(
    learner: &mut OnlineLearner,
    inference: &mut Model,
    frame: &PreparedFrame,
    adapt_steps: usize,
) -> Result<(u64, f64)> {
    let (l, r) = (frame.left.to_tensor(), frame.right.to_tensor());
    learner.observe(&l, &r, frame.stamp_ns)?;
    let n = adapt_steps.max(1);
    let (mut sum, mut count, mut swap) = (0.0, 0u64, false);
    for _ in 0..n {
        match learner.step()? {
            StepOutcome::Trained { loss, swap_due } => {
                sum += loss;
                count += 1;
                swap |= swap_due;
            }
            StepOutcome::RolledBack { .. } => swap = true,
            StepOutcome::Idle => break,
        }
    }
    if adapt_steps > 0 || swap {
        inference.copy_weights_from(learner.model())?;
    }
    Ok((count, if count > 0 { sum / count as f64 } else { f64::NAN }))
}

fn write_reports(opts: &ReplayOptions, o: &ReplayOutcome) -> Result<()> {
    let mean = report::mean(&o.frames);
    let n = o.frames.len().max(1) as f64;
    let summary = json!({
        "bag": opts.bag, "out": opts.out,
        "frames_in": o.frames_in, "frames_out": o.frames_out,
        "pairs_dropped": o.drops.iter().map(|(r, n)| (r.as_str().to_string(), *n)).collect::<HashMap<_, _>>(),
        "damage": o.damage,
        "adapt_steps": opts.adapt_steps,
        "online_learning": opts.settings.online_enabled,
        "mean": mean,
        "mean_infer_ms": o.frames.iter().map(|f| f.infer_ms).sum::<f64>() / n,
        "mean_train_ms": o.frames.iter().map(|f| f.train_ms).sum::<f64>() / n,
        "mean_frame_ms": o.frames.iter().map(|f| f.infer_ms + f.train_ms).sum::<f64>() / n,
    });
    if let Some(path) = &opts.summary {
        write_json(path, &summary)?;
    }
    if let Some(dir) = &opts.report_dir {
        report::write_csv(&dir.join("frames.csv"), &o.frames)?;
        write_json(&dir.join("frames.json"), &json!({"summary": summary, "frames": o.frames}))?;
        let bad1: Vec<f64> = o.frames.iter().map(|f| f.metrics.map_or(f64::NAN, |e| e.noc.bad_1)).collect();
        let loss: Vec<f64> = o.frames.iter().map(|f| f.loss).collect();
        report::plot_png(&[("bad-1 (red)", bad1), ("loss (blue)", loss)], &dir.join("error_and_loss_vs_frame.png"))?;
    }
    Ok(())
}

fn write_json(path: &Path, value: &serde_json::Value) -> Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(value)?).with_context(|| format!("writing {}", path.display()))
}
