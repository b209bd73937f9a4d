//! The declaration table: every parameter the node declares, each in one row with its description,
//! range or choices, read-only flag, and where its value lives. A parameter of the pipeline names
//! its field of [`PipelineSettings`]: its default is that field in `PipelineSettings::default()`
//! (which takes the learning core's `OnlineConfig::default()`), and [`PipelineSettings::apply`]
//! writes it, at start-up and on every change. Adding a parameter is adding a row.

use std::sync::OnceLock;

use sssmnet::online::AdaptMode;

use super::{NumericRange, ParamType, ParamValue};
use crate::pipeline::settings::PipelineSettings;

/// Where a parameter's value lives, and how the parameter value converts to it.
#[derive(Clone, Copy)]
pub enum Slot {
    Flag(fn(&mut PipelineSettings) -> &mut bool),
    Real(fn(&mut PipelineSettings) -> &mut f64),
    Text(fn(&mut PipelineSettings) -> &mut String),
    Int(fn(&mut PipelineSettings) -> &mut i64),
    /// A non-negative integer parameter held as a count (its declared range sets the minimum,
    /// which the store checks before writing).
    Count(fn(&mut PipelineSettings) -> &mut usize),
    /// [`Slot::Count`] held as a u64.
    Count64(fn(&mut PipelineSettings) -> &mut u64),
    /// An integer parameter in MiB held in bytes (its declared range sets the minimum, which the
    /// store checks before writing).
    MiB(fn(&mut PipelineSettings) -> &mut usize),
    /// A string parameter naming the online learner's mode.
    Mode(fn(&mut PipelineSettings) -> &mut AdaptMode),
    /// Read from the store by the ROS side itself (QoS, clock, transport); the default is here.
    Node(fn() -> ParamValue),
}

impl Slot {
    /// The value of the slot in `settings`.
    pub fn read(self, settings: &mut PipelineSettings) -> ParamValue {
        match self {
            Slot::Flag(f) => ParamValue::Bool(*f(settings)),
            Slot::Real(f) => ParamValue::Double(*f(settings)),
            Slot::Text(f) => ParamValue::String(f(settings).clone()),
            Slot::Int(f) => ParamValue::Integer(*f(settings)),
            Slot::Count(f) => ParamValue::Integer(*f(settings) as i64),
            Slot::Count64(f) => ParamValue::Integer(*f(settings) as i64),
            Slot::MiB(f) => ParamValue::Integer((*f(settings) >> 20) as i64),
            Slot::Mode(f) => ParamValue::String(f(settings).as_str().into()),
            Slot::Node(default) => default(),
        }
    }

    /// Writes `value` into `settings`; false when the slot is not a settings field or the value is
    /// not of its type (the store has refused such a value already).
    pub fn write(self, settings: &mut PipelineSettings, value: &ParamValue) -> bool {
        match (self, value) {
            (Slot::Flag(f), ParamValue::Bool(v)) => *f(settings) = *v,
            (Slot::Real(f), ParamValue::Double(v)) => *f(settings) = *v,
            (Slot::Text(f), ParamValue::String(v)) => *f(settings) = v.clone(),
            (Slot::Int(f), ParamValue::Integer(v)) => *f(settings) = *v,
            (Slot::Count(f), ParamValue::Integer(v)) => *f(settings) = (*v).max(0) as usize,
            (Slot::Count64(f), ParamValue::Integer(v)) => *f(settings) = (*v).max(0) as u64,
            (Slot::MiB(f), ParamValue::Integer(v)) => *f(settings) = ((*v).max(0) as usize) << 20,
            (Slot::Mode(f), ParamValue::String(v)) => match AdaptMode::parse(v) {
                Some(m) => *f(settings) = m,
                None => return false,
            },
            _ => return false,
        }
        true
    }
}

/// One declared parameter.
#[derive(Clone)]
pub struct Decl {
    pub name: &'static str,
    pub description: &'static str,
    pub read_only: bool,
    pub range: NumericRange,
    pub choices: &'static [&'static str],
    pub slot: Slot,
}

impl Decl {
    fn new(name: &'static str, slot: Slot, description: &'static str) -> Decl {
        Decl { name, description, read_only: false, range: NumericRange::None, choices: &[], slot }
    }
    fn read_only(mut self) -> Self {
        self.read_only = true;
        self
    }
    fn int_range(mut self, from: i64, to: i64) -> Self {
        self.range = NumericRange::Integer { from, to, step: 0 };
        self
    }
    fn float_range(mut self, from: f64, to: f64) -> Self {
        self.range = NumericRange::Floating { from, to, step: 0.0 };
        self
    }
    fn choices(mut self, choices: &'static [&'static str]) -> Self {
        self.choices = choices;
        self
    }

    /// The default: the settings field's in `PipelineSettings::default()`, or the row's own.
    pub fn default_value(&self) -> ParamValue {
        self.slot.read(&mut PipelineSettings::default())
    }

    pub fn param_type(&self) -> ParamType {
        self.default_value().param_type()
    }
}

/// rcl_interfaces/ParameterDescriptor, plus the fixed choices of a string parameter (published
/// in `additional_constraints`).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamDescriptor {
    pub name: String,
    pub param_type: ParamType,
    pub description: String,
    pub additional_constraints: String,
    pub read_only: bool,
    pub range: NumericRange,
    pub choices: Vec<String>,
}

impl Decl {
    pub fn descriptor(&self) -> ParamDescriptor {
        let mut constraints = Vec::new();
        if !self.choices.is_empty() {
            constraints.push(format!("one of: {}", self.choices.join(", ")));
        }
        if self.read_only {
            constraints.push("read-only: set at start-up only (--params-file / -p)".to_string());
        }
        ParamDescriptor {
            name: self.name.to_string(),
            param_type: self.param_type(),
            description: self.description.to_string(),
            additional_constraints: constraints.join("; "),
            read_only: self.read_only,
            range: self.range,
            choices: self.choices.iter().map(|c| c.to_string()).collect(),
        }
    }
}

/// Every parameter the node declares, in the order of the generated parameter file.
pub fn declarations() -> &'static [Decl] {
    static TABLE: OnceLock<Vec<Decl>> = OnceLock::new();
    TABLE.get_or_init(table)
}

/// The row of `name`.
pub fn declaration(name: &str) -> Option<&'static Decl> {
    declarations().iter().find(|d| d.name == name)
}

#[rustfmt::skip]
fn table() -> Vec<Decl> {
    use ParamValue::{Integer, String as Str};
    use Slot::{Count, Count64, Flag, Int, MiB, Mode, Node, Real, Text};
    let d = Decl::new;
    vec![
        d("model.preset", Text(|s| &mut s.preset), "Network preset.").read_only().choices(&["realtime", "fast", "paper"]),
        d("model.weights", Text(|s| &mut s.weights),
            "Path of the initial weights; empty = the weights shipped with the package.").read_only(),
        d("model.max_disparity", Int(|s| &mut s.max_disparity),
            "Maximum disparity of the cost volume in pixels; 0 = the preset's value.").read_only().int_range(0, 1024),
        d("model.refinement", Flag(|s| &mut s.refinement),
            "Run the full-resolution refinement at inference (more accurate, slower); false = the cost volume's estimate upsampled.").read_only(),
        d("model.guided", Flag(|s| &mut s.guided),
            "Guide each frame's inference by the semi-global matcher's confident disparities (Guided Stereo Matching): more accurate before adaptation, and the matcher's time added to each frame.").read_only(),
        d("model.inference_stages", Int(|s| &mut s.inference_stages),
            "Coarse-to-fine stages run at inference (realtime has 3: 1/8, 1/4, 1/2); fewer is faster, and local matching does the finest stage's sub-pixel work; 0 = all.").read_only().int_range(0, 16),
        d("model.local_match", Flag(|s| &mut s.local_match),
            "Refine each frame's disparity by census matching within a few pixels of the network's estimate (sub-pixel, where unambiguous): more accurate, and its time (BENCHMARKS.md) added to each frame's.").read_only(),
        d("model.visibility_fill", Flag(|s| &mut s.visibility_fill),
            "Give the pixels of each estimate that lose their right-view pixel to another pixel of the row matching it better (by census cost; the uniqueness constraint: an occlusion, or a foreground bled over one), the smaller disparity beside their run, the background's; and the columns the frame's edge hides from the right camera (a match outside the right image, or the row's first pixels where fewer than the losing run after them) the median of the pixels seen after them; all at confidence 0 (so that confidence_threshold > 0 leaves them invalid).").read_only(),
        d("device", Text(|s| &mut s.device), "Compute device; auto = CUDA if available, else CPU.")
            .read_only().choices(&["auto", "cpu", "cuda"]),
        d("online_learning.enabled", Flag(|s| &mut s.online_enabled),
            "Keep adapting the network to the incoming images (self-supervised); false = inference only."),
        d("online_learning.learning_rate", Real(|s| &mut s.online.learning_rate),
            "Optimiser learning rate for online adaptation.").float_range(0.0, 1e-2),
        d("online_learning.steps_per_swap", Count64(|s| &mut s.online.steps_per_swap),
            "Training steps between publishing updated weights to the inference model.").int_range(1, 10_000),
        d("online_learning.replay_capacity", Count(|s| &mut s.online.replay_capacity),
            "Replay buffer size in frames.").int_range(1, 10_000),
        d("online_learning.replay_capacity_mb", MiB(|s| &mut s.online.replay_capacity_bytes),
            "Replay buffer memory bound in MiB (whichever of frames / MiB is reached first).").int_range(1, 1_048_576),
        d("online_learning.smoothness_weight", Real(|s| &mut s.online.smoothness_weight),
            "Weight omega_s of the edge-aware disparity smoothness loss on the live stream.").float_range(0.0, 1.0),
        d("online_learning.hypothesis_weight", Real(|s| &mut s.online.loss.w_volume),
            "Weight of the hypothesis-level matching term added to the paper's loss (0 = the paper's loss alone); it keeps adaptation from collapsing on weakly textured scenes.").float_range(0.0, 10.0),
        d("online_learning.proxy_weight", Real(|s| &mut s.online.loss.w_proxy),
            "Weight of the proxy term: L1 distance to the confident disparities of the built-in semi-global matcher, computed once per frame admitted to the replay buffer (0 = the photometric loss alone).").float_range(0.0, 10.0),
        d("online_learning.label_fill", Real(|s| &mut s.online.label_fill),
            "The matcher's labels are filled along each row between two labels within this many pixels of each other, by their linear interpolation: textureless walls and planes, which no matcher labels and adaptation otherwise moves at will, get the surface around them (0 = the matcher's labels alone).").float_range(0.0, 16.0),
        d("online_learning.label_edge_margin", Real(|s| &mut s.online.label_edge_margin),
            "Labels whose match lies within this many pixels of the other view's edge are dropped, after the fills: there the network's cost volume is cut short, so it cannot fit them, and fitting them dragged the columns the frame's edge hides (0 = keep them).").float_range(0.0, 256.0),
        d("online_learning.label_segments", Real(|s| &mut s.online.label_segments),
            "Flat, uniformly coloured image segments (a textureless wall) whose labels lie, for at least this share of them, within 1 px of one constant disparity or plane get that surface at their unlabelled pixels near a label that agrees with it, in both views; the held-back frames the drift guard judges on keep the matcher's and the row fill's labels alone (0 = no segment fill).").float_range(0.0, 1.0),
        d("online_learning.anchor_weight", Real(|s| &mut s.online.loss.w_anchor),
            "Weight of the anchor term: L1 distance to the initial weights' own disparities at the pixels the matcher leaves unlabelled (occlusions, no texture), where adaptation has nothing to go by and otherwise drifts (0 = those pixels free).").float_range(0.0, 10.0),
        d("online_learning.max_depth_weight", Real(|s| &mut s.online.loss.w_m),
            "Weight of the paper's maximum-depth heuristic (mean disparity in pixels) during online learning; 0 by default: it drags regions that are ambiguous along the epipolar line to zero disparity.").float_range(0.0, 0.01),
        d("online_learning.batch_size", Count(|s| &mut s.online.batch_size),
            "Frames per training step, drawn from the replay buffer.").int_range(1, 16),
        d("online_learning.crop_height", Count(|s| &mut s.online.max_crop.0),
            "Height of the random training crop in pixels (frames smaller than the crop are used whole).").int_range(16, 4096),
        d("online_learning.crop_width", Count(|s| &mut s.online.max_crop.1),
            "Width of the random training crop in pixels (frames smaller than the crop are used whole).").int_range(16, 4096),
        d("online_learning.mode", Mode(|s| &mut s.online.mode),
            "full = each step trains the whole network; modular = each step trains one block (features, regularizer, stages or refinement) on the loss of its own output with the others frozen, the block drawn by a reward from the loss trend (MADNet's modular adaptation): cheaper steps.").choices(&["full", "modular"]),
        d("online_learning.freeze_features", Flag(|s| &mut s.online.freeze_features),
            "The steps leave the feature extractor as it is and train the cost volume's regularizer and the stages after it (in modular mode the features' block is never drawn): cheaper steps; adapted on one pair at a time, the pixels the matcher leaves unlabelled lost less, but on the stream benchmark it did a little worse than training the features."),
        d("online_learning.train_share", Real(|s| &mut s.train_share),
            "Share of wall time the trainer may compute (frame admission and steps); it rests in between so that inference keeps the rest of the cores' time. 1 = no limit.").float_range(0.01, 1.0),
        d("online_learning.inference_priority", Flag(|s| &mut s.inference_priority),
            "Inference first: while it falls behind its input (pairs superseded), the trainer cuts its share of wall time at each step, down to a part of train_share that keeps it learning, and takes it back as inference keeps up (train_share_effective, trainer_yields)."),
        d("online_learning.steps_per_frame", Count64(|s| &mut s.steps_per_frame),
            "Training steps between two frames the trainer takes from inference (the newest one; taking a frame costs about a step: the novelty gate's forward pass and the matcher's labels); at every step while the replay buffer holds fewer than 2 frames (a new scene), whose frames skip the gate.").int_range(1, 1000),
        d("online_learning.train_threads", Count(|s| &mut s.train_threads),
            "Intra-op threads of the trainer (LibTorch's OpenMP team is per calling thread) and of its matcher.").int_range(1, 256),
        d("online_learning.train_niceness", Int(|s| &mut s.train_niceness),
            "Scheduling niceness of the trainer thread (Linux, per thread): 19 = it computes only on the time inference and the node's other threads leave; 0 = as they do (fair shares of the cores).").read_only().int_range(0, 19),
        d("online_learning.novelty_gate", Flag(|s| &mut s.online.novelty_gate),
            "Store a frame in the replay buffer only if its loss is unusual versus the running statistics."),
        d("online_learning.rollback_factor", Real(|s| &mut s.online.rollback_factor),
            "Restore the last good weights when the loss exceeds this multiple of its running mean.").float_range(1.0, 100.0),
        d("online_learning.seed", Count64(|s| &mut s.online.seed),
            "Seed of the online learner's random draws (which replay frames a step takes, where it crops them, which block a modular step trains); a new value restarts the draws from it. Replays with the same seed repeat each other; other seeds measure the run-to-run spread.").int_range(0, i64::MAX),
        d("online_learning.validation_frames", Count(|s| &mut s.online.validation_frames),
            "Admitted frames held back from training (one in four) to validate the weights before they are published: weights that do worse on them than the published or the initial weights are discarded (the drift guard); 0 = publish without validation.").int_range(0, 64),
        d("online_learning.validation_tolerance", Real(|s| &mut s.online.validation_tolerance),
            "The drift guard discards weights whose mean error on the held-back frames exceeds (1 + this) x that of the published weights or of the initial ones.").float_range(0.0, 10.0),
        d("online_learning.validation_margin", Real(|s| &mut s.online.validation_margin),
            "The drift guard publishes weights only when their mean error on the held-back frames is below (1 - this) x the best published weights'; between that and the tolerance they go on training unpublished (trainer_validation_withheld); 0 = publish whatever the tolerance admits.").float_range(0.0, 0.5),
        d("online_learning.weight_average", Real(|s| &mut s.online.weight_average),
            "Decay of the moving average of the trained weights that the drift guard judges and inference gets: each step moves the average by (1 - this) toward the weights just trained, so that what one crop pulled one way and the next another cancels out; 0 = the trained weights themselves.").float_range(0.0, 0.99),
        d("online_learning.weight_average_max", Real(|s| &mut s.online.weight_average_max),
            "Ceiling of the average's decay as a scene's steps accumulate: at a scene's n-th step (over all its visits) the decay is n / (n + 1), the running mean of its weights since its start, kept between online_learning.weight_average and this, so that a scene trained long moves its published weights less per step; at or below online_learning.weight_average, that decay throughout.").float_range(0.0, 0.99),
        d("online_learning.weight_average_revisit_max", Real(|s| &mut s.online.weight_average_revisit_max),
            "Ceiling of the average's decay on a scene brought back from the scene memory (a revisit, or a scene of a restored checkpoint): its published weights hold what it learnt before, and each step of a revisit moves them by (1 - this) toward the weights just trained, so that the steps' noise does not undo it; at or below online_learning.weight_average_max, that ceiling.").float_range(0.0, 0.99),
        d("online_learning.warmup_steps", Count64(|s| &mut s.online.warmup_steps),
            "Steps over which the learning rate ramps up to online_learning.learning_rate after the optimiser starts (a new scene, a rollback): Adam's first updates move every weight by about the learning rate, whatever its gradient.").int_range(1, 1000),
        d("online_learning.recent_share", Real(|s| &mut s.online.recent_share),
            "Share of the training crops drawn from the newest frame in the replay buffer, the rest uniformly from all of it: more follows the current scene faster, less remembers more.").float_range(0.0, 1.0),
        d("online_learning.scene_memory", Count(|s| &mut s.online.scene_memory),
            "Scenes whose adapted weights are kept: a frame whose colour histograms are farther than online_learning.scene_threshold from the scene in view switches to the nearest remembered scene's weights, or starts a new scene from the initial weights (the least recently seen one forgotten when full); 0 = one set of weights adapted across all scenes.").int_range(0, 256),
        d("online_learning.scene_threshold", Real(|s| &mut s.online.scene_threshold),
            "Hellinger distance between the colour histograms of the left view beyond which a frame shows another scene (0 = identical, 1 = nothing in common).").float_range(0.0, 1.0),
        d("online_learning.scene_replay_mb", MiB(|s| &mut s.online.scene_replay_bytes),
            "MiB of replay frames kept for the remembered scenes not in view: a scene left keeps its replay buffer with its weights, and a revisit trains on those frames from its first step instead of on its first few new ones alone; beyond this, the scene keeping the most frames forgets its oldest first (0 = a scene's frames are forgotten when it is left); scene_replay_frames, scene_replay_mib and scene_replay_forgotten in /diagnostics say what is kept and what was forgotten.").int_range(0, 1_048_576),
        d("inference_threads", Int(|s| &mut s.inference_threads),
            "Intra-op threads of inference; 0 = one per core.").int_range(0, 256),
        d("min_disparity", Int(|s| &mut s.min_disparity),
            "Smallest disparity searched, in pixels (stereo_image_proc's min_disparity): the network searches min_disparity to min_disparity plus the cost volume's range, by moving the right view that many columns before inference and training; negative for rigs whose far points have negative disparity (converging cameras, a principal-point offset), positive to spend the range on near points. DisparityImage's min_disparity and max_disparity give the range searched.").read_only().int_range(-2048, 2048),
        d("approximate_sync", Flag(|s| &mut s.approximate_sync),
            "Pair left/right images whose stamps differ (see approximate_sync_tolerance_seconds); false = equal stamps only.").read_only(),
        d("approximate_sync_tolerance_seconds", Real(|s| &mut s.approximate_sync_tolerance_seconds),
            "With approximate_sync: maximum stamp difference; 0 = pair nearest stamps (like ApproximateTime).").read_only().float_range(0.0, 10.0),
        d("queue_size", Count(|s| &mut s.queue_size),
            "Per-input synchronizer queue length.").read_only().int_range(1, 1000),
        d("image_transport", Text(|s| &mut s.image_transport),
            "Image transport of the input images, as image_transport names it: raw = sensor_msgs/Image on the image topics; compressed = sensor_msgs/CompressedImage (JPEG or PNG) on `<image topic>/compressed`.").read_only().choices(&["raw", "compressed"]),
        d("publish_depth", Flag(|s| &mut s.output.publish_depth),
            "Publish a REP-118 depth image (32FC1, metres) on `depth`."),
        d("publish_confidence", Flag(|s| &mut s.output.publish_confidence),
            "Publish a per-pixel confidence image (32FC1, [0,1]) on `confidence`."),
        d("publish_point_cloud", Flag(|s| &mut s.output.publish_point_cloud),
            "Publish an organised XYZRGB point cloud (sensor_msgs/PointCloud2, metres, left optical frame, colour from the left image; points without depth are NaN) on `points2`, as stereo_image_proc's point_cloud_node."),
        d("point_cloud.max_range", Real(|s| &mut s.output.point_cloud_max_range),
            "Points farther than this many metres (along z) are NaN in `points2`; 0 = no limit.").float_range(0.0, 10_000.0),
        d("confidence_threshold", Real(|s| &mut s.output.confidence_threshold),
            "Set disparity to invalid where confidence is below this; 0 = dense output.").float_range(0.0, 1.0),
        d("checkpoint.dir", Text(|s| &mut s.checkpoint_dir),
            "Directory for checkpoints of the adapted weights (every remembered scene's, with scene memory), the newest resumed at start; empty disables checkpointing."),
        d("checkpoint.interval_s", Real(|s| &mut s.checkpoint_interval_s),
            "Seconds between checkpoints; 0 = only at shutdown.").float_range(0.0, 86_400.0),
        d("use_sim_time", Node(|| ParamValue::Bool(false)), "Use /clock as the node clock (bag replay with --clock)."),
        d("qos.subscription.reliability", Node(|| Str("best_effort".into())),
            "Reliability of the image and camera_info subscriptions (SensorDataQoS default).")
            .read_only().choices(&["best_effort", "reliable"]),
        d("qos.subscription.depth", Node(|| Integer(5)), "History depth of the subscriptions.").read_only().int_range(1, 1000),
        d("qos.publisher.reliability", Node(|| Str("reliable".into())), "Reliability of the output publishers.")
            .read_only().choices(&["best_effort", "reliable"]),
        d("qos.publisher.depth", Node(|| Integer(1)), "History depth of the output publishers.").read_only().int_range(1, 1000),
        d("qos.publisher.durability", Node(|| Str("volatile".into())), "Durability of the output publishers.")
            .read_only().choices(&["volatile", "transient_local"]),
    ]
}
