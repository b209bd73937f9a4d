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
        });
        let learner = OnlineLearner::new(&model, settings.online.clone())?;
        let s1 = shared.clone();
        let inference =
            std::thread::Builder::new().name("sssmnet-inference".into()).spawn(move || inference_loop(&s1, model))?;
        let s2 = shared.clone();
        let trainer =
            std::thread::Builder::new().name("sssmnet-trainer".into()).spawn(move || trainer_loop(&s2, learner))?;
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
            if let Err(e) = model.copy_weights_from(&w) {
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
        let trainable = || frame.left.data.iter().chain(&frame.right.data).all(|v| v.is_finite());
        if shared.enabled.load(Ordering::SeqCst) && !trainable() {
            lock(&shared.stats).train_frames_non_finite += 1;
        } else if shared.enabled.load(Ordering::SeqCst) {
            let mut q = lock(&shared.train_frames);
            if q.len() >= TRAIN_QUEUE {
                q.pop_front();
                lock(&shared.stats).train_frames_dropped += 1;
            }
            q.push_back(frame);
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
        if !shared.enabled.load(Ordering::SeqCst) {
            continue;
        }
        let outcome = catch_unwind(AssertUnwindSafe(|| learner.step()));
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
                    Ok(m) => *lock(&shared.new_weights) = Some(m),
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
    let result = checkpointer.save(learner.model(), Path::new(&dir));
    let mut st = lock(&shared.stats);
    match result {
        Ok(path) => st.last_checkpoint = path.display().to_string(),
        Err(e) => st.last_checkpoint_error = e.to_string(),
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
        ]);
        values
    }
}
