//! What the replay does with each synchronized pair: online learning (the node's, or the paper's
//! per-frame protocol), inference, the output messages, and accuracy against the bag's ground truth.

use std::time::Instant;

use anyhow::Result;
use sssmnet::image_io::DisparityMap;
use sssmnet::metrics;
use sssmnet::online::{AdaptMode, OnlineLearner, StepOutcome};
use sssmnet::Model;
use sssmnet_msgs::bag::BagReader;

use super::ground_truth::GroundTruth;
use super::output::OutputBag;
use super::report::{self, FrameRecord};
use super::virtual_trainer::VirtualTrainer;
use super::ReplayOptions;
use crate::drops::DropReason;
use crate::pipeline::frame::{infer, prepare, PreparedFrame};
use crate::pipeline::processor::FramePair;

pub(super) struct FrameRunner<'a> {
    opts: &'a ReplayOptions,
    inference: Model,
    learner: Option<OnlineLearner>,
    /// `--trainer-ms`: the node's trainer in virtual time, in place of `learner`.
    virtual_trainer: Option<VirtualTrainer>,
    ground_truth: GroundTruth,
    pub records: Vec<FrameRecord>,
    saved_images: usize,
}

impl<'a> FrameRunner<'a> {
    pub fn new(opts: &'a ReplayOptions, model: Model, reader: &BagReader) -> Result<Self> {
        let virtual_trainer = match opts.trainer_costs {
            Some(costs) if opts.settings.online_enabled => Some(VirtualTrainer::new(costs, &opts.settings, &model)?),
            _ => None,
        };
        let learner = if opts.settings.online_enabled && virtual_trainer.is_none() {
            let mut cfg = opts.settings.online_config();
            // The protocol trains the whole network on the frame itself: it must be in the buffer
            // whatever its loss.
            if opts.adapt_steps > 0 {
                cfg.novelty_gate = false;
                cfg.mode = AdaptMode::Full;
            }
            Some(OnlineLearner::new(&model, cfg)?)
        } else {
            None
        };
        let ground_truth = GroundTruth::read(reader, &opts.topics);
        Ok(Self {
            opts,
            inference: model,
            learner,
            virtual_trainer,
            ground_truth,
            records: Vec::new(),
            saved_images: 0,
        })
    }

    /// One pair: its outputs written to `out` and its record kept. A pair that cannot be converted
    /// is logged and its drop reason returned (both of its images are lost).
    pub fn process(&mut self, fp: FramePair, out: &mut OutputBag) -> Result<Option<DropReason>> {
        let mut frame = match prepare(&fp.pair, self.opts.settings.min_disparity) {
            Ok(f) => f,
            Err(e) => {
                eprintln!("replay: frame at {} ns dropped: {e}", fp.pair.stamp_ns);
                return Ok(Some(e.drop_reason()));
            }
        };
        let t_train = Instant::now();
        let (steps, loss) = match (self.learner.as_mut(), self.virtual_trainer.as_mut()) {
            (Some(l), _) => learn(l, &mut self.inference, &frame, self.opts.adapt_steps)?,
            (None, Some(vt)) => {
                vt.describe(&mut frame);
                let steps = vt.until(frame.stamp_ns, frame.scene.as_ref(), &mut self.inference)?;
                (steps, vt.learner().counters.last_loss)
            }
            (None, None) => (0, f64::NAN),
        };
        let train_ms = t_train.elapsed().as_secs_f64() * 1e3;
        let t_infer = Instant::now();
        let result = infer(&self.inference, &frame, &self.opts.settings.output)?;
        let infer_ms = t_infer.elapsed().as_secs_f64() * 1e3;
        out.write_frame(fp.log_time_ns, frame.stamp_ns.max(0) as u64, &result.messages)?;
        if let Some(vt) = self.virtual_trainer.as_mut() {
            vt.hand(&frame);
        }
        let (gt, gt_right) = self.ground_truth.maps(frame.stamp_ns, frame.geometry.cx_offset())?;
        if let Some(g) = &gt {
            self.save_pngs(&result.raw, g)?;
        }
        let record = FrameRecord {
            index: self.records.len(),
            stamp_ns: frame.stamp_ns,
            width: frame.left.width,
            height: frame.left.height,
            train_steps: steps,
            loss,
            infer_ms,
            train_ms,
            metrics: gt.as_ref().map(|g| metrics::evaluate_pair(&result.raw, g, gt_right.as_ref())),
            wall_s: None,
        };
        if let Some(line) = report::frame_line(&record) {
            eprintln!("{line}");
        }
        self.records.push(record);
        Ok(None)
    }

    /// What the virtual trainer did (`--trainer-ms`).
    pub fn trainer_summary(&self) -> Option<serde_json::Value> {
        self.virtual_trainer.as_ref().map(VirtualTrainer::summary)
    }

    /// The latest frame's bad-1, for the progress line.
    pub fn note(&self) -> String {
        self.records.last().and_then(|f| f.metrics).map(|e| format!("bad-1 {:.2}%", e.noc.bad_1)).unwrap_or_default()
    }

    fn save_pngs(&mut self, raw: &DisparityMap, gt: &DisparityMap) -> Result<()> {
        let Some(dir) = &self.opts.report_dir else { return Ok(()) };
        if self.saved_images >= self.opts.report_images {
            return Ok(());
        }
        self.saved_images += 1;
        let max = gt.data.iter().copied().filter(|v| v.is_finite()).fold(1f32, f32::max);
        let idx = self.records.len();
        report::disparity_png(raw, max, &dir.join(format!("frame{idx:04}_disparity.png")))?;
        report::disparity_png(gt, max, &dir.join(format!("frame{idx:04}_ground_truth.png")))?;
        report::error_png(raw, gt, &dir.join(format!("frame{idx:04}_error.png")))
    }
}

/// Training for one frame: offer it to the buffer, then the protocol's steps.
fn learn(
    learner: &mut OnlineLearner,
    inference: &mut Model,
    frame: &PreparedFrame,
    adapt_steps: usize,
) -> Result<(u64, f64)> {
    let (l, r) = (frame.left.to_tensor(), frame.right.to_tensor());
    // A frame with non-finite input pixels (replaced for inference) is not trained on, as in the
    // node.
    if frame.non_finite_pixels == 0 {
        learner.observe(&l, &r, frame.stamp_ns)?;
        if learner.take_scene_change() {
            // Another scene: its weights infer this frame, as the node's trainer hands them over.
            inference.copy_weights_from(learner.published())?;
        }
    }
    let n = adapt_steps.max(1);
    let (mut sum, mut count, mut swap) = (0.0, 0u64, false);
    for _ in 0..n {
        match learner.step()? {
            StepOutcome::Trained { loss, swap_due } => {
                sum += loss;
                count += 1;
                swap |= swap_due;
            }
            // Inference gets the restored weights back.
            StepOutcome::RolledBack { .. } | StepOutcome::Discarded { .. } => swap = true,
            StepOutcome::Idle => break,
        }
    }
    if adapt_steps > 0 || swap {
        inference.copy_weights_from(learner.adapted())?;
    }
    Ok((count, if count > 0 { sum / count as f64 } else { f64::NAN }))
}
