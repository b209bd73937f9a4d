//! The live node's frame processing: an inference thread and a trainer thread around the shared
//! frame code.
//!
//! - Receiving never blocks on the model: `submit` puts the pair in a one-slot hand-off where the
//!   newest pair wins (the replaced one is counted as superseded).
//! - The inference thread owns its model and never waits for the trainer: new weights arrive in a
//!   second slot and are copied in between two frames, so no lock is held during a forward pass.
//! - The trainer thread owns the online learner (replay buffer, collapse guard) and runs while
//!   `online_learning.enabled` is true; toggling it takes effect before the next step. A panic or a
//!   non-finite loss in a step is caught, counted and rolled back; inference goes on.
//! - Checkpoints every `checkpoint.interval_s` and at shutdown, atomically; on start the newest
//!   valid checkpoint of `checkpoint.dir` is resumed, with scene memory every remembered scene
//!   ([`LiveBackend::start_resumed`]).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use sssmnet::online::OnlineLearner;
use sssmnet::scene_checkpoint::SavedScene;
use sssmnet::scene_memory::{MemoryCounters, SceneDescriptor};
use sssmnet::Model;
use sssmnet_msgs::diagnostic_msgs::KeyValue;
use sssmnet_msgs::sensor_msgs::{CameraInfo, Image};

use super::budget::{set_thread_niceness, use_intra_op_threads, BudgetMeter, RATE_WINDOW};
pub use super::checkpoints::{resume_from_checkpoints, Resumed};
use super::frame::{infer, prepare, PreparedFrame};
use super::health::{health, HealthInputs, HealthPrev};
pub use super::health::{weights_finite, SUPERSEDED_WARN_SHARE, TRAINER_STALL_S};
use super::scene_weights::SceneWeights;
use super::settings::PipelineSettings;
use super::thread_cpu::{CpuWindow, ROLES};
use super::trainer_thread::trainer_loop;
use crate::drops::{DropCounters, DropReason};
use crate::params::ParamValue;
use crate::ros::backend::{FrameOutput, StereoBackend};
use crate::sync::SyncedPair;

type Pair = SyncedPair<Image, CameraInfo>;

/// Outputs waiting for the publisher, and frames waiting for the trainer, are bounded.
const OUTPUT_QUEUE: usize = 4;
pub(crate) const TRAIN_QUEUE: usize = 4;
const LATENCY_WINDOW: usize = 200;
/// The trainer thread's name (`replay --realtime` reports CPU time by the threads' names).
pub const TRAINER_THREAD: &str = "sssmnet-trainer";
/// The inference thread's name.
pub const INFERENCE_THREAD: &str = "sssmnet-inference";

pub(super) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicking holder leaves the data usable (plain values): keep going rather than cascade.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

#[derive(Debug, Default, Clone)]
pub(super) struct Stats {
    pub(super) latencies_ms: VecDeque<f64>,
    pub(super) frames_out: u64,
    /// Pairs lost after the synchronizer: superseded in the hand-off, or not convertible.
    pub(super) drops: DropCounters,
    pub(super) dropped_outputs: u64,
    pub(super) train_frames_dropped: u64,
    pub(super) train_frames_non_finite: u64,
    pub(super) inference_errors: u64,
    pub(super) steps: u64,
    pub(super) last_loss: f64,
    pub(super) loss_mean: f64,
    pub(super) rollbacks: u64,
    /// Weights the drift guard discarded, its last ratio, and the frames it holds back.
    pub(super) validation_rejections: u64,
    pub(super) validation_withheld: u64,
    pub(super) validation_ratio: f64,
    pub(super) validation_frames: usize,
    pub(super) trainer_panics: u64,
    /// Steps and offered frames that failed with an error (each logged); the trainer went on.
    pub(super) trainer_errors: u64,
    pub(super) swaps: u64,
    pub(super) buffer_frames: usize,
    pub(super) buffer_bytes: usize,
    pub(super) train_frames_too_small: u64,
    pub(super) proxy_label_density: f64,
    pub(super) proxy_label_errors: u64,
    pub(super) last_checkpoint: String,
    pub(super) last_checkpoint_error: String,
    /// The last checkpoint attempt failed (cleared by the next success).
    pub(super) checkpoint_failing: bool,
    pub(super) checkpoint_failures: u64,
    /// Swaps refused because the trainer's weights were not finite.
    pub(super) weight_swaps_refused: u64,
    /// Input pixels that were not finite, replaced before inference.
    pub(super) input_pixels_non_finite: u64,
    /// When the trainer last took a step (or was enabled), and frames handed to it since.
    pub(super) last_step_at: Option<Instant>,
    pub(super) frames_since_step: u64,
    /// The trainer's compute and steps over the last [`super::budget::RATE_WINDOW`].
    pub(super) budget: BudgetMeter,
    /// The share the trainer rests by (below `train_share` while it yields to inference), and
    /// the steps after which it cut it.
    pub(super) train_share_effective: f64,
    pub(super) trainer_yields: u64,
    /// The trainer thread's niceness in force (0 where setting it failed).
    pub(super) train_niceness: i64,
    /// The block the last step trained (`full` outside modular mode).
    pub(super) last_block: &'static str,
    /// The scene memory: the scene in view, its changes, and the scenes remembered.
    pub(super) scene: u64,
    pub(super) scenes: MemoryCounters,
    pub(super) scenes_remembered: usize,
    /// Replay frames kept for the remembered scenes not in view, and their bytes.
    pub(super) parked_frames: usize,
    pub(super) parked_bytes: usize,
    /// Of those, forgotten to keep within `online_learning.scene_replay_mb`.
    pub(super) parked_forgotten: u64,
    /// Scenes a checkpoint brought back at start.
    pub(super) scenes_resumed: usize,
    /// Scene changes inference made before the trainer's handover (super::scene_weights).
    pub(super) scene_switches_ahead: u64,
    /// Running means of the trainer's time per admission of a frame and per step.
    pub(super) admission_ms: f64,
    pub(super) step_ms: f64,
}

/// Weights the trainer hands to inference, and the number and appearance of the scene they were
/// adapted to (None: any scene, as without scene memory).
pub(super) struct Handover {
    pub(super) weights: Model,
    pub(super) scene: Option<(u64, SceneDescriptor)>,
}

pub(super) struct Shared {
    pub(super) input: Mutex<Option<Pair>>,
    pub(super) input_cv: Condvar,
    pub(super) outputs: Mutex<VecDeque<FrameOutput>>,
    pub(super) new_weights: Mutex<Option<Handover>>,
    pub(super) train_frames: Mutex<VecDeque<PreparedFrame>>,
    pub(super) train_cv: Condvar,
    pub(super) enabled: AtomicBool,
    pub(super) shutdown: AtomicBool,
    /// The parameters as last applied; `online_version` counts changes of `online`.
    pub(super) settings: Mutex<PipelineSettings>,
    pub(super) online_version: AtomicU64,
    pub(super) stats: Mutex<Stats>,
    /// False once the trainer thread has ended (it ends only at shutdown, unless it died).
    pub(super) trainer_alive: AtomicBool,
    pub(super) faults: Mutex<Vec<Fault>>,
    /// The counters at the previous health report, for "since the last report".
    pub(super) health_prev: Mutex<HealthPrev>,
    /// What the trainer thread is doing and since when, for the shutdown's log.
    pub(super) trainer_doing: Mutex<(&'static str, Instant)>,
}

/// How long shutdown waits for the trainer's current admission or step and its final checkpoint.
pub const SHUTDOWN_DEADLINE: Duration = Duration::from_secs(20);

/// Faults the fault-injection tests provoke inside the pipeline's threads (not for production
/// use; each is taken once, by the next training step or weight swap).
#[doc(hidden)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// The next training step panics.
    TrainerPanic,
    /// The next training step fails with an error.
    TrainerError,
    /// The trainer's weights turn NaN before its next step (a diverged update).
    NanTrainerWeights,
    /// The next weights handed to inference are NaN.
    NanSwapWeights,
    /// The next training step takes a minute longer (a step on a starved CPU).
    SlowStep,
}

/// The node's [`StereoBackend`]: threads start in [`LiveBackend::start`] and stop on drop or
/// [`LiveBackend::shutdown`] (which writes the final checkpoint).
pub struct LiveBackend {
    shared: Arc<Shared>,
    threads: Mutex<Vec<JoinHandle<()>>>,
    /// The cores each role of thread used, for `/diagnostics`.
    cpu: Mutex<CpuWindow>,
}

impl LiveBackend {
    /// Starts the inference and trainer threads from `model`.
    pub fn start(model: Model, settings: &PipelineSettings) -> anyhow::Result<Self> {
        Self::start_resumed(model, settings, Vec::new())
    }

    /// [`LiveBackend::start`] remembering the `scenes` of a checkpoint (least recently seen
    /// first; `resume_from_checkpoints`): inference begins with the weights of the scene that was
    /// in view and changes to another remembered scene's on its first frame, the trainer recalls
    /// them, and a new scene starts from `model`. Without scene memory they are ignored.
    pub fn start_resumed(
        mut model: Model,
        settings: &PipelineSettings,
        scenes: Vec<SavedScene>,
    ) -> anyhow::Result<Self> {
        let shared = Arc::new(Shared {
            input: Mutex::new(None),
            input_cv: Condvar::new(),
            outputs: Mutex::new(VecDeque::new()),
            new_weights: Mutex::new(None),
            train_frames: Mutex::new(VecDeque::new()),
            train_cv: Condvar::new(),
            enabled: AtomicBool::new(settings.online_enabled),
            shutdown: AtomicBool::new(false),
            settings: Mutex::new(settings.clone()),
            online_version: AtomicU64::new(0),
            stats: Mutex::new(Stats {
                last_loss: f64::NAN,
                loss_mean: f64::NAN,
                last_block: settings.online.mode.as_str(),
                admission_ms: f64::NAN,
                step_ms: f64::NAN,
                train_share_effective: settings.train_share,
                ..Default::default()
            }),
            trainer_alive: AtomicBool::new(true),
            faults: Mutex::new(Vec::new()),
            health_prev: Mutex::new(HealthPrev::default()),
            trainer_doing: Mutex::new(("starting", Instant::now())),
        });
        let mut learner = OnlineLearner::new(&model, settings.online_config())?;
        let initial = model.duplicate()?;
        let capacity = settings.online.scene_memory;
        let mut remembered = SceneWeights::default();
        if capacity > 0 && !scenes.is_empty() {
            learner.restore_scenes(&scenes)?;
            // What the memory kept: a checkpoint of more scenes than it holds gives the most recent.
            let mut st = lock(&shared.stats);
            st.scenes_resumed = learner.counters.scenes_remembered;
            st.scenes_remembered = learner.counters.scenes_remembered;
            drop(st);
            // The scene in view last, so that its weights are the ones in use.
            let (in_view, parked): (Vec<SavedScene>, Vec<SavedScene>) = scenes.into_iter().partition(|s| s.in_view);
            for s in parked.into_iter().chain(in_view) {
                if s.in_view {
                    model.copy_weights_from(&s.weights)?;
                }
                remembered.store(s.id, s.key, s.weights, capacity);
            }
        }
        let s1 = shared.clone();
        let inference = std::thread::Builder::new()
            .name(INFERENCE_THREAD.into())
            .spawn(move || inference_loop(&s1, model, initial, remembered))?;
        let s2 = shared.clone();
        let trainer = std::thread::Builder::new().name(TRAINER_THREAD.into()).spawn(move || {
            // Whatever ends the thread (a panic outside the guarded calls included) is reported.
            struct Alive<'a>(&'a AtomicBool);
            impl Drop for Alive<'_> {
                fn drop(&mut self) {
                    self.0.store(false, Ordering::SeqCst);
                }
            }
            let _alive = Alive(&s2.trainer_alive);
            let niceness = lock(&s2.settings).train_niceness;
            let in_force = match set_thread_niceness(niceness) {
                Ok(n) => n,
                Err(e) => {
                    log::warn!(
                        "online_learning.train_niceness {niceness}: not set ({e}); the trainer competes with inference"
                    );
                    0
                }
            };
            lock(&s2.stats).train_niceness = in_force;
            trainer_loop(&s2, learner)
        })?;
        Ok(Self { shared, threads: Mutex::new(vec![inference, trainer]), cpu: Mutex::new(CpuWindow::new(RATE_WINDOW)) })
    }

    /// Stops both threads; the trainer writes its final checkpoint first. Waits at most
    /// [`SHUTDOWN_DEADLINE`].
    pub fn shutdown(&self) {
        self.shutdown_within(SHUTDOWN_DEADLINE);
    }

    /// [`LiveBackend::shutdown`], waiting at most `deadline` and logging what it waits for. False
    /// when a thread was still running then: it is left behind (the caller should end the
    /// process), and the trainer's final checkpoint may be missing; the last periodic one stands.
    pub fn shutdown_within(&self, deadline: Duration) -> bool {
        self.stop();
        let mut threads = lock(&self.threads);
        if threads.is_empty() {
            return true;
        }
        let t0 = Instant::now();
        let mut report = t0 + Duration::from_secs(2);
        while threads.iter().any(|t| !t.is_finished()) {
            if t0.elapsed() >= deadline {
                log::error!(
                    "shutdown: gave up after {:.1} s waiting for {}; the final checkpoint is not written (last: `{}`)",
                    t0.elapsed().as_secs_f64(),
                    self.waiting_for(&threads),
                    lock(&self.shared.stats).last_checkpoint
                );
                threads.clear(); // detached
                return false;
            }
            if Instant::now() >= report {
                log::info!("shutdown: waiting for {}", self.waiting_for(&threads));
                report += Duration::from_secs(2);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        threads.drain(..).for_each(|t| drop(t.join()));
        log::info!("shutdown: pipeline stopped in {:.1} s", t0.elapsed().as_secs_f64());
        true
    }

    /// The threads still running, the trainer with what it is doing.
    fn waiting_for(&self, threads: &[JoinHandle<()>]) -> String {
        let running = threads.iter().filter(|t| !t.is_finished());
        let names: Vec<String> = running
            .map(|t| match t.thread().name() {
                Some(TRAINER_THREAD) => {
                    let (what, since) = *lock(&self.shared.trainer_doing);
                    format!("the trainer ({what}, {:.1} s)", since.elapsed().as_secs_f64())
                }
                name => format!("the {} thread", name.unwrap_or("unnamed")),
            })
            .collect();
        names.join(" and ")
    }

    /// Trainer steps taken so far.
    pub fn trainer_steps(&self) -> u64 {
        lock(&self.shared.stats).steps
    }

    pub fn rollbacks(&self) -> u64 {
        lock(&self.shared.stats).rollbacks
    }

    pub fn frames_out(&self) -> u64 {
        lock(&self.shared.stats).frames_out
    }

    pub fn superseded(&self) -> u64 {
        lock(&self.shared.stats).drops.get(DropReason::Superseded)
    }

    /// Pairs submitted so far that are done with: published, dropped or failed in inference.
    pub fn pairs_done(&self) -> u64 {
        let st = lock(&self.shared.stats);
        st.frames_out + st.drops.total() + st.inference_errors
    }

    /// Provokes `fault` in the pipeline's threads (fault-injection tests).
    #[doc(hidden)]
    pub fn inject(&self, fault: Fault) {
        lock(&self.shared.faults).push(fault);
        self.shared.train_cv.notify_all();
    }

    /// Whether an injected fault has not been taken yet.
    #[doc(hidden)]
    pub fn fault_pending(&self, fault: Fault) -> bool {
        lock(&self.shared.faults).contains(&fault)
    }
}

pub(super) fn take_fault(shared: &Shared, fault: Fault) -> bool {
    let mut faults = lock(&shared.faults);
    match faults.iter().position(|f| *f == fault) {
        Some(i) => {
            faults.remove(i);
            true
        }
        None => false,
    }
}

impl Drop for LiveBackend {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn inference_loop(shared: &Shared, mut model: Model, initial: Model, mut scenes: SceneWeights) {
    while !shared.shutdown.load(Ordering::SeqCst) {
        let pair = {
            let mut slot = lock(&shared.input);
            while slot.is_none() && !shared.shutdown.load(Ordering::SeqCst) {
                slot = shared
                    .input_cv
                    .wait_timeout(slot, Duration::from_millis(100))
                    .map(|r| r.0)
                    .unwrap_or_else(|e| e.into_inner().0);
            }
            match slot.take() {
                Some(p) => p,
                None => break,
            }
        };
        // Before the first kernel of the iteration (the weight copy is one).
        let (options, threads, scene_threshold, scene_memory, min_disparity) = {
            let s = lock(&shared.settings);
            (s.output, s.inference_threads, s.online.scene_threshold, s.online.scene_memory, s.min_disparity)
        };
        use_intra_op_threads(threads);
        if let Some(h) = lock(&shared.new_weights).take() {
            // Weights that are not finite would blank every output until the next swap.
            if !weights_finite(&h.weights) {
                log::error!("weight swap refused: the trainer's weights are not finite; inference keeps its weights");
                lock(&shared.stats).weight_swaps_refused += 1;
            } else if let Err(e) = model.copy_weights_from(&h.weights) {
                log::error!("weight swap failed: {e}");
            } else {
                scenes.handed_over(h.scene, h.weights, scene_memory);
            }
        }
        let t = Instant::now();
        let mut frame = match prepare(&pair, min_disparity) {
            Ok(f) => f,
            Err(e) => {
                log::warn!("frame at {} ns dropped: {e}", pair.stamp_ns);
                lock(&shared.stats).drops.add(e.drop_reason(), 1);
                continue;
            }
        };
        if frame.non_finite_pixels > 0 {
            lock(&shared.stats).input_pixels_non_finite += frame.non_finite_pixels as u64;
        }
        // The left view's appearance, once per frame, where the scene memory needs it: to choose
        // the weights here, and for the trainer.
        if scene_memory > 0 && (shared.enabled.load(Ordering::SeqCst) || scenes.in_use()) {
            frame.scene = Some(SceneDescriptor::of_rgb(&frame.left));
        }
        // Weights adapted to one scene are not used on another (super::scene_weights).
        let switched =
            frame.scene.as_ref().map_or(Ok(false), |d| scenes.switch(d, scene_threshold, &mut model, &initial));
        match switched {
            Ok(true) => lock(&shared.stats).scene_switches_ahead += 1,
            Ok(false) => {}
            Err(e) => log::error!("changing weights for another scene failed: {e}"),
        }
        match infer(&model, &frame, &options) {
            Ok(result) => {
                let ms = t.elapsed().as_secs_f64() * 1e3;
                let m = result.messages;
                let mut outputs = lock(&shared.outputs);
                if outputs.len() >= OUTPUT_QUEUE {
                    outputs.pop_front();
                    lock(&shared.stats).dropped_outputs += 1;
                }
                outputs.push_back(FrameOutput {
                    disparity: m.disparity,
                    depth: m.depth,
                    confidence: m.confidence,
                    points: m.points,
                });
                drop(outputs);
                let mut st = lock(&shared.stats);
                st.frames_out += 1;
                st.latencies_ms.push_back(ms);
                if st.latencies_ms.len() > LATENCY_WINDOW {
                    st.latencies_ms.pop_front();
                }
            }
            Err(e) => {
                log::error!("inference failed at {} ns: {e}", frame.stamp_ns);
                lock(&shared.stats).inference_errors += 1;
                continue;
            }
        }
        // A frame with non-finite pixels (32FC1 input is passed through unclamped) has no finite
        // loss: in the replay buffer it would make every step that draws it roll back, for as long
        // as it stays there. It is inferred and published, never trained on.
        let trainable = || frame.non_finite_pixels == 0;
        if shared.enabled.load(Ordering::SeqCst) && !trainable() {
            lock(&shared.stats).train_frames_non_finite += 1;
        } else if shared.enabled.load(Ordering::SeqCst) {
            let mut q = lock(&shared.train_frames);
            if q.len() >= TRAIN_QUEUE {
                q.pop_front();
                lock(&shared.stats).train_frames_dropped += 1;
            }
            q.push_back(frame);
            drop(q);
            let mut st = lock(&shared.stats);
            st.frames_since_step += 1;
            st.last_step_at.get_or_insert_with(Instant::now);
            drop(st);
            shared.train_cv.notify_all();
        }
    }
}

/// Bytes in MiB, as `/diagnostics` reports memory (and the virtual trainer's summary, which
/// repeats its names).
pub(crate) fn mib(bytes: usize) -> f64 {
    bytes as f64 / (1 << 20) as f64
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

impl StereoBackend for LiveBackend {
    fn stop(&self) {
        self.shared.shutdown.store(true, Ordering::SeqCst);
        self.shared.input_cv.notify_all();
        self.shared.train_cv.notify_all();
    }

    fn submit(&self, pair: Pair) {
        let replaced = lock(&self.shared.input).replace(pair).is_some();
        if replaced {
            lock(&self.shared.stats).drops.add(DropReason::Superseded, 1);
        }
        self.shared.input_cv.notify_one();
    }

    fn try_next_output(&self) -> Option<FrameOutput> {
        lock(&self.shared.outputs).pop_front()
    }

    fn on_parameter_changed(&self, name: &str, value: &ParamValue) {
        let s = &self.shared;
        let mut settings = lock(&s.settings);
        if !settings.apply(name, value) {
            return;
        }
        if name == "online_learning.enabled" {
            s.enabled.store(settings.online_enabled, Ordering::SeqCst);
            // A pause is not a stall: the time without a step counts from the resume.
            let mut st = lock(&s.stats);
            st.last_step_at = None;
            st.frames_since_step = 0;
            drop(st);
            s.train_cv.notify_all();
        } else if name.starts_with("online_learning.") {
            s.online_version.fetch_add(1, Ordering::SeqCst);
        }
    }

    fn diagnostics(&self) -> Vec<KeyValue> {
        let st = lock(&self.shared.stats).clone();
        let settings = lock(&self.shared.settings).clone();
        let (share_measured, steps_per_s) = st.budget.rates();
        let mut lat: Vec<f64> = st.latencies_ms.iter().copied().collect();
        lat.sort_by(|a, b| a.total_cmp(b));
        let kv = |k: &str, v: String| KeyValue { key: k.to_string(), value: v };
        let mut values = vec![
            kv("inference_latency_median_ms", format!("{:.1}", percentile(&lat, 0.5))),
            kv("inference_latency_p99_ms", format!("{:.1}", percentile(&lat, 0.99))),
            kv("frames_out", st.frames_out.to_string()),
        ];
        // Only the reasons that arise after the synchronizer (its own are the node's `drops_*`).
        let after_sync = st.drops.iter().filter(|(r, _)| !r.arises_in_synchronizer());
        values.extend(after_sync.map(|(r, n)| kv(&format!("dropped_{r}"), n.to_string())));
        values.extend([
            kv("dropped_outputs_unpublished", st.dropped_outputs.to_string()),
            kv("inference_errors", st.inference_errors.to_string()),
            kv("online_learning_enabled", self.shared.enabled.load(Ordering::SeqCst).to_string()),
            kv("trainer_steps", st.steps.to_string()),
            kv("trainer_loss", format!("{:.5}", st.last_loss)),
            kv("trainer_loss_mean", format!("{:.5}", st.loss_mean)),
            kv("trainer_rollbacks", st.rollbacks.to_string()),
            kv("trainer_validation_frames", st.validation_frames.to_string()),
            kv("trainer_validation_rejections", st.validation_rejections.to_string()),
            kv("trainer_validation_withheld", st.validation_withheld.to_string()),
            kv("trainer_validation_ratio", format!("{:.4}", st.validation_ratio)),
            kv("trainer_panics", st.trainer_panics.to_string()),
            kv("trainer_errors", st.trainer_errors.to_string()),
            kv("weight_swaps", st.swaps.to_string()),
            kv("train_frames_dropped", st.train_frames_dropped.to_string()),
            kv("train_frames_non_finite", st.train_frames_non_finite.to_string()),
            kv("replay_buffer_frames", st.buffer_frames.to_string()),
            kv("replay_buffer_mib", format!("{:.1}", mib(st.buffer_bytes))),
            kv("scene_replay_frames", st.parked_frames.to_string()),
            kv("scene_replay_mib", format!("{:.1}", mib(st.parked_bytes))),
            kv("scene_replay_forgotten", st.parked_forgotten.to_string()),
            kv("train_frames_too_small", st.train_frames_too_small.to_string()),
            kv("online_learning_mode", settings.online.mode.as_str().to_string()),
            kv("online_learning_freeze_features", settings.online.freeze_features.to_string()),
            kv("online_learning_weight_average", settings.online.weight_average.to_string()),
            kv("online_learning_weight_average_max", settings.online.weight_average_max.to_string()),
            kv("online_learning_weight_average_revisit_max", settings.online.weight_average_revisit_max.to_string()),
            kv("trainer_block", st.last_block.to_string()),
            kv("scene", st.scene.to_string()),
            kv("scenes_remembered", st.scenes_remembered.to_string()),
            kv("scenes_resumed", st.scenes_resumed.to_string()),
            kv("scene_changes", st.scenes.switches.to_string()),
            kv("scene_recalls", st.scenes.recalls.to_string()),
            kv("scenes_forgotten", st.scenes.forgotten.to_string()),
            kv("inference_scene_switches_ahead", st.scene_switches_ahead.to_string()),
            kv("train_share", settings.train_share.to_string()),
            kv("inference_priority", settings.inference_priority.to_string()),
            kv("train_share_effective", format!("{:.3}", st.train_share_effective)),
            kv("trainer_yields", st.trainer_yields.to_string()),
            kv("train_share_measured", format!("{share_measured:.3}")),
            kv("trainer_steps_per_s", format!("{steps_per_s:.3}")),
            kv("trainer_admission_ms", format!("{:.1}", st.admission_ms)),
            kv("trainer_step_ms", format!("{:.1}", st.step_ms)),
            kv("train_threads", settings.train_threads.to_string()),
            kv("train_niceness", st.train_niceness.to_string()),
            kv("inference_threads", settings.inference_threads.to_string()),
            kv("proxy_weight", settings.online.loss.w_proxy.to_string()),
            kv("anchor_weight", settings.online.loss.w_anchor.to_string()),
            kv("label_fill", settings.online.label_fill.to_string()),
            kv("label_segments", settings.online.label_segments.to_string()),
            kv("label_edge_margin", settings.online.label_edge_margin.to_string()),
            kv("proxy_label_density", format!("{:.3}", st.proxy_label_density)),
            kv("proxy_label_errors", st.proxy_label_errors.to_string()),
            kv("last_checkpoint", st.last_checkpoint),
            kv("last_checkpoint_error", st.last_checkpoint_error),
            kv("checkpoint_failures", st.checkpoint_failures.to_string()),
            kv("weight_swaps_refused", st.weight_swaps_refused.to_string()),
            kv("input_pixels_non_finite", st.input_pixels_non_finite.to_string()),
            kv("trainer_alive", self.shared.trainer_alive.load(Ordering::SeqCst).to_string()),
        ]);
        // Empty in the first second: a rate needs two samples.
        let cores = lock(&self.cpu).cores();
        values.extend(
            ROLES
                .iter()
                .map(|r| kv(&format!("cpu_cores_{r}"), cores.get(*r).map_or(String::new(), |c| format!("{c:.2}")))),
        );
        values
    }

    fn drops(&self) -> DropCounters {
        lock(&self.shared.stats).drops
    }

    fn health(&self) -> Vec<(u8, String)> {
        let st = lock(&self.shared.stats).clone();
        let mut prev = lock(&self.shared.health_prev);
        let now = HealthPrev {
            rollbacks: st.rollbacks,
            panics: st.trainer_panics,
            errors: st.trainer_errors,
            swaps_refused: st.weight_swaps_refused,
            non_finite_frames: st.train_frames_non_finite,
        };
        let enabled = self.shared.enabled.load(Ordering::SeqCst);
        let inputs = HealthInputs {
            online_enabled: enabled,
            trainer_alive: self.shared.trainer_alive.load(Ordering::SeqCst),
            shutting_down: self.shared.shutdown.load(Ordering::SeqCst),
            new_panics: now.panics.saturating_sub(prev.panics),
            new_errors: now.errors.saturating_sub(prev.errors),
            new_rollbacks: now.rollbacks.saturating_sub(prev.rollbacks),
            new_swaps_refused: now.swaps_refused.saturating_sub(prev.swaps_refused),
            new_non_finite_frames: now.non_finite_frames.saturating_sub(prev.non_finite_frames),
            checkpoint_failing: st.checkpoint_failing,
            last_checkpoint_error: st.last_checkpoint_error.clone(),
            stalled_for_s: (st.frames_since_step > 0)
                .then(|| st.last_step_at.map(|t| t.elapsed().as_secs_f64()))
                .flatten(),
        };
        *prev = now;
        health(&inputs)
    }
}
