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
//!   valid checkpoint of `checkpoint.dir` is resumed.

use std::collections::VecDeque;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use sssmnet::online::{OnlineLearner, StepOutcome};
use sssmnet::Model;
use sssmnet_msgs::diagnostic_msgs::KeyValue;
use sssmnet_msgs::sensor_msgs::{CameraInfo, Image};

use super::checkpoints;
pub use super::checkpoints::resume_from_checkpoints;
use super::frame::{infer, prepare, PreparedFrame};
use super::settings::PipelineSettings;
use crate::drops::{DropCounters, DropReason};
use crate::params::ParamValue;
use crate::ros::backend::{FrameOutput, StereoBackend};
use crate::sync::SyncedPair;

type Pair = SyncedPair<Image, CameraInfo>;

/// Outputs waiting for the publisher, and frames waiting for the trainer, are bounded.
const OUTPUT_QUEUE: usize = 4;
const TRAIN_QUEUE: usize = 4;
const LATENCY_WINDOW: usize = 200;

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicking holder leaves the data usable (plain values): keep going rather than cascade.
    m.lock().unwrap_or_else(|e| e.into_inner())
}

#[derive(Debug, Default, Clone)]
struct Stats {
    latencies_ms: VecDeque<f64>,
    frames_out: u64,
    /// Pairs lost after the synchronizer: superseded in the hand-off, or not convertible.
    drops: DropCounters,
    dropped_outputs: u64,
    train_frames_dropped: u64,
    train_frames_non_finite: u64,
    inference_errors: u64,
    steps: u64,
    last_loss: f64,
    loss_mean: f64,
    rollbacks: u64,
    trainer_panics: u64,
    swaps: u64,
    buffer_frames: usize,
    buffer_bytes: usize,
    train_frames_too_small: u64,
    proxy_label_density: f64,
    proxy_label_errors: u64,
    last_checkpoint: String,
    last_checkpoint_error: String,
    /// The last checkpoint attempt failed (cleared by the next success).
    checkpoint_failing: bool,
    checkpoint_failures: u64,
    /// Swaps refused because the trainer's weights were not finite.
    weight_swaps_refused: u64,
    /// Input pixels that were not finite, replaced before inference.
    input_pixels_non_finite: u64,
    /// When the trainer last took a step (or was enabled), and frames handed to it since.
    last_step_at: Option<Instant>,
    frames_since_step: u64,
}

struct Shared {
    input: Mutex<Option<Pair>>,
    input_cv: Condvar,
    outputs: Mutex<VecDeque<FrameOutput>>,
    new_weights: Mutex<Option<Model>>,
    train_frames: Mutex<VecDeque<PreparedFrame>>,
    train_cv: Condvar,
    enabled: AtomicBool,
    shutdown: AtomicBool,
    /// The parameters as last applied; `online_version` counts changes of `online`.
    settings: Mutex<PipelineSettings>,
    online_version: AtomicU64,
    stats: Mutex<Stats>,
    /// False once the trainer thread has ended (it ends only at shutdown, unless it died).
    trainer_alive: AtomicBool,
    faults: Mutex<Vec<Fault>>,
    /// The counters at the previous health report, for "since the last report".
    health_prev: Mutex<HealthPrev>,
}

#[derive(Debug, Default, Clone, Copy)]
struct HealthPrev {
    rollbacks: u64,
    panics: u64,
    swaps_refused: u64,
    non_finite_frames: u64,
}

/// Faults the fault-injection tests provoke inside the pipeline's threads (not for production
/// use; each is taken once, by the next training step or weight swap).
#[doc(hidden)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// The next training step panics.
    TrainerPanic,
    /// The trainer's weights turn NaN before its next step (a diverged update).
    NanTrainerWeights,
    /// The next weights handed to inference are NaN.
    NanSwapWeights,
}

/// No training step for this long, while frames are being handed to the trainer, is a stall.
pub const TRAINER_STALL_S: f64 = 120.0;
/// More than this share of the pairs of a report period superseded is reported as a warning.
pub const SUPERSEDED_WARN_SHARE: f64 = 0.5;

/// Whether every weight of `model` is finite.
pub fn weights_finite(model: &Model) -> bool {
    tch::no_grad(|| model.vs.variables().values().all(|t| t.isfinite().all().int64_value(&[]) != 0))
}

/// The facts the health of the pipeline is judged on.
#[derive(Debug, Clone, Default)]
pub struct HealthInputs {
    pub online_enabled: bool,
    pub trainer_alive: bool,
    pub shutting_down: bool,
    pub new_panics: u64,
    pub new_rollbacks: u64,
    pub new_swaps_refused: u64,
    pub new_non_finite_frames: u64,
    pub checkpoint_failing: bool,
    pub last_checkpoint_error: String,
    /// Seconds since the last step (or since learning was enabled), with frames waiting for it.
    pub stalled_for_s: Option<f64>,
}

/// Levels as diagnostic_updater users read them: ERROR when something the operator relies on has
/// stopped (online learning dead, adapted weights not being saved), WARN when the pipeline
/// recovered from a fault or runs degraded, nothing when all is well.
pub fn health(h: &HealthInputs) -> Vec<(u8, String)> {
    use sssmnet_msgs::diagnostic_msgs::DiagnosticStatus as D;
    let mut out = Vec::new();
    if h.online_enabled && !h.trainer_alive && !h.shutting_down {
        out.push((D::ERROR, "online learning stopped: the trainer thread ended".to_string()));
    }
    if h.checkpoint_failing {
        out.push((D::ERROR, format!("checkpoint failed: {}", h.last_checkpoint_error)));
    }
    if h.new_panics > 0 {
        out.push((D::WARN, format!("trainer panicked {} time(s) since the last report (step skipped)", h.new_panics)));
    }
    if h.new_swaps_refused > 0 {
        out.push((
            D::WARN,
            format!("{} weight swap(s) refused: the trainer's weights were not finite", h.new_swaps_refused),
        ));
    }
    if h.new_rollbacks > 0 {
        out.push((
            D::WARN,
            format!(
                "trainer rolled back {} time(s) since the last report (loss spiked or not finite)",
                h.new_rollbacks
            ),
        ));
    }
    if h.new_non_finite_frames > 0 {
        out.push((
            D::WARN,
            format!(
                "{} frame(s) with non-finite pixels since the last report (not trained on)",
                h.new_non_finite_frames
            ),
        ));
    }
    if let Some(s) = h.stalled_for_s.filter(|s| h.online_enabled && *s >= TRAINER_STALL_S) {
        out.push((D::WARN, format!("online learning enabled but no training step for {s:.0} s")));
    }
    out
}

/// The node's [`StereoBackend`]: threads start in [`LiveBackend::start`] and stop on drop or
/// [`LiveBackend::shutdown`] (which writes the final checkpoint).
pub struct LiveBackend {
    shared: Arc<Shared>,
    threads: Mutex<Vec<JoinHandle<()>>>,
}

impl LiveBackend {
    /// Starts the inference and trainer threads from `model`.
    pub fn start(model: Model, settings: &PipelineSettings) -> anyhow::Result<Self> {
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
            stats: Mutex::new(Stats { last_loss: f64::NAN, loss_mean: f64::NAN, ..Default::default() }),
            trainer_alive: AtomicBool::new(true),
            faults: Mutex::new(Vec::new()),
            health_prev: Mutex::new(HealthPrev::default()),
        });
        let learner = OnlineLearner::new(&model, settings.online.clone())?;
        let s1 = shared.clone();
        let inference =
            std::thread::Builder::new().name("sssmnet-inference".into()).spawn(move || inference_loop(&s1, model))?;
        let s2 = shared.clone();
        let trainer = std::thread::Builder::new().name("sssmnet-trainer".into()).spawn(move || {
            // Whatever ends the thread (a panic outside the guarded calls included) is reported.
            struct Alive<'a>(&'a AtomicBool);
            impl Drop for Alive<'_> {
                fn drop(&mut self) {
                    self.0.store(false, Ordering::SeqCst);
                }
            }
            let _alive = Alive(&s2.trainer_alive);
            trainer_loop(&s2, learner)
        })?;
        Ok(Self { shared, threads: Mutex::new(vec![inference, trainer]) })
    }

    /// Stops both threads; the trainer writes its final checkpoint first.
    pub fn shutdown(&self) {
        self.shared.shutdown.store(true, Ordering::SeqCst);
        self.shared.input_cv.notify_all();
        self.shared.train_cv.notify_all();
        for t in lock(&self.threads).drain(..) {
            let _ = t.join();
        }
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

    /// Provokes `fault` in the pipeline's threads (fault-injection tests).
    #[doc(hidden)]
    pub fn inject(&self, fault: Fault) {
        lock(&self.shared.faults).push(fault);
        self.shared.train_cv.notify_all();
    }
}

fn take_fault(shared: &Shared, fault: Fault) -> bool {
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

fn inference_loop(shared: &Shared, mut model: Model) {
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
        if let Some(w) = lock(&shared.new_weights).take() {
            // Weights that are not finite would blank every output until the next swap.
            if !weights_finite(&w) {
                log::error!("weight swap refused: the trainer's weights are not finite; inference keeps its weights");
                lock(&shared.stats).weight_swaps_refused += 1;
            } else if let Err(e) = model.copy_weights_from(&w) {
                log::error!("weight swap failed: {e}");
            }
        }
        let t = Instant::now();
        let frame = match prepare(&pair) {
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
        let options = lock(&shared.settings).output;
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

fn trainer_loop(shared: &Shared, mut learner: OnlineLearner) {
    let mut version = 0;
    let mut last_checkpoint = Instant::now();
    let mut checkpointer = checkpoints::Checkpointer::default();
    while !shared.shutdown.load(Ordering::SeqCst) {
        if !shared.enabled.load(Ordering::SeqCst) {
            let q = lock(&shared.train_frames);
            let _ = shared.train_cv.wait_timeout(q, Duration::from_millis(100));
            maybe_checkpoint(shared, &learner, &mut checkpointer, &mut last_checkpoint, false);
            continue;
        }
        let v = shared.online_version.load(Ordering::SeqCst);
        if v != version {
            version = v;
            learner.reconfigure(lock(&shared.settings).online.clone());
        }
        let frames: Vec<PreparedFrame> = lock(&shared.train_frames).drain(..).collect();
        for f in frames {
            // Each admission runs the network on a full frame (seconds at 640x480 on a CPU): at
            // shutdown the rest are left, so that SIGINT after a flood ends within one of them.
            if shared.shutdown.load(Ordering::SeqCst) {
                break;
            }
            // Admission runs the loss and the matcher on the frame: as guarded as a step.
            match catch_unwind(AssertUnwindSafe(|| {
                learner.observe(&f.left.to_tensor(), &f.right.to_tensor(), f.stamp_ns)
            })) {
                Ok(Ok(_)) => {}
                Ok(Err(e)) => log::warn!("replay buffer: frame at {} ns not admitted: {e}", f.stamp_ns),
                Err(_) => {
                    lock(&shared.stats).trainer_panics += 1;
                    log::error!("admitting the frame at {} ns panicked; frame skipped", f.stamp_ns);
                }
            }
        }
        // The flag is read again right before the step: a pause takes effect at once.
        if !shared.enabled.load(Ordering::SeqCst) || shared.shutdown.load(Ordering::SeqCst) {
            continue;
        }
        if take_fault(shared, Fault::NanTrainerWeights) {
            tch::no_grad(|| {
                for (_, mut t) in learner.model().vs.variables() {
                    let _ = t.fill_(f64::NAN);
                }
            });
        }
        let inject_panic = take_fault(shared, Fault::TrainerPanic);
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            if inject_panic {
                panic!("injected trainer panic");
            }
            learner.step()
        }));
        let mut panicked = false;
        match outcome {
            Ok(Ok(StepOutcome::Idle)) => {
                let q = lock(&shared.train_frames);
                let _ = shared.train_cv.wait_timeout(q, Duration::from_millis(50));
            }
            Ok(Ok(StepOutcome::Trained { swap_due: true, .. })) => {
                match Model::new(learner.model().config(), learner.model().device(), 0)
                    .and_then(|mut m| m.copy_weights_from(learner.model()).map(|_| m))
                {
                    Ok(m) => {
                        if take_fault(shared, Fault::NanSwapWeights) {
                            tch::no_grad(|| {
                                for (_, mut t) in m.vs.variables() {
                                    let _ = t.fill_(f64::NAN);
                                }
                            });
                        }
                        *lock(&shared.new_weights) = Some(m)
                    }
                    Err(e) => log::error!("cannot copy weights for the swap: {e}"),
                }
            }
            Ok(Ok(StepOutcome::Trained { .. })) => {}
            Ok(Ok(StepOutcome::RolledBack { loss })) => {
                log::warn!("loss {loss} spiked: rolled back to the last good weights")
            }
            Ok(Err(e)) => log::warn!("training step failed: {e}"),
            Err(_) => {
                panicked = true;
                log::error!("training step panicked; continuing");
            }
        }
        let mut st = lock(&shared.stats);
        st.trainer_panics += panicked as u64;
        let c = learner.counters;
        if c.steps != st.steps {
            st.last_step_at = Some(Instant::now());
            st.frames_since_step = 0;
        }
        st.steps = c.steps;
        st.last_loss = c.last_loss;
        st.loss_mean = c.loss_mean;
        st.rollbacks = c.rollbacks;
        st.swaps = c.swaps;
        st.buffer_frames = learner.buffer.len();
        st.buffer_bytes = learner.buffer.bytes();
        st.train_frames_too_small = learner.buffer.counters.too_small;
        st.proxy_label_density = c.last_label_density;
        st.proxy_label_errors = c.label_errors;
        drop(st);
        maybe_checkpoint(shared, &learner, &mut checkpointer, &mut last_checkpoint, false);
    }
    maybe_checkpoint(shared, &learner, &mut checkpointer, &mut last_checkpoint, true);
}

fn maybe_checkpoint(
    shared: &Shared,
    learner: &OnlineLearner,
    checkpointer: &mut checkpoints::Checkpointer,
    last: &mut Instant,
    force: bool,
) {
    let (dir, interval) = {
        let s = lock(&shared.settings);
        (s.checkpoint_dir.clone(), s.checkpoint_interval_s)
    };
    let due = interval > 0.0 && last.elapsed().as_secs_f64() >= interval;
    if dir.is_empty() || !(due || force) || learner.counters.steps == 0 {
        return;
    }
    *last = Instant::now();
    // Weights that are not finite are never saved: the next step rolls them back, and a resume
    // must not load them.
    let result = if weights_finite(learner.model()) {
        checkpointer.save(learner.model(), Path::new(&dir)).map_err(|e| e.to_string())
    } else {
        Err("the weights are not finite (the trainer rolls them back); not saved".to_string())
    };
    let mut st = lock(&shared.stats);
    match result {
        Ok(path) => {
            st.last_checkpoint = path.display().to_string();
            st.checkpoint_failing = false;
        }
        Err(e) => {
            log::error!("checkpoint in {dir} failed: {e}");
            st.last_checkpoint_error = e;
            st.checkpoint_failing = true;
            st.checkpoint_failures += 1;
        }
    }
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

impl StereoBackend for LiveBackend {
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
            kv("trainer_panics", st.trainer_panics.to_string()),
            kv("weight_swaps", st.swaps.to_string()),
            kv("train_frames_dropped", st.train_frames_dropped.to_string()),
            kv("train_frames_non_finite", st.train_frames_non_finite.to_string()),
            kv("replay_buffer_frames", st.buffer_frames.to_string()),
            kv("replay_buffer_mib", format!("{:.1}", st.buffer_bytes as f64 / (1 << 20) as f64)),
            kv("train_frames_too_small", st.train_frames_too_small.to_string()),
            kv("proxy_weight", lock(&self.shared.settings).online.loss.w_proxy.to_string()),
            kv("proxy_label_density", format!("{:.3}", st.proxy_label_density)),
            kv("proxy_label_errors", st.proxy_label_errors.to_string()),
            kv("last_checkpoint", st.last_checkpoint),
            kv("last_checkpoint_error", st.last_checkpoint_error),
            kv("checkpoint_failures", st.checkpoint_failures.to_string()),
            kv("weight_swaps_refused", st.weight_swaps_refused.to_string()),
            kv("input_pixels_non_finite", st.input_pixels_non_finite.to_string()),
            kv("trainer_alive", self.shared.trainer_alive.load(Ordering::SeqCst).to_string()),
        ]);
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
            swaps_refused: st.weight_swaps_refused,
            non_finite_frames: st.train_frames_non_finite,
        };
        let enabled = self.shared.enabled.load(Ordering::SeqCst);
        let inputs = HealthInputs {
            online_enabled: enabled,
            trainer_alive: self.shared.trainer_alive.load(Ordering::SeqCst),
            shutting_down: self.shared.shutdown.load(Ordering::SeqCst),
            new_panics: now.panics.saturating_sub(prev.panics),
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

#[cfg(test)]
mod tests {
    use super::*;
    use sssmnet_msgs::diagnostic_msgs::DiagnosticStatus as D;

    fn healthy() -> HealthInputs {
        HealthInputs { online_enabled: true, trainer_alive: true, ..Default::default() }
    }

    #[test]
    fn health_levels_and_messages() {
        assert!(health(&healthy()).is_empty());
        let stalled = HealthInputs { stalled_for_s: Some(TRAINER_STALL_S + 5.0), ..healthy() };
        assert_eq!(health(&stalled), vec![(D::WARN, "online learning enabled but no training step for 125 s".into())]);
        // Not a stall while learning is off, or before the threshold.
        assert!(health(&HealthInputs { online_enabled: false, ..stalled.clone() }).is_empty());
        assert!(health(&HealthInputs { stalled_for_s: Some(10.0), ..healthy() }).is_empty());
        let dead = HealthInputs { trainer_alive: false, ..healthy() };
        assert_eq!(health(&dead)[0], (D::ERROR, "online learning stopped: the trainer thread ended".into()));
        assert!(health(&HealthInputs { shutting_down: true, ..dead }).is_empty());
        let failing = HealthInputs {
            checkpoint_failing: true,
            last_checkpoint_error: "/x: No space left on device".into(),
            new_panics: 2,
            ..healthy()
        };
        assert_eq!(
            health(&failing),
            vec![
                (D::ERROR, "checkpoint failed: /x: No space left on device".into()),
                (D::WARN, "trainer panicked 2 time(s) since the last report (step skipped)".into()),
            ]
        );
    }
}
