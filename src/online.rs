//! Online self-improvement (section 4) made safe for a robot: training steps on mini-batches from
//! the replay buffer, a collapse guard that rolls back to the last good weights (MADNet's reset,
//! improved: it restores the last weights that were good, not the initial ones), new weights
//! published to the inference side every `steps_per_swap` steps, and one adapted set of weights
//! per scene ([`crate::scene_memory`]), so that what one scene taught does not spoil the next.

use std::cmp::Reverse;

use tch::Tensor;

use crate::anchor::anchor_labels;
use crate::config::{LossConfig, OptimConfig, Optimizer};
use crate::error::{Error, Result};
use crate::matcher::SgmConfig;
use crate::model::Model;
use crate::modular::{blocks_of, freeze_blocks, frozen_blocks, Block, BlockSampler};
use crate::proxy::{labeller_for, ProxyLabels};
use crate::replay_buffer::{Admission, ReplayBuffer, ReplayFrame, ReplayFrames, RunningStats};
use crate::scene_checkpoint::{SavedScene, SceneEntry};
use crate::scene_memory::{Entered, MemoryCounters, Recognition, SceneDescriptor, SceneMemory};
use crate::trainer::{Rng, StepReport, Trainer};
use crate::validation::{HeldOut, Verdict};
use crate::weight_average::WeightAverage;

/// What a step trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AdaptMode {
    /// The whole network on the loss of its output.
    Full,
    /// One block drawn per step, on its own output's loss (MADNet's modular adaptation,
    /// [`crate::modular`]).
    Modular,
}

impl AdaptMode {
    pub fn as_str(self) -> &'static str {
        match self {
            AdaptMode::Full => "full",
            AdaptMode::Modular => "modular",
        }
    }

    /// `full` or `modular`.
    pub fn parse(s: &str) -> Option<Self> {
        [AdaptMode::Full, AdaptMode::Modular].into_iter().find(|m| m.as_str() == s)
    }
}

/// Knobs of the online learner (the node's `online_learning.*` parameters).
#[derive(Debug, Clone, PartialEq)]
pub struct OnlineConfig {
    pub mode: AdaptMode,
    pub learning_rate: f64,
    pub smoothness_weight: f64,
    pub steps_per_swap: u64,
    pub batch_size: usize,
    /// Largest training crop (height, width); frames are used whole when smaller.
    pub max_crop: (usize, usize),
    /// A step whose loss exceeds `rollback_factor` x the running mean triggers a rollback.
    pub rollback_factor: f64,
    pub replay_capacity: usize,
    pub replay_capacity_bytes: usize,
    pub novelty_gate: bool,
    /// Seed of the learner's random draws: which replay frames a step takes, where it crops them,
    /// which block a modular step trains. A new seed in [`OnlineLearner::reconfigure`] restarts
    /// the draws from it.
    pub seed: u64,
    /// The loss of the online steps: the paper's equation (6) plus the hypothesis-level term
    /// (`w_volume` 1), which keeps weakly textured scenes from collapsing during adaptation
    /// (Middlebury Wood2: bad-1 50.2 % with the paper's loss alone, 26.6 % with it), and without
    /// the maximum-depth heuristic (`w_m` 0): per pixel of disparity it outweighs the photometric
    /// error wherever the images are ambiguous along the epipolar line, and 100 steps on one scene
    /// pulled such regions to zero disparity (Wood2's plank floor: bad-1 46.7 % with it, 13.5 %
    /// without; Bowling1 44.2 % and 27.2 %).
    pub loss: LossConfig,
    /// The matcher that labels admitted frames for the proxy term (`loss.w_proxy` > 0); its
    /// disparity range is capped at the network's.
    pub matcher: SgmConfig,
    /// The matcher's labels filled along rows between two labels within this many pixels of each
    /// other ([`crate::proxy::fill_rows`]); 0 = the matcher's labels alone.
    pub label_fill: f64,
    /// Labels whose match lies within this many pixels of the other view's edge are dropped
    /// ([`crate::proxy::drop_near_edges`]); 0 = none.
    pub label_edge_margin: f64,
    /// Share of a flat image segment's labels that must lie within 1 px of one constant or plane
    /// for its unlabelled pixels to get that surface ([`crate::plane_fill::fill_segments`]); 0 =
    /// no segment fill. Off in the learning core, for the paper's protocol; the node's stream has it
    /// on (BENCHMARKS.md, "2026-12-24, late night").
    pub label_segments: f64,
    /// Frames held back from training to validate weights before they are published (the drift
    /// guard, [`crate::validation`]); 0 = publish without validation.
    pub validation_frames: usize,
    /// Weights whose mean error on the held-back frames exceeds 1 + this times that of the
    /// published weights, or of the initial ones, are discarded.
    pub validation_tolerance: f64,
    /// Weights are published only when their mean error on the held-back frames is below 1 - this
    /// times the best published weights' had; between that and the tolerance they go on training
    /// unpublished (neither published nor rolled back). 0 = publish whatever the tolerance admits.
    pub validation_margin: f64,
    /// Share of the training crops drawn from the newest frame in the replay buffer, the rest
    /// uniformly from all of it: more follows the current scene faster, less remembers more.
    pub recent_share: f64,
    /// Scenes whose adapted weights are kept ([`crate::scene_memory`]); 0 = one set of weights
    /// adapted across all scenes.
    pub scene_memory: usize,
    /// Hellinger distance of appearance beyond which a frame is of another scene.
    pub scene_threshold: f64,
    /// Bytes of replay frames kept for the remembered scenes not in view: a scene left parks its
    /// replay buffer with its weights, and a revisit trains on it from its first step; beyond
    /// this, the scene parking the most frames forgets its oldest first. 0 = a scene's frames are
    /// forgotten when it is left.
    pub scene_replay_bytes: usize,
    /// Coarse-to-fine stages the steps train and the drift guard judges (None: all). Inference
    /// that runs fewer stages gains nothing from training the others, and steps through only its
    /// own are cheaper.
    pub stages: Option<usize>,
    /// The steps leave the feature extractor as it is and train what comes after it.
    pub freeze_features: bool,
    /// Decay of the moving average of the trained weights that is judged and published
    /// ([`crate::weight_average`]); 0 = the trained weights themselves.
    pub weight_average: f64,
    /// Ceiling of the average's decay as a scene's steps accumulate: the decay of its n-th step
    /// is n / (n + 1), the running mean since the start, between `weight_average` and this; at
    /// or below `weight_average`, `weight_average` throughout.
    pub weight_average_max: f64,
    /// The ceiling on a scene brought back from the scene memory (a revisit, or a scene of a
    /// restored checkpoint): its published weights hold what it learnt before, and a revisit
    /// moves them by 1 - this of each step; at or below `weight_average_max`, that ceiling.
    pub weight_average_revisit_max: f64,
    /// Steps over which the learning rate ramps up after the optimiser (re)starts ([`WARMUP_STEPS`]).
    pub warmup_steps: u64,
}

/// The default of [`OnlineConfig::warmup_steps`], the steps over which the learning rate ramps up
/// after the optimiser (re)starts (a new scene, a rollback). Adam's first
/// update moves every weight by about the learning rate whatever its gradient (m/sqrt(v) is +-1
/// at the first step): from the shipped weights a single step at 1e-3 more than doubled a scene's
/// bad-1 (BENCHMARKS.md, "Live adaptation"); the ramp lets the moments settle first (the warm-up
/// heuristic of Liu et al., ICLR 2020, RAdam).
pub const WARMUP_STEPS: u64 = 10;

/// Rate of the collapse guard's running mean of the loss.
const GUARD_RATE: f64 = 0.05;

/// Frames smaller than this (either side) are refused: the loss's 3x3 windows and reflection
/// padding need a few pixels each way, and the matcher's census window 9x7.
pub const MIN_FRAME_SIDE: i64 = 16;

impl Default for OnlineConfig {
    fn default() -> Self {
        Self {
            mode: AdaptMode::Full,
            learning_rate: 1e-4,
            smoothness_weight: 0.01,
            steps_per_swap: 10,
            batch_size: 1,
            max_crop: (384, 640),
            rollback_factor: 3.0,
            replay_capacity: 32,
            replay_capacity_bytes: 512 << 20,
            novelty_gate: true,
            seed: 0,
            loss: LossConfig { w_volume: 1.0, w_m: 0.0, w_proxy: 0.1, ..LossConfig::default() },
            matcher: SgmConfig::default(),
            label_fill: 1.0,
            label_edge_margin: 0.0,
            label_segments: 0.0,
            validation_frames: 3,
            validation_tolerance: 0.02,
            validation_margin: 0.0,
            recent_share: 0.0,
            scene_memory: 0,
            scene_threshold: crate::scene_memory::DEFAULT_THRESHOLD,
            scene_replay_bytes: 0,
            stages: None,
            freeze_features: false,
            weight_average: 0.0,
            weight_average_max: 0.0,
            weight_average_revisit_max: 0.0,
            warmup_steps: WARMUP_STEPS,
        }
    }
}

impl OnlineConfig {
    /// How the matcher's labels of a training frame are shaped ([`crate::proxy::label_pair`]).
    pub fn shaping(&self) -> crate::proxy::Shaping {
        crate::proxy::Shaping {
            edge_margin: self.label_edge_margin as f32,
            rows: self.label_fill as f32,
            segments: self.label_segments as f32,
        }
    }

    /// The labels of a held-back frame, which the drift guard judges on: without the segment
    /// fill, whose surfaces are a guess the guard would take for the truth. Judged on them, the
    /// guard discarded every set of weights of Plastic's first visit on the stream benchmark
    /// (BENCHMARKS.md, "2026-12-24, night").
    pub fn guard_shaping(&self) -> crate::proxy::Shaping {
        crate::proxy::Shaping { segments: 0.0, ..self.shaping() }
    }

    /// The held-back frames are judged on centre crops of half the training crop's height: a
    /// third of them cost about one training step.
    fn validation_crop(&self) -> (usize, usize) {
        ((self.max_crop.0 / 2).max(MIN_FRAME_SIDE as usize), self.max_crop.1)
    }
}

/// The centre crop of both views of at most `(height, width)`.
fn centre_crop(left: &Tensor, right: &Tensor, crop: (usize, usize)) -> (Tensor, Tensor) {
    let (y, x, h, w) = centre_window(left, crop);
    let crop = |t: &Tensor| t.narrow(2, y, h).narrow(3, x, w);
    (crop(left), crop(right))
}

/// The centre window (y, x, height, width) of at most `(height, width)` of a [B, C, H, W] tensor.
pub(crate) fn centre_window(t: &Tensor, (h, w): (usize, usize)) -> (i64, i64, i64, i64) {
    let size = t.size();
    let (ch, cw) = (size[2].min(h as i64), size[3].min(w as i64));
    ((size[2] - ch) / 2, (size[3] - cw) / 2, ch, cw)
}

/// What one call to [`OnlineLearner::step`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepOutcome {
    /// Nothing to train on yet.
    Idle,
    Trained {
        loss: f64,
        swap_due: bool,
    },
    /// The loss spiked or was not finite: weights and optimiser were restored.
    RolledBack {
        loss: f64,
    },
    /// The step was due to publish, but the weights did worse on the held-back frames than those
    /// published (`ratio`: their mean relative error) or the initial ones (`ratio_to_initial`):
    /// the published weights were restored.
    Discarded {
        ratio: f64,
        ratio_to_initial: f64,
    },
}

#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct OnlineCounters {
    pub steps: u64,
    pub rollbacks: u64,
    pub swaps: u64,
    pub last_loss: f64,
    pub loss_mean: f64,
    /// Frames the matcher, or the initial weights for the anchor term, failed to label (trained
    /// without those labels).
    pub label_errors: u64,
    /// Label density of the last labelled frame (fraction of left-view pixels).
    pub last_label_density: f64,
    /// The block the last step trained (`full` outside modular mode).
    pub last_block: &'static str,
    /// Weights discarded by the drift guard (held-back frames).
    pub validation_rejections: u64,
    /// Weights the drift guard kept training but did not publish (`validation_margin`).
    pub validation_withheld: u64,
    /// The last validation's mean error relative to the published weights' (NaN before one).
    pub last_validation_ratio: f64,
    /// Scene changes, recalls of remembered scenes and scenes forgotten (scene memory).
    pub scenes: MemoryCounters,
    /// The number of the scene in view (0 before the first frame, or without scene memory).
    pub scene: u64,
    pub scenes_remembered: usize,
    /// Replay frames of scenes not in view forgotten to keep within `scene_replay_bytes`.
    pub scene_replay_forgotten: u64,
}

/// What the learner adapts for one scene: the weights being trained and their optimiser, the
/// weights last published (the fallback of a rollback), and the guards' state.
struct SceneState {
    trainer: Trainer,
    last_good: Model,
    /// The scene's frames held back to validate weights: a revisit is guarded from its first
    /// step, against what the scene's published weights scored on them.
    held_out: HeldOut,
    /// The collapse guard's running loss, per block in modular mode (their losses differ in
    /// scale), one for the whole network otherwise.
    guards: Vec<RunningStats>,
    sampler: BlockSampler,
    /// Steps since the optimiser (re)started: the warm-up's clock.
    optimiser_steps: u64,
    /// The average of the trained weights (`weight_average` > 0), started at the published ones.
    average: Option<WeightAverage>,
    /// The scene's replay frames while it is not in view (`scene_replay_bytes` > 0).
    replay: Option<ReplayFrames>,
    /// The scene came back from the scene memory: its average's ceiling is the revisits'.
    recalled: bool,
}

impl SceneState {
    /// Adaptation starting from `initial`'s weights.
    fn fresh(initial: &Model, config: &OnlineConfig, blocks: usize) -> Result<Self> {
        let mut state = Self {
            trainer: OnlineLearner::make_trainer(initial.duplicate()?, config)?,
            last_good: initial.duplicate()?,
            held_out: HeldOut::new(config.validation_frames, config.validation_crop(), config.stages),
            guards: vec![RunningStats::new(GUARD_RATE); blocks + 1],
            sampler: BlockSampler::new(blocks),
            optimiser_steps: 0,
            average: None,
            replay: None,
            recalled: false,
        };
        state.configure_average(config.weight_average, config.weight_average_max)?;
        Ok(state)
    }

    fn adapted(&self) -> &Model {
        adapted(&self.trainer, &self.average)
    }

    /// The ceiling of the average's decay: the revisits' once the scene has come back.
    fn average_ceiling(&self, config: &OnlineConfig) -> f64 {
        if self.recalled {
            config.weight_average_max.max(config.weight_average_revisit_max)
        } else {
            config.weight_average_max
        }
    }

    /// Averaging as `decay` says (0 = off), under the running mean's ceiling `max_decay`: started
    /// at the published weights when switched on. Any other pair goes through [`WeightAverage`]'s
    /// check, so one it refuses changes nothing.
    fn configure_average(&mut self, decay: f64, max_decay: f64) -> Result<()> {
        match (&mut self.average, decay == 0.0) {
            (_, true) => {
                self.average = None;
                Ok(())
            }
            (Some(a), false) => a.set_decay(decay, max_decay),
            (None, false) => {
                self.average = Some(WeightAverage::new(&self.last_good, decay, max_decay)?);
                Ok(())
            }
        }
    }
}

/// The weights adaptation has reached: the average of the trained ones when averaging (a
/// function of the two fields, so that the scene's other fields can be borrowed beside it).
fn adapted<'a>(trainer: &'a Trainer, average: &'a Option<WeightAverage>) -> &'a Model {
    average.as_ref().map_or(&trainer.model, WeightAverage::model)
}

pub struct OnlineLearner {
    /// The adaptation of the scene in view.
    scene: SceneState,
    /// The other scenes' (with `scene_memory` > 0).
    memory: SceneMemory<SceneState>,
    /// A scene change since the last [`OnlineLearner::take_scene_change`].
    scene_changed: bool,
    /// The weights the learner started from: validation never accepts worse, and a new scene
    /// starts from them.
    initial: Model,
    /// Frames of the scene in view.
    pub buffer: ReplayBuffer,
    config: OnlineConfig,
    blocks: Vec<Block>,
    rng: Rng,
    pub counters: OnlineCounters,
}

impl OnlineLearner {
    /// Starts from a copy of `initial`'s weights.
    pub fn new(initial: &Model, config: OnlineConfig) -> Result<Self> {
        let blocks = blocks_of(initial);
        Ok(Self {
            scene: SceneState::fresh(initial, &config, blocks.len())?,
            memory: SceneMemory::new(config.scene_memory, config.scene_threshold),
            scene_changed: false,
            initial: initial.duplicate()?,
            buffer: ReplayBuffer::new(config.replay_capacity, config.replay_capacity_bytes, config.novelty_gate),
            rng: Rng::new(config.seed),
            config,
            blocks,
            counters: OnlineCounters {
                last_block: AdaptMode::Full.as_str(),
                last_validation_ratio: f64::NAN,
                ..OnlineCounters::default()
            },
        })
    }

    fn make_trainer(model: Model, config: &OnlineConfig) -> Result<Trainer> {
        let optim = OptimConfig { optimizer: Optimizer::Adam, ..OptimConfig::default() };
        let mut t = Trainer::new(model, config.loss.clone(), optim)?;
        Self::configure_trainer(&mut t, config);
        Ok(t)
    }

    pub fn config(&self) -> &OnlineConfig {
        &self.config
    }

    /// Applies changed knobs at once (the next step uses them); a configuration with a weight
    /// average's decay outside [0, 1) is refused whole.
    pub fn reconfigure(&mut self, config: OnlineConfig) -> Result<()> {
        Self::configure_scene(&mut self.scene, &config)?;
        self.buffer.set_capacity(config.replay_capacity, config.replay_capacity_bytes);
        self.buffer.set_novelty_gate(config.novelty_gate);
        self.memory.set_limits(config.scene_memory, config.scene_threshold);
        if config.seed != self.config.seed {
            self.rng = Rng::new(config.seed);
        }
        self.config = config;
        self.trim_parked_replay();
        Ok(())
    }

    /// Keeps the replay frames parked with the scenes not in view within `scene_replay_bytes`:
    /// the scene parking the most frames forgets its oldest first (of equals, the least recently
    /// seen), so that while the budget holds a frame per scene every remembered scene keeps some.
    /// Forgetting the least recently seen scenes' first would empty, in a stream that cycles
    /// through more scenes than fit, each scene just before it comes back.
    fn trim_parked_replay(&mut self) {
        let mut parked: Vec<&mut ReplayFrames> =
            self.memory.parked_mut().into_iter().filter_map(|s| s.replay.as_mut()).collect();
        let mut bytes: usize = parked.iter().map(|p| p.bytes()).sum();
        while bytes > self.config.scene_replay_bytes {
            // The first of the largest: `parked` runs from the least recently seen.
            let Some(most) = parked.iter_mut().min_by_key(|p| Reverse(p.len())) else { break };
            let Some(freed) = most.drop_oldest() else { break };
            bytes -= freed;
            self.counters.scene_replay_forgotten += 1;
        }
    }

    /// Replay frames parked with the remembered scenes not in view: (frames, bytes).
    pub fn parked_replay(&self) -> (usize, usize) {
        (self.memory.parked().filter_map(|s| s.replay.as_ref())).fold((0, 0), |(n, b), p| (n + p.len(), b + p.bytes()))
    }

    /// A scene's knobs from `config` (a parked scene gets them when it comes back); the average
    /// first, the one knob that can be refused, so that a refused configuration changes nothing.
    fn configure_scene(scene: &mut SceneState, config: &OnlineConfig) -> Result<()> {
        scene.configure_average(config.weight_average, scene.average_ceiling(config))?;
        Self::configure_trainer(&mut scene.trainer, config);
        scene.held_out.reconfigure(config.validation_frames, config.validation_crop(), config.stages);
        Ok(())
    }

    /// The trainer's knobs from `config`.
    fn configure_trainer(trainer: &mut Trainer, config: &OnlineConfig) {
        trainer.learning_rate_override = Some(config.learning_rate);
        trainer.smoothness_override = Some(config.smoothness_weight);
        trainer.loss = config.loss.clone();
        trainer.stages = config.stages;
    }

    /// Frames held back for validation now.
    pub fn validation_frames(&self) -> usize {
        self.scene.held_out.len()
    }

    /// The weights being trained.
    pub fn model(&self) -> &Model {
        &self.scene.trainer.model
    }

    /// The weights last published for the scene in view (validated, when the drift guard is on).
    pub fn published(&self) -> &Model {
        &self.scene.last_good
    }

    /// The weights adaptation has reached for the scene in view, published or not: the average
    /// of the trained weights when `weight_average` > 0, the trained weights otherwise.
    pub fn adapted(&self) -> &Model {
        self.scene.adapted()
    }

    /// The number and appearance of the scene the learner adapts to (None without scene memory,
    /// or before the first frame): inference compares its frames with it.
    pub fn scene(&self) -> Option<(u64, SceneDescriptor)> {
        let key = self.memory.active_key().filter(|_| self.config.scene_memory > 0)?;
        Some((self.memory.active_id(), key.clone()))
    }

    /// Every remembered scene's published weights, least recently seen first (empty without
    /// scene memory, or before the first frame): what a checkpoint of the scene memory holds
    /// ([`crate::scene_checkpoint`]).
    pub fn remembered_scenes(&self) -> Vec<SceneEntry<&Model>> {
        if self.config.scene_memory == 0 {
            return Vec::new();
        }
        (self.memory.scenes().into_iter())
            .filter_map(|(id, key, parked, in_view)| {
                let weights = if in_view { &self.scene.last_good } else { &parked?.last_good };
                Some(SceneEntry { id, key: key.clone(), weights, in_view })
            })
            .collect()
    }

    /// Remembers the scenes of an earlier run (a checkpoint of [`OnlineLearner::remembered_scenes`]),
    /// none in view: the next frame brings its scene back, or starts a new one from the initial
    /// weights. Each comes back with its published weights, to train on from a fresh optimiser.
    /// Nothing is restored without scene memory; beyond its capacity, the most recently seen.
    pub fn restore_scenes(&mut self, scenes: &[SavedScene]) -> Result<()> {
        if self.config.scene_memory == 0 {
            return Ok(());
        }
        for s in scenes {
            let state = SceneState::fresh(&s.weights, &self.config, self.blocks.len())?;
            self.memory.restore(s.id, s.key.clone(), state);
        }
        self.counters.scenes_remembered = self.memory.len();
        Ok(())
    }

    /// True once after each change of the scene in view: inference is to get
    /// [`OnlineLearner::published`] at once, the weights of the scene now in view.
    pub fn take_scene_change(&mut self) -> bool {
        std::mem::take(&mut self.scene_changed)
    }

    /// Whether a frame of appearance `frame` shows another scene than the one in view (always
    /// false without scene memory): the frame to take for training now, even between due frames.
    pub fn is_new_scene(&self, frame: &SceneDescriptor) -> bool {
        self.config.scene_memory > 0 && self.memory.recognise(frame) != Recognition::Same
    }

    /// Brings the adaptation of the scene of a frame of appearance `descriptor` into view: the
    /// scene in view goes on, a remembered one comes back, or a new one starts from the initial
    /// weights. The replay buffer and held-back frames are the scene's: at a change the buffer is
    /// parked with the scene left (within `scene_replay_bytes`; else emptied) and the recalled
    /// scene's frames come back. [`OnlineLearner::observe`] does this first; the node calls it
    /// alone, with the descriptor inference computed, to hand a new scene's weights to inference
    /// before the frame's admission.
    pub fn recognise_scene(&mut self, descriptor: &SceneDescriptor) -> Result<()> {
        if self.config.scene_memory == 0 {
            return Ok(());
        }
        let recognition = self.memory.recognise(descriptor);
        if recognition == Recognition::Same {
            self.memory.stay(descriptor);
            return Ok(());
        }
        if self.memory.is_empty() {
            // The first scene seen: what was adapted so far (scene memory switched on while
            // running) is its own.
            self.memory.enter(recognition, descriptor, None);
        } else {
            let fresh = SceneState::fresh(&self.initial, &self.config, self.blocks.len())?;
            if self.config.scene_replay_bytes > 0 {
                self.scene.replay = Some(self.buffer.park());
            } else {
                self.buffer.clear();
            }
            let leaving = std::mem::replace(&mut self.scene, fresh);
            if let Entered::Recalled(mut state) = self.memory.enter(recognition, descriptor, Some(leaving)) {
                state.recalled = true;
                Self::configure_scene(&mut state, &self.config)?;
                if let Some(frames) = state.replay.take() {
                    self.buffer.unpark(frames);
                }
                self.scene = state;
            }
            self.trim_parked_replay();
            self.scene_changed = true;
        }
        self.counters.scenes = self.memory.counters;
        self.counters.scene = self.memory.active_id();
        self.counters.scenes_remembered = self.memory.len();
        Ok(())
    }

    /// Offers a frame ([1, 3, H, W] in [0, 1]) to the replay buffer, gated by the current loss on
    /// it; an admitted frame is labelled by the matcher when the loss has a proxy term.
    pub fn observe(&mut self, left: &Tensor, right: &Tensor, stamp_ns: i64) -> Result<Admission> {
        if self.config.scene_memory > 0 {
            self.recognise_scene(&SceneDescriptor::of(left)?)?;
        }
        self.admit(left, right, stamp_ns)
    }

    /// [`OnlineLearner::observe`] of a frame whose scene is already recognised.
    pub fn admit(&mut self, left: &Tensor, right: &Tensor, stamp_ns: i64) -> Result<Admission> {
        let size = left.size();
        if right.size() != size {
            return Err(Error::Input(format!("the views differ in size: left {size:?}, right {:?}", right.size())));
        }
        if size.len() != 4 || size[2] < MIN_FRAME_SIDE || size[3] < MIN_FRAME_SIDE {
            self.buffer.counters.too_small += 1;
            return Ok(Admission::TooSmall);
        }
        let cpu = tch::Device::Cpu;
        let frame = ReplayFrame {
            left: left.to_device(cpu).detach(),
            right: right.to_device(cpu).detach(),
            stamp_ns,
            proxy: None,
            anchor: None,
        };
        // The gate's loss on the centre crop of the training crop's size: a full frame's forward
        // pass would cost more than a step, for every frame offered. None while the buffer is too
        // empty for the gate (after a change to a new scene): the frame is admitted whatever it is.
        let loss = if self.buffer.gate_applies() {
            let (l, r) = centre_crop(left, right, self.config.max_crop);
            Some(self.scene.trainer.evaluate_loss(&l, &r)?.total)
        } else {
            None
        };
        let want_labels = self.config.loss.w_proxy > 0.0;
        let want_anchor = self.config.loss.w_anchor > 0.0;
        let matcher = labeller_for(&self.config.matcher, self.scene.trainer.model.config());
        let shaping =
            if self.scene.held_out.would_claim_next() { self.config.guard_shaping() } else { self.config.shaping() };
        let (counters, initial, stages) = (&mut self.counters, &self.initial, self.config.stages);
        let admission = self.buffer.offer(frame, loss, |f| {
            if want_labels {
                match ProxyLabels::compute(&f.left, &f.right, &matcher, shaping) {
                    Ok(p) => {
                        counters.last_label_density = p.density();
                        f.proxy = Some(p);
                    }
                    Err(_) => counters.label_errors += 1,
                }
            }
            // Once per admitted frame, on the whole of it: per step it would cost a third of one.
            if want_anchor {
                match anchor_labels(initial, &f.left, &f.right, f.proxy.as_ref(), stages) {
                    Ok(a) => f.anchor = Some(a),
                    Err(_) => counters.label_errors += 1,
                }
            }
        });
        if admission == Admission::Admitted && self.scene.held_out.claims_next() {
            if let Some(frame) = self.buffer.take_newest() {
                let scene = &mut self.scene;
                scene.held_out.hold(&frame, &self.initial, &scene.last_good)?;
                return Ok(Admission::HeldOut);
            }
        }
        Ok(admission)
    }

    /// One training step on a mini-batch from the buffer: the whole network, or in modular mode
    /// one block drawn by the sampler.
    pub fn step(&mut self) -> Result<StepOutcome> {
        let Some((left, right, proxy, anchor)) = self.batch() else {
            return Ok(StepOutcome::Idle);
        };
        let (frozen, blocks) = (frozen_blocks(self.config.freeze_features), &self.blocks);
        let block = (self.config.mode == AdaptMode::Modular)
            .then(|| self.scene.sampler.sample(&mut self.rng, |b| !frozen.contains(&blocks[b].name)))
            .flatten();
        let scene = &mut self.scene;
        let warmup = ((scene.optimiser_steps + 1) as f64 / self.config.warmup_steps.max(1) as f64).min(1.0);
        scene.trainer.learning_rate_override = Some(self.config.learning_rate * warmup);
        scene.optimiser_steps += 1;
        let _frozen = freeze_blocks(&scene.trainer.model, frozen);
        let result = match block {
            Some(b) => scene.trainer.train_block_step(&left, &right, proxy.as_ref(), anchor.as_ref(), &self.blocks[b]),
            None => scene.trainer.train_step(&left, &right, proxy.as_ref(), anchor.as_ref()),
        };
        let loss = match &result {
            Ok(StepReport { terms, .. }) => terms.total,
            Err(_) => f64::NAN,
        };
        self.counters.last_loss = loss;
        self.counters.last_block = block.map_or(AdaptMode::Full.as_str(), |b| self.blocks[b].name);
        if let Some(b) = block {
            scene.sampler.update(b, loss);
        }
        // The guard of the full network is the last one.
        let guard = &mut scene.guards[block.unwrap_or(self.blocks.len())];
        let spiked = guard.count >= 10 && loss > self.config.rollback_factor * guard.mean;
        if !loss.is_finite() || spiked {
            self.rollback_to_last_good()?;
            self.counters.rollbacks += 1;
            return Ok(StepOutcome::RolledBack { loss });
        }
        guard.update(loss);
        if let Some(average) = &mut scene.average {
            // The scene's steps, over all its visits: a revisit goes on from its running mean.
            average.follow(&scene.trainer.model, scene.trainer.step)?;
        }
        self.counters.steps += 1;
        self.counters.loss_mean = guard.mean;
        let swap_due = self.counters.steps.is_multiple_of(self.config.steps_per_swap.max(1));
        if swap_due {
            let scene = &mut self.scene;
            let (tolerance, margin) = (self.config.validation_tolerance, self.config.validation_margin);
            match scene.held_out.judge(adapted(&scene.trainer, &scene.average), tolerance, margin)? {
                Verdict::Rejected { ratio, ratio_to_initial } => {
                    self.counters.last_validation_ratio = ratio;
                    self.counters.validation_rejections += 1;
                    self.rollback_to_last_good()?;
                    return Ok(StepOutcome::Discarded { ratio, ratio_to_initial });
                }
                Verdict::Withheld { ratio } => {
                    self.counters.last_validation_ratio = ratio;
                    self.counters.validation_withheld += 1;
                    return Ok(StepOutcome::Trained { loss, swap_due: false });
                }
                Verdict::Accepted { ratio } => self.counters.last_validation_ratio = ratio,
                // No frame held back yet (a new scene): no ratio, rather than the last scene's.
                Verdict::Unjudged => self.counters.last_validation_ratio = f64::NAN,
            }
            // Weights that trained without a spike for a whole swap period, and did no worse on
            // the held-back frames, are published and become the fallback.
            let scene = &mut self.scene;
            scene.last_good.copy_weights_from(adapted(&scene.trainer, &scene.average))?;
            self.counters.swaps += 1;
        }
        Ok(StepOutcome::Trained { loss, swap_due })
    }

    /// Restores the last good weights and a fresh optimiser (its running averages may be poisoned).
    fn rollback_to_last_good(&mut self) -> Result<()> {
        let scene = &mut self.scene;
        let step = scene.trainer.step;
        scene.trainer = Self::make_trainer(scene.last_good.duplicate()?, &self.config)?;
        scene.trainer.step = step;
        scene.optimiser_steps = 0;
        if let Some(average) = &mut scene.average {
            average.reset_to(&scene.last_good)?;
        }
        Ok(())
    }

    /// Crops of one common size from `batch_size` drawn frames, with their proxy and anchor labels
    /// when any of them has some (frames admitted while a term was off contribute none to it).
    #[allow(clippy::type_complexity)]
    fn batch(&mut self) -> Option<(Tensor, Tensor, Option<ProxyLabels>, Option<ProxyLabels>)> {
        let n = self.config.batch_size.max(1);
        let mut picks = Vec::with_capacity(n);
        for _ in 0..n {
            let recent = self.config.recent_share > 0.0 && self.rng.unit() < self.config.recent_share;
            picks.push(if recent { self.buffer.newest()? } else { self.buffer.sample(&mut self.rng)? });
        }
        let h = picks.iter().map(|f| f.size().0).min()?.min(self.config.max_crop.0 as i64);
        let w = picks.iter().map(|f| f.size().1).min()?.min(self.config.max_crop.1 as i64);
        let labelled = picks.iter().any(|f| f.proxy.is_some());
        let anchored = picks.iter().any(|f| f.anchor.is_some());
        let mut ls = Vec::with_capacity(n);
        let mut rs = Vec::with_capacity(n);
        let mut ps = Vec::with_capacity(n);
        let mut anchors = Vec::with_capacity(n);
        for f in picks {
            let (fh, fw) = f.size();
            let y = self.rng.below((fh - h + 1) as usize) as i64;
            let x = self.rng.below((fw - w + 1) as usize) as i64;
            ls.push(f.left.narrow(2, y, h).narrow(3, x, w));
            rs.push(f.right.narrow(2, y, h).narrow(3, x, w));
            let crop =
                |l: &Option<ProxyLabels>| l.as_ref().map_or_else(|| ProxyLabels::none(1, h, w), |p| p.crop(y, x, h, w));
            if labelled {
                ps.push(crop(&f.proxy));
            }
            if anchored {
                anchors.push(crop(&f.anchor));
            }
        }
        let proxy = labelled.then(|| ProxyLabels::cat(&ps));
        let anchor = anchored.then(|| ProxyLabels::cat(&anchors));
        Some((Tensor::cat(&ls, 0), Tensor::cat(&rs, 0), proxy, anchor))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::NetConfig;
    use tch::{Device, Kind};

    #[test]
    fn frames_too_small_for_the_loss_or_with_views_of_different_sizes_are_refused_not_a_panic() {
        let model = Model::new(&NetConfig::fast(), Device::Cpu, 0).unwrap();
        let mut learner = OnlineLearner::new(&model, OnlineConfig::default()).unwrap();
        for (h, w) in [(1, 1), (1, 64), (4000, 1), (8, 640)] {
            let t = Tensor::rand([1, 3, h, w], (Kind::Float, Device::Cpu));
            assert_eq!(learner.observe(&t, &t, 0).unwrap(), Admission::TooSmall, "{h}x{w}");
        }
        assert_eq!(learner.buffer.counters.too_small, 4);
        // Views of different sizes would be cropped to the same window and trained on misaligned.
        let (l, r) = (
            Tensor::rand([1, 3, 64, 96], (Kind::Float, Device::Cpu)),
            Tensor::rand([1, 3, 64, 128], (Kind::Float, Device::Cpu)),
        );
        let e = learner.observe(&l, &r, 0).unwrap_err().to_string();
        assert!(e.contains("views differ in size"), "{e}");
        assert!(learner.buffer.is_empty());
        assert!(matches!(learner.step().unwrap(), StepOutcome::Idle));
    }

    #[test]
    fn the_smallest_frames_admitted_are_labelled_anchored_and_trained_on() {
        let model = Model::new(&NetConfig::fast(), Device::Cpu, 0).unwrap();
        let config = OnlineConfig {
            loss: LossConfig { w_anchor: 0.03, ..OnlineConfig::default().loss },
            stages: Some(1),
            ..OnlineConfig::default()
        };
        for (h, w) in [(16, 16), (16, 700)] {
            let mut learner = OnlineLearner::new(&model, config.clone()).unwrap();
            let t = Tensor::rand([1, 3, h, w], (Kind::Float, Device::Cpu));
            assert_eq!(learner.observe(&t, &t.roll([1], [3]), 0).unwrap(), Admission::Admitted, "{h}x{w}");
            let f = learner.buffer.newest().unwrap();
            assert!(f.proxy.is_some() && f.anchor.is_some(), "{h}x{w}: labels missing");
            let outcome = learner.step().unwrap();
            assert!(matches!(outcome, StepOutcome::Trained { .. }), "{h}x{w}: {outcome:?}");
        }
    }

    #[test]
    fn a_new_seed_restarts_the_draws_of_replay_frames_and_crops() {
        let model = Model::new(&NetConfig::fast(), Device::Cpu, 0).unwrap();
        let cfg = OnlineConfig {
            novelty_gate: false,
            max_crop: (32, 48),
            validation_frames: 0,
            seed: 7,
            ..OnlineConfig::default()
        };
        let frames: Vec<Tensor> = (0..4).map(|_| Tensor::rand([1, 3, 40, 80], (Kind::Float, Device::Cpu))).collect();
        let filled = |cfg: OnlineConfig| {
            let mut learner = OnlineLearner::new(&model, cfg).unwrap();
            for (i, f) in frames.iter().enumerate() {
                assert_eq!(learner.observe(f, &f.roll([-2], [3]), i as i64).unwrap(), Admission::Admitted);
            }
            learner
        };
        let draws = |learner: &mut OnlineLearner| (0..6).map(|_| learner.batch().unwrap().0).collect::<Vec<_>>();
        let same = |a: &[Tensor], b: &[Tensor]| a.iter().zip(b).all(|(x, y)| x.equal(y));
        let mut seeded = filled(cfg.clone());
        let mut reseeded = filled(OnlineConfig { seed: 0, ..cfg.clone() });
        draws(&mut reseeded);
        reseeded.reconfigure(cfg.clone()).unwrap();
        let expected = draws(&mut seeded);
        assert!(same(&expected, &draws(&mut reseeded)), "seed 7 set while running draws as seed 7 from the start");
        // The same seed again changes nothing: the draws go on.
        seeded.reconfigure(cfg.clone()).unwrap();
        assert!(!same(&expected, &draws(&mut seeded)));
        assert!(!same(&expected, &draws(&mut filled(OnlineConfig { seed: 8, ..cfg }))), "seed 8 draws as seed 7");
    }

    #[test]
    fn the_learning_rate_ramps_up_after_every_optimiser_start() {
        let model = Model::new(&NetConfig::fast(), Device::Cpu, 0).unwrap();
        let lr = 1e-3;
        let cfg = OnlineConfig {
            learning_rate: lr,
            novelty_gate: false,
            max_crop: (32, 64),
            validation_frames: 0,
            ..OnlineConfig::default()
        };
        let mut learner = OnlineLearner::new(&model, cfg).unwrap();
        let left = Tensor::rand([1, 3, 32, 64], (Kind::Float, Device::Cpu));
        learner.observe(&left, &left.roll([-2], [3]), 0).unwrap();
        let mut rates = Vec::new();
        for _ in 0..WARMUP_STEPS + 2 {
            assert!(matches!(learner.step().unwrap(), StepOutcome::Trained { .. }));
            rates.push(learner.scene.trainer.learning_rate());
        }
        assert!((rates[0] - lr / WARMUP_STEPS as f64).abs() < 1e-12, "first step at {}", rates[0]);
        assert!(rates.windows(2).all(|w| w[1] >= w[0]), "{rates:?}");
        assert!(rates[WARMUP_STEPS as usize - 1..].iter().all(|r| (r - lr).abs() < 1e-12), "{rates:?}");
        // A rollback restarts the optimiser, and the ramp with it.
        learner.rollback_to_last_good().unwrap();
        learner.step().unwrap();
        assert!((learner.scene.trainer.learning_rate() - lr / WARMUP_STEPS as f64).abs() < 1e-12);
        // The ramp's length is a setting (`online_learning.warmup_steps`).
        learner.reconfigure(OnlineConfig { warmup_steps: 3, ..learner.config().clone() }).unwrap();
        learner.rollback_to_last_good().unwrap();
        let rates: Vec<f64> = (0..4)
            .map(|_| {
                learner.step().unwrap();
                learner.scene.trainer.learning_rate()
            })
            .collect();
        let expected = [lr / 3.0, 2.0 * lr / 3.0, lr, lr];
        assert!(rates.iter().zip(expected).all(|(r, e)| (r - e).abs() < 1e-12), "{rates:?}");
    }

    #[test]
    fn steps_through_the_first_stage_leave_the_stages_after_it_untouched() {
        let model = Model::new(&NetConfig::realtime(), Device::Cpu, 0).unwrap();
        let cfg = OnlineConfig {
            novelty_gate: false,
            max_crop: (64, 128),
            validation_frames: 0,
            stages: Some(1),
            ..OnlineConfig::default()
        };
        let mut learner = OnlineLearner::new(&model, cfg).unwrap();
        tch::manual_seed(2);
        let left = Tensor::rand([1, 3, 64, 128], (Kind::Float, Device::Cpu));
        learner.observe(&left, &left.roll([-3], [3]), 0).unwrap();
        let before = snapshot(learner.model());
        for _ in 0..2 {
            assert!(matches!(learner.step().unwrap(), StepOutcome::Trained { .. }));
        }
        let changed = |prefix: &str| changed_since(&before, learner.model(), prefix);
        assert!(changed("stages.0.") && changed("features.") && changed("regularizer."));
        assert!(!changed("stages.1.") && !changed("stages.2."), "a stage inference does not run was trained");
    }

    #[test]
    fn with_the_features_frozen_steps_train_what_comes_after_them_only() {
        let model = Model::new(&NetConfig::realtime(), Device::Cpu, 0).unwrap();
        let cfg = OnlineConfig {
            novelty_gate: false,
            max_crop: (64, 128),
            validation_frames: 0,
            stages: Some(1),
            freeze_features: true,
            seed: 5,
            ..OnlineConfig::default()
        };
        tch::manual_seed(4);
        let left = Tensor::rand([1, 3, 64, 128], (Kind::Float, Device::Cpu));
        for mode in [AdaptMode::Full, AdaptMode::Modular] {
            let mut learner = OnlineLearner::new(&model, OnlineConfig { mode, ..cfg.clone() }).unwrap();
            learner.observe(&left, &left.roll([-3], [3]), 0).unwrap();
            let before = snapshot(learner.model());
            for _ in 0..6 {
                assert!(matches!(learner.step().unwrap(), StepOutcome::Trained { .. }), "{mode:?}");
                assert_ne!(learner.counters.last_block, crate::modular::FEATURES, "modular mode drew the frozen block");
            }
            let changed = |prefix: &str| changed_since(&before, learner.model(), prefix);
            assert!(!changed("features."), "{mode:?}: a frozen feature extractor changed");
            match mode {
                AdaptMode::Full => assert!(changed("regularizer.") && changed("stages.0."), "a full step left a block"),
                AdaptMode::Modular => assert!(changed("regularizer.") || changed("stages.0."), "no block trained"),
            }
            assert!(learner.model().vs.variables().values().all(|t| t.requires_grad()), "{mode:?}: left frozen");
        }
    }

    /// Whether a variable of `m` whose name starts with `prefix` differs from its `before` copy.
    fn changed_since(before: &[(String, Tensor)], m: &Model, prefix: &str) -> bool {
        before.iter().zip(snapshot(m)).any(|((n, a), (_, b))| n.starts_with(prefix) && !a.equal(&b))
    }

    fn snapshot(m: &Model) -> Vec<(String, Tensor)> {
        let mut v: Vec<(String, Tensor)> = m.vs.variables().into_iter().map(|(n, t)| (n, t.copy())).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    }

    #[test]
    fn a_modular_step_changes_only_the_sampled_block() {
        let model = Model::new(&NetConfig::fast(), Device::Cpu, 0).unwrap();
        let cfg = OnlineConfig { novelty_gate: false, max_crop: (32, 64), seed: 3, ..OnlineConfig::default() };
        let mut learner = OnlineLearner::new(&model, cfg.clone()).unwrap();
        tch::manual_seed(1);
        let left = Tensor::rand([1, 3, 48, 96], (Kind::Float, Device::Cpu));
        let right = left.roll([-2], [3]);
        assert_eq!(learner.observe(&left, &right, 0).unwrap(), Admission::Admitted);
        // A full step first: every variable then has a gradient and Adam moments, which alone
        // would move a frozen variable on the next update.
        assert!(matches!(learner.step().unwrap(), StepOutcome::Trained { .. }));
        learner.reconfigure(OnlineConfig { mode: AdaptMode::Modular, ..cfg }).unwrap();
        let mut seen = std::collections::BTreeSet::new();
        for _ in 0..8 {
            let before = snapshot(learner.model());
            assert!(matches!(learner.step().unwrap(), StepOutcome::Trained { .. }));
            let block = learner.counters.last_block;
            let after = snapshot(learner.model());
            let mut changed_in_block = 0;
            for ((name, a), (_, b)) in before.iter().zip(&after) {
                let owned = name == block || name.starts_with(&format!("{block}."));
                let changed = !a.equal(b);
                assert!(owned || !changed, "{name} changed in a step that trained {block}");
                changed_in_block += usize::from(owned && changed);
            }
            assert!(changed_in_block > 0, "no variable of {block} changed");
            seen.insert(block);
            // Every variable is trainable again after the step.
            assert!(learner.model().vs.variables().values().all(|t| t.requires_grad()));
        }
        assert!(seen.len() >= 2, "the sampler drew only {seen:?} in 8 steps");
    }

    #[test]
    fn with_weight_averaging_the_average_is_published_and_a_rollback_restarts_it() {
        let model = Model::new(&NetConfig::fast(), Device::Cpu, 0).unwrap();
        let cfg = OnlineConfig {
            novelty_gate: false,
            max_crop: (32, 64),
            validation_frames: 0,
            steps_per_swap: 1,
            learning_rate: 1e-2,
            weight_average: 0.5,
            ..OnlineConfig::default()
        };
        let mut learner = OnlineLearner::new(&model, cfg.clone()).unwrap();
        tch::manual_seed(3);
        let left = Tensor::rand([1, 3, 32, 64], (Kind::Float, Device::Cpu));
        learner.observe(&left, &left.roll([-2], [3]), 0).unwrap();
        let start = snapshot(learner.published());
        assert!(matches!(learner.step().unwrap(), StepOutcome::Trained { swap_due: true, .. }));
        // One step at decay 0.5: the average is halfway between the start and the trained weights,
        // and that is what was published.
        let (trained, published) = (snapshot(learner.model()), snapshot(learner.published()));
        let mut moved = false;
        for (((name, s), (_, t)), (_, p)) in start.iter().zip(&trained).zip(&published) {
            let halfway = (s + t) / 2.0;
            assert!(p.allclose(&halfway, 1e-6, 1e-7, false), "{name}: not the average");
            moved |= !t.equal(s);
        }
        assert!(moved, "the step trained nothing");
        assert!(!changed_since(&published, learner.adapted(), ""), "the adapted weights are not the published");
        // A rollback restores the published weights to the trainer and the average alike.
        learner.step().unwrap();
        learner.rollback_to_last_good().unwrap();
        assert!(!changed_since(&snapshot(learner.published()), learner.adapted(), ""));
        assert!(!changed_since(&snapshot(learner.published()), learner.model(), ""));
        // Averaging switched off at run time: the trained weights are the adapted ones again.
        learner.reconfigure(OnlineConfig { weight_average: 0.0, ..cfg.clone() }).unwrap();
        learner.step().unwrap();
        assert!(!changed_since(&snapshot(learner.model()), learner.adapted(), ""));
        // A decay that would not average is refused, the settings left as they were.
        assert!(learner.reconfigure(OnlineConfig { weight_average: 1.0, ..cfg.clone() }).is_err());
        assert_eq!(learner.config().weight_average, 0.0);
        let ceiling = OnlineConfig { weight_average: 0.5, weight_average_max: 1.0, ..cfg.clone() };
        assert!(learner.reconfigure(ceiling).is_err(), "a ceiling that would never move the average");
        assert_eq!(learner.config().weight_average, 0.0);
        for bad in [-0.1, f64::NAN] {
            assert!(OnlineLearner::new(&model, OnlineConfig { weight_average: bad, ..cfg.clone() }).is_err(), "{bad}");
        }
    }
}
