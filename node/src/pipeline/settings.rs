//! The pipeline's typed configuration. Its `Default` is where the defaults of the node's
//! parameters live (the declaration table reads them from here), and [`PipelineSettings::apply`]
//! is the one setter, used at start-up ([`PipelineSettings::from_params`]) and on every change.

use sssmnet::config::LossConfig;
use sssmnet::guidance::Guidance;
use sssmnet::matcher::local::LocalMatchConfig;
use sssmnet::online::OnlineConfig;
use sssmnet::Model;

use super::convert::OutputOptions;
use crate::params::{declaration, ParamError, ParamStore, ParamValue};
use crate::sync::SyncPolicy;

/// omega_s of the node's online learning on a live stream (`online_learning.smoothness_weight`).
///
/// `OnlineConfig::default()` has 0.01, the value of the per-scene protocol (`sssmnet eval
/// --adapt-smoothness`, `scripts/evaluate_middlebury.py`: 100 steps on one scene, as the README's
/// Middlebury table reports). The stream keeps the paper's omega_s for training that has not
/// converged on the scene (section 5.1: <= 0.001). The two are separate uses; which value is best
/// for each has not been measured side by side.
pub const STREAM_SMOOTHNESS_WEIGHT: f64 = 0.001;

/// The stream's compute budget by default, measured on two shared CPU cores (BENCHMARKS.md,
/// "Live adaptation"): one intra-op thread each for inference and the trainer, so that the two
/// never oversubscribe two cores (inference with two threads beside other work fell to 0.43
/// frames/s where one thread gave 2.87), and the trainer the whole of its core: at half of wall
/// time it got well under a step a second, at all of it (with [`STREAM_CROP`]) more than one,
/// with inference keeping over 80 % of its rate. Lower it where other work shares the cores.
pub const DEFAULT_TRAIN_SHARE: f64 = 1.0;
pub const DEFAULT_INFERENCE_THREADS: i64 = 1;

/// Inference first ([`super::budget::InferencePriority`]): the trainer yields its share while
/// inference falls behind. Off by default since the trainer runs at [`DEFAULT_TRAIN_NICENESS`]:
/// at 15 Hz on two cores the kernel's scheduler then kept inference at 89 to 91 % of its rate
/// with the trainer at 0.9 to 1.1 steps a second, and the yield added nothing to inference while
/// it cut the steps to a quarter (BENCHMARKS.md, "Live adaptation", "The trainer at the lowest
/// priority"). It remains for cores the trainer's niceness does not protect (other processes
/// at a higher niceness than inference's, or a kernel that refuses it).
pub const DEFAULT_INFERENCE_PRIORITY: bool = false;
pub const DEFAULT_TRAIN_THREADS: usize = 1;

/// The trainer thread's niceness: the kernel's scheduler runs inference and the node's other
/// threads (reading, converting, publishing) before it whenever they want a core, and gives it
/// the time they leave. At 15 Hz on two cores with the trainer at niceness 0, every runnable
/// thread got its fair part of the cores and inference kept 72 to 81 % of its rate; at 19, 89 to
/// 91 %, the trainer still getting about a step a second (10 did no differently; BENCHMARKS.md,
/// "Live adaptation", "The trainer at the lowest priority").
pub const DEFAULT_TRAIN_NICENESS: i64 = 19;

/// Steps between two frames taken by the trainer: taking one costs a forward pass on its centre
/// crop (the novelty gate) and, when admitted, the matcher on the whole frame, about 300 ms at
/// 463x370 on one thread, most of a whole-frame step. At 2 a third of the trainer's time went to
/// admissions; at 4 the stream benchmark got 11 % more steps and came out better (BENCHMARKS.md,
/// "Live adaptation", rows X and AA). A new scene is taken at once whatever this says.
pub const DEFAULT_STEPS_PER_FRAME: u64 = 4;

/// Steps between weight swaps on the stream: at the one step a second or less that two shared
/// cores give (BENCHMARKS.md), the core's 10 left inference on its first weights for the first
/// 10 to 40 s of a stream (seen: 7 steps in a 28 s replay, none of them reaching inference).
pub const STREAM_STEPS_PER_SWAP: u64 = 2;

/// The stream's training crop (height, width): the stream benchmark's frames (463x370) whole, at
/// about two steps a second on one core, and 384x512 of a 640x480 camera's. Crops of 192x256
/// and of 128 or 192 rows of the whole width made scenes worse where whole frames made them
/// better, at the same steps per frame (BENCHMARKS.md, "Live adaptation", "Crops and learning
/// rates").
pub const STREAM_CROP: (usize, usize) = (384, 512);

/// The stream's learning rate: a scene gets the few steps of its visits, which at 1e-4 gained
/// nothing (row P); 2e-3 did no better on the stream (row W), and 3e-3, the per-scene protocol's
/// rate, did worse than 1e-3 on the scenes alone (BENCHMARKS.md, "Live adaptation", "Crops and
/// learning rates").
pub const STREAM_LEARNING_RATE: f64 = 1e-3;

/// Scenes whose adapted weights the stream keeps (`online_learning.scene_memory`): one set of
/// weights adapted across scenes carried each scene's lessons into the next (BENCHMARKS.md, "Live
/// adaptation", row T); a set per scene does not. A scene costs six copies of the weights (the
/// trained ones and their gradients, Adam's two moments, the published ones and inference's
/// copy): about 2.2 MiB with `realtime`'s. A memory smaller than the scenes a stream cycles through forgets each one just
/// before it comes back (8 on the benchmark's 13 scenes: no scene recalled, row U), hence 32.
pub const STREAM_SCENE_MEMORY: usize = 32;

/// MiB of replay frames the stream keeps for the remembered scenes not in view
/// (`online_learning.scene_replay_mb`): a revisit trained its first steps on its first one or two
/// new frames alone; with the frames the scene showed before, fewer scenes ended their second
/// pass worse, and by less, on the virtual 5 Hz stream (BENCHMARKS.md,
/// "Live adaptation", "2026-12-24, closing"). A frame of 640x480 with its labels is
/// about 10 MiB, so this keeps about 50.
pub const STREAM_SCENE_REPLAY_MB: usize = 512;

/// The stream's moving average of the trained weights (`online_learning.weight_average`): the
/// drift guard judges it and inference gets it. On the stream benchmark the guard discarded it
/// less often than the trained weights, and it left more scenes no worse on their second pass
/// at the same mean error (BENCHMARKS.md, "Live adaptation", "2026-12-22").
pub const STREAM_WEIGHT_AVERAGE: f64 = 0.8;

/// The ceiling of the average's decay as a scene's steps accumulate
/// (`online_learning.weight_average_max`): the running mean since the scene's start from its
/// fifth step to its ninth, then a tenth of each step. On the virtual 5 Hz stream at five
/// trainer speeds it left more scenes no worse on their second pass, and 0.95 a higher mean
/// error and the main job's (BENCHMARKS.md, "Live adaptation", "2026-12-24, last").
pub const STREAM_WEIGHT_AVERAGE_MAX: f64 = 0.9;

/// The ceiling on a revisit (`online_learning.weight_average_revisit_max`): a scene back in view
/// moves its published weights by three hundredths of each step, so that what its first visit
/// learnt is not traded for the noise of the steps that follow (BENCHMARKS.md, "Live
/// adaptation", "2026-12-25, Stop 41").
pub const STREAM_WEIGHT_AVERAGE_REVISIT_MAX: f64 = 0.97;

/// The stream's learning-rate ramp after an optimiser starts (`online_learning.warmup_steps`): a
/// scene's visit at 5 Hz gets few steps on two cores, and the core's ramp of
/// [`WARMUP_STEPS`](sssmnet::online::WARMUP_STEPS) spends most of them below the full rate. At 3 the virtual 5
/// Hz stream's mean error was lower at every trainer speed tried, and the main job's too; real
/// runs did not tell the two apart (BENCHMARKS.md, "Live adaptation", "2026-12-22, evening" and
/// "2026-12-23").
pub const STREAM_WARMUP_STEPS: u64 = 3;

/// The stream's segment fill of the labels (`online_learning.label_segments`) and their margin at
/// the views' edges (`online_learning.label_edge_margin`), adopted together: on the virtual 5 Hz
/// stream at four trainer speeds they left 50 first visits better of 52 against 44, 41 second
/// passes no worse against 44, and a lower mean error at three speeds (BENCHMARKS.md, "Live
/// adaptation", "2026-12-24, late night"). The learning core keeps both off, for the paper's
/// protocol.
pub const STREAM_LABEL_SEGMENTS: f64 = 0.7;
pub const STREAM_LABEL_EDGE_MARGIN: f64 = 25.0;

/// The stream's anchor term (`online_learning.anchor_weight`): a light hold, at the pixels without
/// a label, on the initial weights' own output. At 8 bits Midd1's textureless wall has no usable
/// label and no photometric gradient, and the steps that fit the rest of the frame drag it; with
/// this weight the real 5 Hz stream's first visits ended better almost every time, for a slightly
/// higher mean error, and ten times it cost first visits (BENCHMARKS.md, "Live adaptation",
/// "2026-12-25, Stop 40"). The learning core keeps it off, for the paper's protocol.
pub const STREAM_ANCHOR_WEIGHT: f64 = 0.003;

/// The network of `node` and `replay` (and the other commands' default): the coarse-to-fine preset
/// with local matching is as accurate as `fast` on the Middlebury protocol at a quarter of its
/// inference time (BENCHMARKS.md, "Local matching").
pub const DEFAULT_PRESET: &str = "realtime";

/// Inference runs `realtime`'s first stage (1/8) only, whose estimate local matching then puts on
/// the pixel: the stage at 1/4 costs a sixth of the node's inference time at 1242x375 for a third
/// of a point of mean bad-1 after adaptation, and the one at 1/2 a third of the network's time for
/// a tenth of a point (BENCHMARKS.md, "Local matching"; 2 or 0 = all buy them back).
pub const DEFAULT_INFERENCE_STAGES: i64 = 1;

/// Everything the pipeline reads from the parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct PipelineSettings {
    pub online_enabled: bool,
    pub online: OnlineConfig,
    pub output: OutputOptions,
    pub preset: String,
    /// Empty: the shipped weights of the preset.
    pub weights: String,
    /// Run the refinement at inference (`model.refinement`).
    pub refinement: bool,
    /// Guided inference (`model.guided`).
    pub guided: bool,
    /// Local matching around the network's estimate (`model.local_match`).
    pub local_match: bool,
    /// The runs of each estimate that lose their match filled with the background
    /// (`model.visibility_fill`).
    pub visibility_fill: bool,
    /// Coarse-to-fine stages run at inference, 0 = all (`model.inference_stages`).
    pub inference_stages: i64,
    /// 0: the preset's; otherwise it must match the weights'.
    pub max_disparity: i64,
    /// The smallest disparity searched, in pixels of the received views (`min_disparity`).
    pub min_disparity: i64,
    pub device: String,
    pub approximate_sync: bool,
    pub approximate_sync_tolerance_seconds: f64,
    /// Per-input synchronizer queue length.
    pub queue_size: usize,
    /// `raw` or `compressed` (image_transport's plugin names).
    pub image_transport: String,
    pub checkpoint_dir: String,
    pub checkpoint_interval_s: f64,
    /// The compute budget ([`super::budget`]): the share of wall time the trainer may compute,
    /// and the intra-op threads of the trainer and of inference (0: one per core).
    pub train_share: f64,
    /// Whether the trainer yields its share while inference falls behind.
    pub inference_priority: bool,
    pub train_threads: usize,
    /// The trainer thread's scheduling niceness (Linux keeps one per thread).
    pub train_niceness: i64,
    pub inference_threads: i64,
    /// Steps between two frames the trainer takes (admission costs about a step).
    pub steps_per_frame: u64,
}

/// The stages `model.inference_stages` (or `--inference-stages`) asks for: 0 = all (None).
pub fn stages_of(inference_stages: i64) -> Option<usize> {
    (inference_stages > 0).then_some(inference_stages as usize)
}

impl PipelineSettings {
    /// Sets the inference options of `model` (`model.refinement`, `model.guided`,
    /// `model.local_match`, `model.visibility_fill`, `model.inference_stages`) as the node and
    /// `replay` run them.
    pub fn configure_inference(&self, model: &mut Model) {
        model.set_inference_refinement(self.refinement);
        model
            .set_guidance(self.guided.then(|| Guidance { matcher: self.online.matcher.clone(), ..Default::default() }));
        model.set_local_match(self.local_match.then(LocalMatchConfig::default));
        model.set_visibility_fill(self.visibility_fill);
        model.set_inference_stages(stages_of(self.inference_stages));
    }
}

impl Default for PipelineSettings {
    fn default() -> Self {
        Self {
            online_enabled: true,
            online: OnlineConfig {
                smoothness_weight: STREAM_SMOOTHNESS_WEIGHT,
                max_crop: STREAM_CROP,
                steps_per_swap: STREAM_STEPS_PER_SWAP,
                scene_memory: STREAM_SCENE_MEMORY,
                scene_replay_bytes: STREAM_SCENE_REPLAY_MB << 20,
                learning_rate: STREAM_LEARNING_RATE,
                weight_average: STREAM_WEIGHT_AVERAGE,
                weight_average_max: STREAM_WEIGHT_AVERAGE_MAX,
                weight_average_revisit_max: STREAM_WEIGHT_AVERAGE_REVISIT_MAX,
                warmup_steps: STREAM_WARMUP_STEPS,
                label_segments: STREAM_LABEL_SEGMENTS,
                label_edge_margin: STREAM_LABEL_EDGE_MARGIN,
                loss: LossConfig { w_anchor: STREAM_ANCHOR_WEIGHT, ..OnlineConfig::default().loss },
                // Full steps, the learning core's default: on the stream benchmark modular steps
                // drifted (BENCHMARKS.md, live adaptation).
                ..OnlineConfig::default()
            },
            output: OutputOptions {
                publish_depth: true,
                publish_confidence: false,
                confidence_threshold: 0.0,
                publish_point_cloud: false,
                point_cloud_max_range: 0.0,
            },
            preset: DEFAULT_PRESET.into(),
            weights: String::new(),
            refinement: true,
            guided: false,
            local_match: true,
            visibility_fill: true,
            inference_stages: DEFAULT_INFERENCE_STAGES,
            max_disparity: 0,
            min_disparity: 0,
            device: "auto".into(),
            approximate_sync: false,
            approximate_sync_tolerance_seconds: 0.0,
            queue_size: 5,
            image_transport: "raw".into(),
            checkpoint_dir: String::new(),
            checkpoint_interval_s: 300.0,
            train_share: DEFAULT_TRAIN_SHARE,
            inference_priority: DEFAULT_INFERENCE_PRIORITY,
            train_threads: DEFAULT_TRAIN_THREADS,
            train_niceness: DEFAULT_TRAIN_NICENESS,
            inference_threads: DEFAULT_INFERENCE_THREADS,
            steps_per_frame: DEFAULT_STEPS_PER_FRAME,
        }
    }
}

impl PipelineSettings {
    /// The defaults with every parameter of the store applied.
    pub fn from_params(p: &ParamStore) -> Result<Self, ParamError> {
        let mut settings = Self::default();
        for name in p.names() {
            let value = p.get(name).ok_or_else(|| ParamError::Undeclared(name.to_string()))?;
            settings.apply(name, value);
        }
        Ok(settings)
    }

    /// Sets the field of parameter `name`; false when the parameter is not one of the pipeline's
    /// (QoS, clock) or the value is not of its type.
    pub fn apply(&mut self, name: &str, value: &ParamValue) -> bool {
        declaration(name).is_some_and(|d| d.slot.write(self, value))
    }

    /// The online learner's configuration: its matcher labels with the trainer's threads, and its
    /// steps train the coarse-to-fine stages inference runs.
    pub fn online_config(&self) -> OnlineConfig {
        let mut c = self.online.clone();
        c.matcher.threads = self.train_threads;
        // Steps train the stages inference runs, not the ones it skips.
        c.stages = stages_of(self.inference_stages);
        c
    }

    /// The synchronizer policy stereo_image_proc would pick from these parameters.
    pub fn sync_policy(&self) -> SyncPolicy {
        SyncPolicy::from_params(self.approximate_sync, self.approximate_sync_tolerance_seconds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn apply_sets_each_declared_field_and_from_params_round_trips() {
        let mut s = PipelineSettings::default();
        assert!(s.apply("online_learning.replay_capacity_mb", &ParamValue::Integer(3)));
        assert_eq!(s.online.replay_capacity_bytes, 3 << 20);
        assert!(s.apply("online_learning.hypothesis_weight", &ParamValue::Double(0.5)));
        assert_eq!(s.online.loss.w_volume, 0.5);
        assert!(s.apply("online_learning.proxy_weight", &ParamValue::Double(0.0)));
        assert_eq!(s.online.loss.w_proxy, 0.0);
        // A count whose range starts at 0 takes 0 (the drift guard off), not the 1 it once became.
        assert!(s.apply("online_learning.validation_frames", &ParamValue::Integer(0)));
        assert_eq!(s.online.validation_frames, 0);
        // So does a budget in MiB (the scenes' parked frames off).
        assert!(s.apply("online_learning.scene_replay_mb", &ParamValue::Integer(0)));
        assert_eq!(s.online.scene_replay_bytes, 0);
        // And a u64 count: the learner's seed 0, its default.
        assert!(s.apply("online_learning.seed", &ParamValue::Integer(5)));
        assert_eq!(s.online.seed, 5);
        assert!(s.apply("online_learning.seed", &ParamValue::Integer(0)));
        assert_eq!(s.online.seed, 0);
        assert!(!s.apply("qos.publisher.depth", &ParamValue::Integer(2)));
        assert!(!s.apply("nope", &ParamValue::Integer(2)));
        assert_eq!(PipelineSettings::from_params(&ParamStore::new()).unwrap(), PipelineSettings::default());
    }

    #[test]
    fn online_defaults_are_the_learning_core_s_but_for_the_stream_s_own() {
        let s = PipelineSettings::default();
        let core = OnlineConfig::default();
        let stream = OnlineConfig {
            smoothness_weight: STREAM_SMOOTHNESS_WEIGHT,
            max_crop: STREAM_CROP,
            steps_per_swap: STREAM_STEPS_PER_SWAP,
            scene_memory: STREAM_SCENE_MEMORY,
            scene_replay_bytes: STREAM_SCENE_REPLAY_MB << 20,
            learning_rate: STREAM_LEARNING_RATE,
            weight_average: STREAM_WEIGHT_AVERAGE,
            weight_average_max: STREAM_WEIGHT_AVERAGE_MAX,
            weight_average_revisit_max: STREAM_WEIGHT_AVERAGE_REVISIT_MAX,
            warmup_steps: STREAM_WARMUP_STEPS,
            label_segments: STREAM_LABEL_SEGMENTS,
            label_edge_margin: STREAM_LABEL_EDGE_MARGIN,
            loss: LossConfig { w_anchor: STREAM_ANCHOR_WEIGHT, ..core.loss.clone() },
            ..core
        };
        assert_eq!(s.online, stream);
    }
}
