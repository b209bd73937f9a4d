//! `replay --trainer-ms STEP ADMISSION`: the live node's trainer in virtual time. Frames arrive at
//! their recorded stamps and every one is inferred; the trainer takes frames by the node's rule
//! (`trainer_thread::takes_a_frame`) and offers them in its order (`trainer_thread::offer_frame`),
//! and each admission and each step takes the given
//! milliseconds of the bag's time, so the weights it publishes reach inference when they would on
//! a machine whose trainer runs at that speed. Inference switches weights between scenes as the
//! node's does (`scene_weights`). Deterministic: the same bag and settings give the same outputs,
//! whatever the machine, so two learning policies are compared without `--realtime`'s run-to-run
//! spread (which steps land when), and a robot's slower or faster computer is replayed by its
//! step time (`trainer_step_ms` and `trainer_admission_ms` on `/diagnostics`).

use std::collections::VecDeque;

use anyhow::Result;
use sssmnet::online::{OnlineLearner, StepOutcome};
use sssmnet::scene_memory::SceneDescriptor;
use sssmnet::Model;
use tch::Tensor;

use crate::pipeline::frame::PreparedFrame;
use crate::pipeline::live::mib;
use crate::pipeline::scene_weights::SceneWeights;
use crate::pipeline::settings::PipelineSettings;
use crate::pipeline::trainer_thread::{offer_frame, takes_a_frame, OfferTrouble, Offered};

/// Virtual milliseconds a training step and a frame's admission take.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainerCosts {
    pub step_ms: f64,
    pub admission_ms: f64,
}

/// A frame handed to the trainer, as the node's inference hands it over.
struct Handed {
    stamp_ns: i64,
    left: Tensor,
    right: Tensor,
    scene: Option<SceneDescriptor>,
}

/// Weights published at a virtual time, for the scene they were trained for.
struct Publication {
    at_ns: i64,
    weights: Model,
    scene: Option<(u64, SceneDescriptor)>,
}

pub(super) struct VirtualTrainer {
    costs: TrainerCosts,
    learner: OnlineLearner,
    steps_per_frame: u64,
    scene_threshold: f64,
    scene_memory: usize,
    /// The trainer's clock: when it is free for its next admission or step.
    clock_ns: i64,
    steps_at_take: Option<u64>,
    handed: VecDeque<Handed>,
    pending: VecDeque<Publication>,
    scenes: SceneWeights,
    initial: Model,
    /// Frames the trainer passed over (newer ones had come).
    pub frames_passed_over: u64,
    /// The frames it took, by stamp, and what the replay buffer did with each.
    taken: Vec<(i64, String)>,
    /// The drift guard's judgements, in order.
    judgements: Vec<Judgement>,
}

/// What the drift guard said of the weights of a step it judged, at the trainer's clock when the
/// step began.
struct Judgement {
    at_ns: i64,
    scene: Option<u64>,
    verdict: &'static str,
    /// Mean error on the held-back frames relative to the best published weights' (NaN: none).
    ratio: f64,
}

/// Queues `learner`'s published weights to reach inference at `at_ns`.
fn publication(pending: &mut VecDeque<Publication>, learner: &OnlineLearner, at_ns: i64) -> Result<()> {
    pending.push_back(Publication { at_ns, weights: learner.published().duplicate()?, scene: learner.scene() });
    Ok(())
}

/// The most of the bag's time the trainer trains through between two frames.
const MAX_CATCH_UP_NS: i64 = 60_000_000_000;

fn ns(ms: f64) -> i64 {
    (ms * 1e6).round() as i64
}

impl VirtualTrainer {
    pub fn new(costs: TrainerCosts, settings: &PipelineSettings, initial: &Model) -> Result<Self> {
        anyhow::ensure!(
            costs.step_ms > 0.0
                && costs.admission_ms >= 0.0
                && costs.step_ms.is_finite()
                && costs.admission_ms.is_finite(),
            "--trainer-ms needs a step time > 0 and an admission time >= 0, got {} and {}",
            costs.step_ms,
            costs.admission_ms
        );
        Ok(Self {
            costs,
            learner: OnlineLearner::new(initial, settings.online_config())?,
            steps_per_frame: settings.steps_per_frame,
            scene_threshold: settings.online.scene_threshold,
            scene_memory: settings.online.scene_memory,
            clock_ns: i64::MIN,
            steps_at_take: None,
            handed: VecDeque::new(),
            pending: VecDeque::new(),
            scenes: SceneWeights::default(),
            initial: initial.duplicate()?,
            frames_passed_over: 0,
            taken: Vec::new(),
            judgements: Vec::new(),
        })
    }

    /// The appearance of a frame, where the scene memory needs it.
    pub fn describe(&self, frame: &mut PreparedFrame) {
        if self.scene_memory > 0 {
            frame.scene = Some(SceneDescriptor::of_rgb(&frame.left));
        }
    }

    /// Runs the trainer until the frame at `stamp_ns` arrives, then sets `inference` to the
    /// weights it would infer that frame with: the last published by then (the node's hand-over
    /// holds one), or the frame's scene's (`scene_weights`). Returns the steps taken meanwhile.
    pub fn until(&mut self, stamp_ns: i64, scene: Option<&SceneDescriptor>, inference: &mut Model) -> Result<u64> {
        let steps = self.learner.counters.steps;
        if self.clock_ns == i64::MIN {
            self.clock_ns = stamp_ns;
        }
        // A gap in the bag longer than MAX_CATCH_UP_NS (a paused recording, a stamp from another
        // clock) is not trained through: the trainer resumes that long before the frame.
        if stamp_ns.saturating_sub(self.clock_ns) > MAX_CATCH_UP_NS {
            eprintln!(
                "replay: {:.1} s of the bag's time without frames: the virtual trainer skips to {:.0} s before the next",
                stamp_ns.saturating_sub(self.clock_ns) as f64 * 1e-9,
                MAX_CATCH_UP_NS as f64 * 1e-9
            );
            self.clock_ns = stamp_ns - MAX_CATCH_UP_NS;
        }
        while self.clock_ns < stamp_ns {
            self.iterate(stamp_ns)?;
        }
        let due = self.pending.iter().take_while(|p| p.at_ns <= stamp_ns).count();
        if let Some(p) = self.pending.drain(..due).next_back() {
            inference.copy_weights_from(&p.weights)?;
            self.scenes.handed_over(p.scene, p.weights, self.scene_memory);
        }
        if let Some(d) = scene {
            self.scenes.switch(d, self.scene_threshold, inference, &self.initial)?;
        }
        Ok(self.learner.counters.steps - steps)
    }

    /// Hands an inferred frame to the trainer (a frame with non-finite pixels is not trained on,
    /// as in the node).
    pub fn hand(&mut self, frame: &PreparedFrame) {
        if frame.non_finite_pixels > 0 {
            return;
        }
        self.handed.push_back(Handed {
            stamp_ns: frame.stamp_ns,
            left: frame.left.to_tensor(),
            right: frame.right.to_tensor(),
            scene: frame.scene.clone(),
        });
        if self.handed.len() > crate::pipeline::live::TRAIN_QUEUE {
            self.handed.pop_front();
            self.frames_passed_over += 1;
        }
    }

    /// One turn of the node's trainer loop at the trainer's clock (before `until_ns`, when the
    /// next frame arrives): take the newest frame if due, then a step.
    fn iterate(&mut self, until_ns: i64) -> Result<()> {
        let now = self.clock_ns;
        // Frames handed by now; the newest is the one the node would take.
        let arrived = self.handed.iter().filter(|f| f.stamp_ns <= now).count();
        let newest = arrived.checked_sub(1);
        let new_scene =
            || newest.and_then(|i| self.handed[i].scene.as_ref()).is_some_and(|d| self.learner.is_new_scene(d));
        let take = takes_a_frame(&self.learner, self.steps_at_take, self.steps_per_frame, new_scene);
        if take {
            if let Some(f) = newest.and_then(|i| self.handed.drain(..=i).next_back()) {
                self.frames_passed_over += arrived as u64 - 1;
                self.steps_at_take = Some(self.learner.counters.steps);
                // As in the node, a failed admission or step is reported and the replay goes on.
                let frame = Offered { left: &f.left, right: &f.right, stamp_ns: f.stamp_ns, scene: f.scene.as_ref() };
                let pending = &mut self.pending;
                let publish = |l: &OnlineLearner| publication(pending, l, now);
                let trouble = |t: OfferTrouble| eprintln!("replay: frame at {} ns: {t}", f.stamp_ns);
                if let Some(a) = offer_frame(&mut self.learner, frame, publish, trouble)? {
                    self.taken.push((f.stamp_ns, format!("{a:?}")));
                }
                self.clock_ns = self.clock_ns.saturating_add(ns(self.costs.admission_ms));
            }
        }
        let withheld_before = self.learner.counters.validation_withheld;
        let outcome = self.learner.step().unwrap_or_else(|e| {
            eprintln!("replay: training step failed: {e}");
            StepOutcome::Trained { loss: f64::NAN, swap_due: false }
        });
        let withheld = self.learner.counters.validation_withheld > withheld_before;
        let verdict = match outcome {
            StepOutcome::Trained { swap_due: true, .. } => Some("published"),
            StepOutcome::Discarded { .. } => Some("discarded"),
            _ if withheld => Some("withheld"),
            _ => None,
        };
        if let Some(verdict) = verdict {
            let c = &self.learner.counters;
            let (scene, ratio) = (self.learner.scene().map(|(id, _)| id), c.last_validation_ratio);
            self.judgements.push(Judgement { at_ns: self.clock_ns, scene, verdict, ratio });
        }
        match outcome {
            // Nothing to train on: the trainer waits for the next frame.
            StepOutcome::Idle => {
                let next = self.handed.iter().map(|f| f.stamp_ns).find(|&s| s > self.clock_ns);
                self.clock_ns = next.unwrap_or(until_ns).max(self.clock_ns.saturating_add(1));
            }
            outcome => {
                self.clock_ns = self.clock_ns.saturating_add(ns(self.costs.step_ms));
                if matches!(outcome, StepOutcome::Trained { swap_due: true, .. }) {
                    publication(&mut self.pending, &self.learner, self.clock_ns)?;
                }
            }
        }
        Ok(())
    }

    pub fn learner(&self) -> &OnlineLearner {
        &self.learner
    }

    /// What the trainer did, under the names `/diagnostics` gives them.
    pub fn summary(&self) -> serde_json::Value {
        let c = &self.learner.counters;
        let (parked_frames, parked_bytes) = self.learner.parked_replay();
        serde_json::json!({
            "trainer_steps": c.steps,
            "weight_swaps": c.swaps,
            "trainer_validation_rejections": c.validation_rejections,
            "trainer_rollbacks": c.rollbacks,
            "scene_changes": c.scenes.switches,
            "scene_recalls": c.scenes.recalls,
            "scene_replay_frames": parked_frames,
            "scene_replay_mib": mib(parked_bytes),
            "scene_replay_forgotten": c.scene_replay_forgotten,
            "train_frames_dropped": self.frames_passed_over,
            "frames_taken": self.taken.iter().map(|(stamp, a)| serde_json::json!([stamp, a])).collect::<Vec<_>>(),
            // [stamp, scene, verdict, ratio]: ratio null before any frame is held back.
            "judgements": self.judgements.iter().map(|j| {
                serde_json::json!([j.at_ns, j.scene, j.verdict, j.ratio.is_finite().then_some(j.ratio)])
            }).collect::<Vec<_>>(),
        })
    }
}
