//! The trainer thread: admits the frames inference hands it to the online learner's replay buffer,
//! steps while `online_learning.enabled` is true (each admission and step guarded: a panic or a
//! non-finite loss is caught, counted and rolled back), hands finite weights to inference every
//! `online_learning.steps_per_swap` steps, and checkpoints. It keeps to its compute budget
//! ([`super::budget`]): its own intra-op threads, and a rest after each stretch of compute, longer
//! while inference falls behind.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use sssmnet::online::{OnlineLearner, StepOutcome};
use sssmnet::replay_buffer::Admission;
use sssmnet::scene_memory::SceneDescriptor;
use tch::Tensor;

use super::budget::{rest_after, use_intra_op_threads, InferencePriority};
use super::checkpoints;
use super::frame::PreparedFrame;
use super::live::{lock, take_fault, Fault, Handover, Shared};
use crate::drops::DropReason;

/// What the trainer does now, for the shutdown's log.
fn doing(shared: &Shared, what: &'static str) {
    *lock(&shared.trainer_doing) = (what, Instant::now());
}

pub(super) fn trainer_loop(shared: &Shared, mut learner: OnlineLearner) {
    let mut version = 0;
    let mut last_checkpoint = Instant::now();
    let mut checkpointer = checkpoints::Checkpointer::default();
    let mut budget_share = f64::NAN;
    let mut priority = InferencePriority::default();
    // Steps at the last frame taken: a frame is taken every `steps_per_frame` steps.
    let mut steps_at_take: Option<u64> = None;
    while !shared.shutdown.load(Ordering::SeqCst) {
        if !shared.enabled.load(Ordering::SeqCst) {
            lock(&shared.stats).budget.reset();
            priority.reset();
            let q = lock(&shared.train_frames);
            let _ = shared.train_cv.wait_timeout(q, Duration::from_millis(100));
            maybe_checkpoint(shared, &learner, &mut checkpointer, &mut last_checkpoint, false);
            continue;
        }
        let v = shared.online_version.load(Ordering::SeqCst);
        if v != version {
            version = v;
            // The parameters' ranges are checked where they are set: this is a defect if it fails.
            if let Err(e) = learner.reconfigure(lock(&shared.settings).online_config()) {
                log::error!("online learning settings not applied: {e}");
            }
        }
        let (share, inference_first, threads, steps_per_frame) = {
            let s = lock(&shared.settings);
            (s.train_share, s.inference_priority, s.train_threads as i64, s.steps_per_frame)
        };
        use_intra_op_threads(threads);
        if share != budget_share {
            // A new budget is measured from its start.
            budget_share = share;
            lock(&shared.stats).budget.reset();
        }
        // Admissions and the step are the trainer's compute; waiting for frames is not.
        let started = Instant::now();
        let steps = learner.counters.steps;
        let take = takes_a_frame(&learner, steps_at_take, steps_per_frame, || newest_is_new_scene(shared, &learner));
        let frames: Vec<PreparedFrame> = if !take {
            Vec::new()
        } else {
            let mut q = lock(&shared.train_frames);
            let stale = q.len().saturating_sub(1);
            q.drain(..stale).for_each(drop);
            // The same lock order as the inference thread's: frames, then stats.
            lock(&shared.stats).train_frames_dropped += stale as u64;
            q.drain(..).collect()
        };
        let offered = !frames.is_empty();
        if offered {
            steps_at_take = Some(steps);
        }
        for f in frames {
            // An admission runs the network on the frame's centre crop and the matcher on the
            // whole frame (seconds at 640x480 on a CPU): at shutdown it is left.
            if shared.shutdown.load(Ordering::SeqCst) {
                break;
            }
            doing(shared, "admitting a frame");
            let (left, right) = (f.left.to_tensor(), f.right.to_tensor());
            let offered = offer_frame(
                &mut learner,
                Offered { left: &left, right: &right, stamp_ns: f.stamp_ns, scene: f.scene.as_ref() },
                |l| {
                    publish(shared, l.published(), l);
                    Ok(())
                },
                |trouble| {
                    if matches!(trouble, OfferTrouble::Panicked(_)) {
                        lock(&shared.stats).trainer_panics += 1;
                        log::error!("frame at {} ns: {trouble}; frame skipped", f.stamp_ns);
                    } else {
                        lock(&shared.stats).trainer_errors += 1;
                        log::warn!("frame at {} ns: {trouble}", f.stamp_ns);
                    }
                },
            );
            if let Err(e) = offered {
                log::error!("frame at {} ns: {e}", f.stamp_ns);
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
        let admitting = started.elapsed();
        let inject_panic = take_fault(shared, Fault::TrainerPanic);
        let inject_error = take_fault(shared, Fault::TrainerError);
        let slow = take_fault(shared, Fault::SlowStep);
        doing(shared, "a training step");
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            if inject_panic {
                panic!("injected trainer panic");
            }
            if inject_error {
                return Err(sssmnet::Error::Input("injected trainer error".into()));
            }
            if slow {
                std::thread::sleep(Duration::from_secs(60));
            }
            learner.step()
        }));
        doing(shared, "waiting for frames");
        let busy = started.elapsed();
        let stepped = !matches!(outcome, Ok(Ok(StepOutcome::Idle)));
        let (mut panicked, mut failed) = (false, false);
        match outcome {
            Ok(Ok(StepOutcome::Idle)) => {
                let q = lock(&shared.train_frames);
                let _ = shared.train_cv.wait_timeout(q, Duration::from_millis(50));
            }
            Ok(Ok(StepOutcome::Trained { swap_due: true, .. })) => publish(shared, learner.published(), &learner),
            Ok(Ok(StepOutcome::Trained { .. })) => {}
            Ok(Ok(StepOutcome::RolledBack { loss })) => {
                log::warn!("loss {loss} spiked: rolled back to the last good weights")
            }
            Ok(Ok(StepOutcome::Discarded { ratio, ratio_to_initial })) => log::info!(
                "weights discarded: {ratio:.3} x the published weights' error on the held-back frames ({ratio_to_initial:.3} x the initial weights')"
            ),
            Ok(Err(e)) => {
                failed = true;
                log::warn!("training step failed: {e}");
            }
            Err(_) => {
                panicked = true;
                log::error!("training step panicked; continuing");
            }
        }
        let mut st = lock(&shared.stats);
        st.trainer_panics += panicked as u64;
        st.trainer_errors += failed as u64;
        let c = learner.counters;
        if c.steps != st.steps {
            st.last_step_at = Some(Instant::now());
            st.frames_since_step = 0;
        }
        st.steps = c.steps;
        st.last_loss = c.last_loss;
        st.loss_mean = c.loss_mean;
        st.rollbacks = c.rollbacks;
        st.validation_rejections = c.validation_rejections;
        st.validation_withheld = c.validation_withheld;
        st.validation_ratio = c.last_validation_ratio;
        st.validation_frames = learner.validation_frames();
        st.swaps = c.swaps;
        st.buffer_frames = learner.buffer.len();
        st.buffer_bytes = learner.buffer.bytes();
        st.train_frames_too_small = learner.buffer.counters.too_small;
        st.proxy_label_density = c.last_label_density;
        st.proxy_label_errors = c.label_errors;
        st.last_block = c.last_block;
        st.scene = c.scene;
        st.scenes = c.scenes;
        st.scenes_remembered = c.scenes_remembered;
        (st.parked_frames, st.parked_bytes) = learner.parked_replay();
        st.parked_forgotten = c.scene_replay_forgotten;
        st.budget.record(busy, c.steps);
        let effective_share = priority.share(share, st.drops.get(DropReason::Superseded), inference_first);
        st.train_share_effective = effective_share;
        st.trainer_yields = priority.yields;
        if offered {
            running_mean(&mut st.admission_ms, admitting.as_secs_f64() * 1e3);
        }
        if stepped {
            running_mean(&mut st.step_ms, (busy - admitting).as_secs_f64() * 1e3);
        }
        drop(st);
        maybe_checkpoint(shared, &learner, &mut checkpointer, &mut last_checkpoint, false);
        rest(shared, rest_after(busy, effective_share));
    }
    maybe_checkpoint(shared, &learner, &mut checkpointer, &mut last_checkpoint, true);
}

/// Hands a copy of `weights` (the learner's) to inference, which swaps them in before its next
/// frame, with the scene they are for.
fn publish(shared: &Shared, weights: &sssmnet::Model, learner: &OnlineLearner) {
    match weights.duplicate() {
        Ok(m) => {
            if take_fault(shared, Fault::NanSwapWeights) {
                tch::no_grad(|| {
                    for (_, mut t) in m.vs.variables() {
                        let _ = t.fill_(f64::NAN);
                    }
                });
            }
            *lock(&shared.new_weights) = Some(Handover { weights: m, scene: learner.scene() })
        }
        Err(e) => log::error!("cannot copy weights for the swap: {e}"),
    }
}

/// A frame the trainer took, as [`offer_frame`] offers it to the learner.
pub(crate) struct Offered<'a> {
    pub left: &'a Tensor,
    pub right: &'a Tensor,
    pub stamp_ns: i64,
    /// Its appearance, computed by inference (None: the scene memory is off).
    pub scene: Option<&'a SceneDescriptor>,
}

/// What went wrong while a frame was offered ([`offer_frame`]); the trainer goes on.
#[derive(Debug)]
pub(crate) enum OfferTrouble {
    Scene(sssmnet::Error),
    Admission(sssmnet::Error),
    /// What panicked: recognising the scene or admitting the frame.
    Panicked(&'static str),
}

impl std::fmt::Display for OfferTrouble {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Scene(e) => write!(f, "scene not recognised: {e}"),
            Self::Admission(e) => write!(f, "not admitted to the replay buffer: {e}"),
            Self::Panicked(what) => write!(f, "{what} panicked"),
        }
    }
}

/// Offers a frame the trainer took to `learner`, in the order the node's trainer loop and `replay
/// --trainer-ms` share: its scene first, so that another scene's weights reach inference
/// (`publish`) before the admission, which runs the loss and the matcher; then the replay buffer.
/// Each part is as guarded as a step: an error or a panic goes to `trouble` and the frame is
/// skipped. The admission, where there was one; an error only from `publish`.
pub(crate) fn offer_frame(
    learner: &mut OnlineLearner,
    frame: Offered,
    mut publish: impl FnMut(&OnlineLearner) -> anyhow::Result<()>,
    mut trouble: impl FnMut(OfferTrouble),
) -> anyhow::Result<Option<Admission>> {
    if let Some(scene) = frame.scene {
        match catch_unwind(AssertUnwindSafe(|| learner.recognise_scene(scene))) {
            Ok(Ok(())) => {}
            Ok(Err(e)) => trouble(OfferTrouble::Scene(e)),
            Err(_) => trouble(OfferTrouble::Panicked("recognising the scene")),
        }
    }
    if learner.take_scene_change() {
        publish(learner)?;
    }
    Ok(match catch_unwind(AssertUnwindSafe(|| learner.admit(frame.left, frame.right, frame.stamp_ns))) {
        Ok(Ok(a)) => Some(a),
        Ok(Err(e)) => {
            trouble(OfferTrouble::Admission(e));
            None
        }
        Err(_) => {
            trouble(OfferTrouble::Panicked("admitting the frame"));
            None
        }
    })
}

/// Whether the trainer takes the newest waiting frame before its next step (`steps_at_take`: its
/// step count when it last took one). Every `steps_per_frame` steps: each admission costs a
/// forward pass (and the matcher when admitted), which frames arriving faster than steps would
/// otherwise spend the budget on. While the buffer fills (a new scene), at every step: those
/// admissions skip the gate, and a scene trained on one frame overfits it. And at once when the
/// newest frame shows another scene (`new_scene`).
pub(crate) fn takes_a_frame(
    learner: &OnlineLearner,
    steps_at_take: Option<u64>,
    steps_per_frame: u64,
    new_scene: impl FnOnce() -> bool,
) -> bool {
    let steps = learner.counters.steps;
    learner.buffer.filling() || steps_at_take.is_none_or(|at| steps >= at + steps_per_frame) || new_scene()
}

/// Whether the newest frame waiting for the trainer shows another scene than the one it adapts
/// to: taken at once, so that inference gets that scene's weights within a step.
fn newest_is_new_scene(shared: &Shared, learner: &OnlineLearner) -> bool {
    let frames = lock(&shared.train_frames);
    frames.back().and_then(|f| f.scene.as_ref()).is_some_and(|d| learner.is_new_scene(d))
}

/// An exponential running mean (rate 0.1) that starts at the first value (NaN before it).
fn running_mean(mean: &mut f64, x: f64) {
    *mean = if mean.is_finite() { *mean + 0.1 * (x - *mean) } else { x };
}

/// Waits out the budget's rest; shutdown or a pause ends it early.
fn rest(shared: &Shared, rest: Duration) {
    let end = Instant::now() + rest;
    let mut q = lock(&shared.train_frames);
    while !shared.shutdown.load(Ordering::SeqCst) && shared.enabled.load(Ordering::SeqCst) {
        let now = Instant::now();
        if now >= end {
            break;
        }
        q = shared.train_cv.wait_timeout(q, end - now).map(|r| r.0).unwrap_or_else(|e| e.into_inner().0);
    }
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
    doing(shared, "writing a checkpoint");
    // What inference runs is saved (the published weights, judged by the drift guard), so that a
    // restart resumes it; the trainer's newer weights were not judged, and with the weight average
    // on they are never what inference gets.
    let result = checkpointer.save(learner, Path::new(&dir));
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
    drop(st);
    doing(shared, "waiting for frames");
}

#[cfg(test)]
mod tests {
    use super::*;
    use sssmnet::config::NetConfig;
    use sssmnet::online::OnlineConfig;
    use sssmnet::Model;
    use tch::{Device, Kind};

    /// Noise around a brightness: frames of different brightness are different scenes.
    fn frame(brightness: f64, width: i64) -> Tensor {
        Tensor::rand([1, 3, 64, width], (Kind::Float, Device::Cpu)) * 0.2 + brightness
    }

    #[test]
    fn another_scene_s_weights_are_published_before_its_frame_is_admitted_and_troubles_are_reported() {
        tch::manual_seed(0);
        let model = Model::new(&NetConfig::fast(), Device::Cpu, 0).unwrap();
        let config =
            OnlineConfig { scene_memory: 4, validation_frames: 0, max_crop: (64, 96), ..OnlineConfig::default() };
        let mut learner = OnlineLearner::new(&model, config).unwrap();
        let (dark, bright) = ((frame(0.1, 96), frame(0.1, 96)), (frame(0.7, 96), frame(0.7, 96)));
        let offer = |learner: &mut OnlineLearner, (l, r): &(Tensor, Tensor), stamp_ns| {
            let scene = SceneDescriptor::of(l).unwrap();
            let (mut buffer_at_publication, mut troubles) = (Vec::new(), Vec::new());
            let admission = offer_frame(
                learner,
                Offered { left: l, right: r, stamp_ns, scene: Some(&scene) },
                |l| {
                    buffer_at_publication.push(l.buffer.len());
                    Ok(())
                },
                |t| troubles.push(t.to_string()),
            )
            .unwrap();
            (admission, buffer_at_publication, troubles)
        };

        let (admission, published, troubles) = offer(&mut learner, &dark, 0);
        assert_eq!((admission, published, troubles.len()), (Some(Admission::Admitted), vec![], 0), "the first scene");
        assert_eq!(learner.buffer.len(), 1);
        // Another scene: its weights go to inference while the buffer is still empty of its frame.
        let (admission, published, _) = offer(&mut learner, &bright, 1);
        assert_eq!((admission, published), (Some(Admission::Admitted), vec![0]));
        assert_eq!(learner.buffer.len(), 1);

        // Views of different widths: the admission fails, is reported, and the learner goes on.
        let broken = (frame(0.7, 96), frame(0.7, 128));
        let (admission, published, troubles) = offer(&mut learner, &broken, 2);
        assert_eq!((admission, published), (None, vec![]));
        assert_eq!(troubles.len(), 1, "{troubles:?}");
        assert_eq!(learner.buffer.len(), 1);
        assert!(matches!(learner.step().unwrap(), StepOutcome::Trained { .. }));

        // A publication that fails is the caller's error.
        let scene = SceneDescriptor::of(&dark.0).unwrap();
        let offered = Offered { left: &dark.0, right: &dark.1, stamp_ns: 3, scene: Some(&scene) };
        assert!(offer_frame(&mut learner, offered, |_| anyhow::bail!("no room"), |_| {}).is_err());
    }
}
