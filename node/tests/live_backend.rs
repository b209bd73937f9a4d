//! The live node's frame processing (`LiveBackend`) driven directly through the `StereoBackend`
//! trait, no DDS, with real Motorcycle pixels (Middlebury 2014, `../shared/data/motorcycle`,
//! downscaled to 185x125 to stay light) and its rig (f = 995 px, baseline 193 mm, cx_r - cx_l =
//! 31.1 px at 741x500, all scaled with the image):
//! * toggling `online_learning.enabled` pauses and resumes the trainer while inference goes on;
//! * frames whose loss is not finite (a `32FC1` input with NaN pixels: `to_rgb` passes 32FC1
//!   samples through unclamped) are rolled back by the collapse guard, inference goes on and the
//!   published weights stay finite;
//! * frames arriving faster than inference are superseded (newest wins), the output queue stays
//!   bounded, and every submitted pair is accounted for;
//! * periodic and final checkpoints, resume from the newest, corrupt files skipped; a restart
//!   from the final checkpoint infers what inference had;
//! * `/diagnostics` reports the cores inference and the trainer used.
//!
//! The weights are a freshly initialised `fast` network: these tests are about the threads, the
//! accounting and the guards, not accuracy (`node_e2e.rs` checks that).

mod live_common;

use std::path::Path;
use std::time::{Duration, Instant};

use sssmnet::image_io::RgbImage;
use sssmnet::scene_memory::SceneDescriptor;
use sssmnet::{checkpoint, Model};
use sssmnet_msgs::sensor_msgs::Image;
use sssmnet_msgs::std_msgs::Header;
use sssmnet_node::params::ParamValue;
use sssmnet_node::pipeline::live::{resume_from_checkpoints, LiveBackend};
use sssmnet_node::ros::{FrameOutput, StereoBackend};

use live_common::{
    diag, good_pair, make_pair, model, motorcycle, non_finite_count, settings, stamp_of, wait_output, Pair, BASELINE,
    FOCAL, FULL_W, H, TIMEOUT, W,
};

/// The same pair as `32FC1` grey with a band of NaN rows in both views: accepted by the decoder
/// (32FC1 is passed through unclamped), so the trainer's loss on it is not finite.
fn nan_pair(k: i32) -> Pair {
    let (l, r) = motorcycle();
    let grey = |px: &[u8]| -> Image {
        let mut v: Vec<f32> =
            px.chunks_exact(3).map(|p| (p[0] as f32 + p[1] as f32 + p[2] as f32) / (3.0 * 255.0)).collect();
        for row in H / 3..H / 2 {
            v[row * W..(row + 1) * W].iter_mut().for_each(|x| *x = f32::NAN);
        }
        Image::from_mono_f32(Header::default(), W as u32, H as u32, &v).unwrap()
    };
    make_pair(k, grey(l), grey(r))
}

/// Submits frame k, waits for its output and checks it is a full-size, finite disparity.
fn round_trip(b: &LiveBackend, k: i32) -> FrameOutput {
    b.submit(good_pair(k));
    let o = wait_output(b, k);
    let d = &o.disparity;
    assert_eq!((d.image.width, d.image.height), (W as u32, H as u32));
    assert_eq!(d.image.encoding, "32FC1");
    let s = W as f64 / FULL_W;
    assert!((d.f as f64 - FOCAL * s).abs() < 1e-3 && (d.t as f64 - BASELINE).abs() < 1e-6, "f {} T {}", d.f, d.t);
    let finite = d.image.data.chunks_exact(4).all(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]).is_finite());
    assert!(finite, "frame {k}: non-finite disparity from real pixels (diagnostics {:?})", b.diagnostics());
    o
}

#[test]
fn toggling_online_learning_pauses_the_trainer_not_inference() {
    let t0 = Instant::now();
    let b = LiveBackend::start(model(0), &settings(true)).unwrap();
    let mut k = 0;
    // Enabled: the trainer learns from what inference hands it. Its pace sets how long a pause
    // must last to tell "stopped" from "slow".
    let end = Instant::now() + TIMEOUT;
    let mut first_step: Option<(Instant, u64)> = None;
    while first_step.is_none_or(|(_, n)| b.trainer_steps() < n + 2) {
        assert!(Instant::now() < end, "trainer never stepped: {:?}", b.diagnostics());
        round_trip(&b, k);
        k += 1;
        if first_step.is_none() && b.trainer_steps() > 0 {
            first_step = Some((Instant::now(), b.trainer_steps()));
        }
    }
    let (t1, n1) = first_step.unwrap();
    let step_s = t1.elapsed().as_secs_f64() / (b.trainer_steps() - n1) as f64;
    assert_eq!(diag(&b, "online_learning_enabled"), "true");

    b.on_parameter_changed("online_learning.enabled", &ParamValue::Bool(false));
    let at_pause = b.trainer_steps();
    assert_eq!(diag(&b, "online_learning_enabled"), "false");
    // Inference goes on while paused, for at least 3 s and 5 steps' time; only the step that was
    // in flight may still land.
    let hold = Duration::from_secs_f64((5.0 * step_s).max(3.0));
    let t_paused = Instant::now();
    while t_paused.elapsed() < hold {
        round_trip(&b, k);
        k += 1;
        std::thread::sleep(Duration::from_millis(100)); // a camera, not a flood
    }
    let paused = b.trainer_steps();
    assert!(paused <= at_pause + 1, "trainer stepped while disabled: {at_pause} -> {paused} in {hold:?}");
    assert_eq!(diag(&b, "trainer_steps"), paused.to_string());

    b.on_parameter_changed("online_learning.enabled", &ParamValue::Bool(true));
    let end = Instant::now() + TIMEOUT;
    while b.trainer_steps() < paused + 2 {
        assert!(Instant::now() < end, "trainer did not resume: {:?}", b.diagnostics());
        round_trip(&b, k);
        k += 1;
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(diag(&b, "online_learning_enabled"), "true");
    assert_eq!(diag(&b, "trainer_panics"), "0");
    assert_eq!(diag(&b, "inference_errors"), "0");
    let frames_out = b.frames_out();
    b.shutdown();
    println!(
        "toggle: {k} frames, {frames_out} out, {step_s:.2}s/step, steps {at_pause} at pause, {paused} after \
         {hold:.1?} paused, {} at the end, {:.1}s",
        b.trainer_steps(),
        t0.elapsed().as_secs_f64()
    );
}

#[test]
fn non_finite_frames_are_inferred_but_never_trained_on() {
    let t0 = Instant::now();
    let b = LiveBackend::start(model(0), &settings(true)).unwrap();
    let mut k = 0;
    // NaN frames first (the replay buffer is empty: the novelty gate would admit anything). They
    // are decoded (32FC1), inferred and published, NaN where the input is.
    for _ in 0..3 {
        b.submit(nan_pair(k));
        let o = wait_output(&b, k);
        assert!(non_finite_count(&o.disparity.image) > 0, "NaN input gave a fully finite disparity");
        k += 1;
    }
    // Real frames: the trainer steps on them alone, without a single rollback (if the NaN frames
    // reached the replay buffer, every step drawing one would roll back: with the novelty gate
    // they all get in, as their loss never updates its statistics, and a static scene then adds
    // a single real frame, so about 6 steps in 7 roll back for as long as the node runs).
    let end = Instant::now() + TIMEOUT;
    while b.trainer_steps() < 4 {
        assert!(Instant::now() < end, "trainer stuck: {:?}", b.diagnostics());
        round_trip(&b, k);
        k += 1;
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(b.rollbacks(), 0, "{:?}", b.diagnostics());
    assert_eq!(diag(&b, "train_frames_non_finite"), "3", "{:?}", b.diagnostics());
    assert!(diag(&b, "weight_swaps").parse::<u64>().unwrap() >= 2, "{:?}", b.diagnostics());
    assert_eq!(diag(&b, "trainer_panics"), "0");
    assert_eq!(diag(&b, "inference_errors"), "0");
    // A NaN frame while learning is still not trained on; inference still answers it.
    b.submit(nan_pair(k));
    wait_output(&b, k);
    assert_eq!(diag(&b, "train_frames_non_finite"), "4");
    round_trip(&b, k + 1);
    b.shutdown();
    println!(
        "nan: {} frames, {} steps, buffer {} frames, {:.1}s",
        k + 2,
        b.trainer_steps(),
        diag(&b, "replay_buffer_frames"),
        t0.elapsed().as_secs_f64()
    );
}

#[test]
fn loss_spikes_roll_back_and_inference_goes_on() {
    let t0 = Instant::now();
    let mut s = settings(true);
    s.online.max_crop = (48, 96); // random crops: the loss varies from step to step
    let b = LiveBackend::start(model(0), &s).unwrap();
    let mut k = 0;
    round_trip(&b, k);
    // The collapse guard, made as strict as the parameter allows: any loss above the running
    // mean (once 10 steps are in) counts as a spike and restores the last good weights.
    b.on_parameter_changed("online_learning.rollback_factor", &ParamValue::Double(1.0));
    let end = Instant::now() + TIMEOUT;
    while b.rollbacks() < 3 {
        assert!(Instant::now() < end, "no rollback: {:?}", b.diagnostics());
        k += 1;
        round_trip(&b, k); // inference goes on, finite, with whatever weights were swapped in
        std::thread::sleep(Duration::from_millis(100));
    }
    let steps = b.trainer_steps();
    assert!(steps >= 10, "rolled back before the guard had 10 steps: {:?}", b.diagnostics());
    // The guard is still at 1.0 and may roll back again between two reads: the count reported
    // lies between the counts read before and after it.
    let before = b.rollbacks();
    let reported: u64 = diag(&b, "trainer_rollbacks").parse().unwrap();
    assert!((before..=b.rollbacks()).contains(&reported), "{reported} rollbacks reported, {before} before");
    assert_eq!(diag(&b, "trainer_panics"), "0");
    assert!(diag(&b, "trainer_loss_mean").parse::<f64>().unwrap().is_finite(), "{:?}", b.diagnostics());
    // Back to the default factor: the trainer keeps stepping.
    b.on_parameter_changed("online_learning.rollback_factor", &ParamValue::Double(3.0));
    let end = Instant::now() + TIMEOUT;
    while b.trainer_steps() < steps + 3 {
        assert!(Instant::now() < end, "trainer stuck after rollbacks: {:?}", b.diagnostics());
        k += 1;
        round_trip(&b, k);
        std::thread::sleep(Duration::from_millis(100));
    }
    b.shutdown();
    println!(
        "spikes: {} frames, {} rollbacks, {} steps, {} swaps, {:.1}s",
        k + 1,
        b.rollbacks(),
        b.trainer_steps(),
        diag(&b, "weight_swaps"),
        t0.elapsed().as_secs_f64()
    );
}

#[test]
fn frames_faster_than_inference_are_superseded_and_memory_stays_bounded() {
    let t0 = Instant::now();
    let b = LiveBackend::start(model(0), &settings(false)).unwrap();
    const N: i32 = 200;
    let pairs: Vec<Pair> = (0..N).map(good_pair).collect();
    for p in pairs {
        b.submit(p);
    }
    let submit_s = t0.elapsed().as_secs_f64();
    // Wait until every pair is either out or superseded (the newest is never superseded).
    let end = Instant::now() + TIMEOUT;
    while b.frames_out() + b.superseded() < N as u64 {
        assert!(Instant::now() < end, "pairs unaccounted for: {:?}", b.diagnostics());
        std::thread::sleep(Duration::from_millis(20));
    }
    let (out, sup) = (b.frames_out(), b.superseded());
    assert_eq!(out + sup, N as u64, "frames_out {out} + superseded {sup} != submitted {N}");
    assert!(sup >= (N as u64) * 3 / 4, "only {sup} of {N} superseded (frames_out {out})");
    let mut drained = Vec::new();
    while let Some(o) = b.try_next_output() {
        drained.push(stamp_of(&o));
    }
    assert!(!drained.is_empty() && drained.len() <= 4, "output queue held {} outputs", drained.len());
    assert_eq!(*drained.last().unwrap(), N - 1, "the newest pair was not the last output: {drained:?}");
    assert!(drained.windows(2).all(|w| w[0] < w[1]), "outputs out of order: {drained:?}");
    let unpublished: u64 = diag(&b, "dropped_outputs_unpublished").parse().unwrap();
    assert_eq!(unpublished + drained.len() as u64, out, "{:?}", b.diagnostics());
    assert_eq!(diag(&b, "dropped_superseded"), sup.to_string());
    assert_eq!(diag(&b, "trainer_steps"), "0");
    // Nothing is left behind: a new pair goes straight through.
    round_trip(&b, N);
    assert_eq!(b.superseded(), sup);
    b.shutdown();
    println!(
        "flood: {N} submitted in {submit_s:.3}s, {out} inferred, {sup} superseded, {} queued, {:.1}s",
        drained.len(),
        t0.elapsed().as_secs_f64()
    );
}

fn checkpoints_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with("sssmnet_") && n.ends_with(".safetensors"))
        .collect();
    v.sort();
    v
}

fn weights_equal(a: &Model, b: &Model) -> bool {
    let (va, vb) = (a.vs.variables(), b.vs.variables());
    va.len() == vb.len() && va.iter().all(|(n, t)| vb.get(n).is_some_and(|u| t.equal(u)))
}

#[test]
fn diagnostics_report_the_cores_inference_and_the_trainer_used() {
    let b = LiveBackend::start(model(0), &settings(true)).unwrap();
    assert_eq!(diag(&b, "cpu_cores_inference"), "", "a rate in the first second, from one sample");
    let (t0, end) = (Instant::now(), Instant::now() + TIMEOUT);
    let mut k = 0;
    while b.trainer_steps() < 2 || t0.elapsed() < Duration::from_millis(1500) {
        assert!(Instant::now() < end, "the trainer did not step: {:?}", b.diagnostics());
        round_trip(&b, k);
        k += 1;
    }
    let cores = |role: &str| {
        let v = diag(&b, &format!("cpu_cores_{role}"));
        v.parse::<f64>().unwrap_or_else(|_| panic!("cpu_cores_{role} = `{v}`: {:?}", b.diagnostics()))
    };
    assert!(cores("inference") > 0.0 && cores("trainer") > 0.0, "{:?}", b.diagnostics());
    let all = ["inference", "trainer", "other", "exited"].map(cores).iter().sum::<f64>();
    let cpus = std::thread::available_parallelism().unwrap().get() as f64;
    assert!(all <= cpus * 1.05, "{all:.2} cores used of {cpus}: {:?}", b.diagnostics());
    b.shutdown();
}

/// A node restarted from its final checkpoint infers what it inferred when it stopped: the
/// checkpoint holds the weights inference had (published, judged by the drift guard), not the
/// trainer's newer ones (which with the weight average on are never what inference runs).
#[test]
fn a_restart_from_the_final_checkpoint_infers_what_inference_had() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("live_backend_resume_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut s = settings(true);
    s.checkpoint_dir = dir.display().to_string();
    s.checkpoint_interval_s = 0.0; // the final checkpoint only
    let b = LiveBackend::start(model(0), &s).unwrap();
    assert_ne!(s.online.weight_average, 0.0, "the default averages: trained and published weights differ");
    let mut k = 0;
    let end = Instant::now() + TIMEOUT;
    while diag(&b, "weight_swaps").parse::<u64>().unwrap() < 2 {
        assert!(Instant::now() < end, "no weight swaps: {:?}", b.diagnostics());
        round_trip(&b, k);
        k += 1;
    }
    b.on_parameter_changed("online_learning.enabled", &ParamValue::Bool(false));
    // The last output, once no step has ended since the one before it: the step the pause caught
    // may still publish, and inference takes published weights at its next frame.
    let last = loop {
        assert!(Instant::now() < end, "the trainer did not pause: {:?}", b.diagnostics());
        let (steps, swaps) = (b.trainer_steps(), diag(&b, "weight_swaps"));
        round_trip(&b, k);
        let o = round_trip(&b, k + 1);
        k += 2;
        if b.trainer_steps() == steps && diag(&b, "weight_swaps") == swaps {
            break o;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    b.shutdown();
    let mut resumed = model(7);
    let r = resume_from_checkpoints(&dir, &mut resumed, true);
    let r = r.unwrap_or_else(|| panic!("no final checkpoint in {}", dir.display()));
    let restarted = LiveBackend::start_resumed(resumed, &settings(false), r.scenes).unwrap();
    let again = round_trip(&restarted, k - 1);
    restarted.shutdown();
    assert!(
        again.disparity.image.data == last.disparity.image.data,
        "the restarted node infers other disparities than the node did before it stopped"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Motorcycle with each sample through `f`: another scene to the scene memory (other colour
/// histograms), real structure for the loss.
fn transformed_pair(k: i32, f: fn(u8) -> u8) -> Pair {
    let (l, r) = motorcycle();
    let img = |px: &[u8]| {
        let v: Vec<u8> = px.iter().map(|&p| f(p)).collect();
        Image::from_rgb8(Header::default(), W as u32, H as u32, &v).unwrap()
    };
    make_pair(k, img(l), img(r))
}

const INVERTED: fn(u8) -> u8 = |p| 255 - p;
const DIMMED: fn(u8) -> u8 = |p| p / 4;

/// The disparities a node without scene memory, learning off, infers for `pair` with `weights`.
fn inferred_with(weights: &Model, pair: Pair) -> Vec<u8> {
    let mut s = settings(false);
    s.online.scene_memory = 0;
    let b = LiveBackend::start(weights.duplicate().unwrap(), &s).unwrap();
    let k = stamp_of_pair(&pair);
    b.submit(pair);
    let o = wait_output(&b, k);
    b.shutdown();
    o.disparity.image.data
}

fn stamp_of_pair(p: &Pair) -> i32 {
    p.left.header.stamp.sec - 1000
}

/// A node restarted from its checkpoint recalls every scene it adapted to, not only the one in
/// view, and a scene it never saw starts from the initial weights, not from one scene's.
#[test]
fn a_restart_recalls_every_scene_and_a_new_one_starts_from_the_initial_weights() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("live_backend_scenes_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let descriptor = |p: &Pair| {
        let rgb = |i: &Image| RgbImage {
            width: i.width as usize,
            height: i.height as usize,
            data: i.data.iter().map(|&v| v as f32 / 255.0).collect(),
        };
        SceneDescriptor::of_rgb(&rgb(&p.left))
    };
    let (a, b, c) = (
        descriptor(&good_pair(0)),
        descriptor(&transformed_pair(0, INVERTED)),
        descriptor(&transformed_pair(0, DIMMED)),
    );
    let threshold = settings(true).online.scene_threshold;
    for (x, y, names) in [(&a, &b, "A, B"), (&a, &c, "A, C"), (&b, &c, "B, C")] {
        assert!(x.distance(y) > threshold, "scenes {names} are {:.3} apart: one scene", x.distance(y));
    }

    let mut s = settings(true);
    s.checkpoint_dir = dir.display().to_string();
    s.checkpoint_interval_s = 0.0; // the final checkpoint only
    let node = LiveBackend::start(model(0), &s).unwrap();
    let swaps = || diag(&node, "weight_swaps").parse::<u64>().unwrap();
    let end = Instant::now() + TIMEOUT;
    let mut k = 0;
    // Scene A until two swaps, then scene B until a scene change and two swaps more.
    while swaps() < 2 {
        assert!(Instant::now() < end, "no weight swaps on scene A: {:?}", node.diagnostics());
        round_trip(&node, k);
        k += 1;
    }
    let at_change = swaps();
    while diag(&node, "scene_changes") == "0" || swaps() < at_change + 2 {
        assert!(Instant::now() < end, "no scene change or swaps on scene B: {:?}", node.diagnostics());
        node.submit(transformed_pair(k, INVERTED));
        wait_output(&node, k);
        k += 1;
    }
    node.shutdown();

    let mut initial = model(7);
    let r = resume_from_checkpoints(&dir, &mut initial, true).expect("no final checkpoint");
    assert!(weights_equal(&initial, &model(7)), "the initial weights took a scene's");
    let ids: Vec<(u64, bool)> = r.scenes.iter().map(|s| (s.id, s.in_view)).collect();
    assert_eq!(ids, vec![(1, false), (2, true)], "A parked, B in view, least recently seen first");
    let (wa, wb) = (r.scenes[0].weights.duplicate().unwrap(), r.scenes[1].weights.duplicate().unwrap());
    assert!(!weights_equal(&wa, &model(0)) && !weights_equal(&wb, &model(0)), "a scene learnt nothing");

    // Restarted with learning off: each frame is inferred with its scene's weights.
    let restarted = LiveBackend::start_resumed(initial, &settings(false), r.scenes).unwrap();
    assert_eq!((diag(&restarted, "scenes_resumed"), diag(&restarted, "scenes_remembered")), ("2".into(), "2".into()));
    let infer = |pair: Pair| {
        let k = stamp_of_pair(&pair);
        restarted.submit(pair);
        wait_output(&restarted, k).disparity.image.data
    };
    let (out_b, out_a, out_c) =
        (infer(transformed_pair(k, INVERTED)), infer(good_pair(k + 1)), infer(transformed_pair(k + 2, DIMMED)));
    restarted.shutdown();
    assert!(out_b == inferred_with(&wb, transformed_pair(0, INVERTED)), "scene B (in view) not with its weights");
    assert!(out_a == inferred_with(&wa, good_pair(0)), "scene A (parked) not recalled with its weights");
    assert!(out_a != inferred_with(&model(7), good_pair(0)), "scene A inferred with the initial weights");
    assert!(out_c == inferred_with(&model(7), transformed_pair(0, DIMMED)), "a new scene not from the initial weights");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn checkpoints_periodic_final_resume_and_corrupt_skipped() {
    let t0 = Instant::now();
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("live_backend_ckpt_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut s = settings(true);
    s.checkpoint_dir = dir.display().to_string();
    s.checkpoint_interval_s = 0.5;
    let b = LiveBackend::start(model(0), &s).unwrap();
    let mut k = 0;
    let end = Instant::now() + TIMEOUT;
    // A checkpoint holds the published weights: until the first swap those are the initial ones,
    // which the final checkpoint is checked against below.
    while checkpoints_in(&dir).is_empty() || diag(&b, "weight_swaps") == "0" {
        assert!(Instant::now() < end, "no periodic checkpoint or no swap: {:?}", b.diagnostics());
        round_trip(&b, k);
        k += 1;
    }
    let periodic = checkpoints_in(&dir);
    let last = diag(&b, "last_checkpoint");
    assert!(Path::new(&last).exists(), "last_checkpoint `{last}` does not exist");
    assert_eq!(diag(&b, "last_checkpoint_error"), "");
    // Only at shutdown from now on (interval 0), and the final one is new.
    b.on_parameter_changed("checkpoint.interval_s", &ParamValue::Double(0.0));
    std::thread::sleep(Duration::from_millis(300)); // a checkpoint being written may still land
    let before = checkpoints_in(&dir);
    b.shutdown();
    let after = checkpoints_in(&dir);
    let fresh: Vec<&String> = after.iter().filter(|n| !before.contains(n)).collect();
    assert_eq!(fresh.len(), 1, "shutdown wrote {fresh:?} (before {before:?}, after {after:?})");
    assert!(after.len() <= 3, "not pruned: {after:?}");
    let final_path = dir.join(fresh[0]);
    assert_eq!(diag(&b, "last_checkpoint"), final_path.display().to_string());
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left: {leftovers:?}");

    // Resume: the newest valid checkpoint, into a differently initialised model.
    let saved = checkpoint::load(&final_path, tch::Device::Cpu).unwrap();
    let mut resumed = model(7);
    assert!(!weights_equal(&resumed, &saved), "seed 7 already equals the checkpoint");
    assert_eq!(resume_from_checkpoints(&dir, &mut resumed, false).map(|r| r.path), Some(final_path.clone()));
    assert!(weights_equal(&resumed, &saved), "resumed weights differ from the final checkpoint");
    assert!(!weights_equal(&resumed, &model(0)), "the final checkpoint holds the initial weights: no learning");
    // With scene memory (the default) the model keeps the initial weights, and the scene in view
    // comes back with the checkpoint's.
    let mut initial = model(7);
    let r = resume_from_checkpoints(&dir, &mut initial, true).unwrap();
    assert!(weights_equal(&initial, &model(7)), "the initial weights took a scene's");
    let in_view: Vec<_> = r.scenes.iter().filter(|s| s.in_view).collect();
    assert_eq!((r.scenes.len(), in_view.len()), (1, 1), "one scene seen, and in view");
    assert!(weights_equal(&in_view[0].weights, &saved));

    // Corrupt files, newer than every good one, are skipped (and nothing is half loaded).
    std::thread::sleep(Duration::from_millis(20));
    std::fs::write(dir.join("sssmnet_9999999999999.safetensors"), b"\x00garbage, not a safetensors file\xff").unwrap();
    let bytes = std::fs::read(&final_path).unwrap();
    std::fs::write(dir.join("sssmnet_9999999999998.safetensors"), &bytes[..bytes.len() / 2]).unwrap();
    let mut again = model(7);
    assert_eq!(resume_from_checkpoints(&dir, &mut again, false).map(|r| r.path), Some(final_path.clone()));
    assert!(weights_equal(&again, &saved));
    // Only corrupt files: nothing is loaded and the model is untouched.
    let only_bad = dir.join("only_bad");
    std::fs::create_dir_all(&only_bad).unwrap();
    std::fs::write(only_bad.join("sssmnet_1.safetensors"), &bytes[..bytes.len() / 2]).unwrap();
    let mut untouched = model(7);
    assert!(resume_from_checkpoints(&only_bad, &mut untouched, true).is_none());
    assert!(weights_equal(&untouched, &model(7)));
    println!(
        "checkpoints: periodic {periodic:?}, final {}, {k} frames, {:.1}s",
        final_path.display(),
        t0.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_proxy_weight_is_set_while_running_and_the_labels_are_reported() {
    let b = LiveBackend::start(model(0), &settings(true)).unwrap();
    b.on_parameter_changed("online_learning.proxy_weight", &ParamValue::Double(0.5));
    assert_eq!(diag(&b, "proxy_weight"), "0.5");
    // Frames admitted from now on are labelled by the matcher; the trainer reports the density.
    let end = Instant::now() + TIMEOUT;
    let mut k = 0;
    while b.trainer_steps() < 2 {
        assert!(Instant::now() < end, "trainer never stepped: {:?}", b.diagnostics());
        round_trip(&b, k);
        k += 1;
        std::thread::sleep(Duration::from_millis(100));
    }
    // Motorcycle at 185x125: the matcher keeps most pixels of a textured real scene.
    let density: f64 = diag(&b, "proxy_label_density").parse().unwrap();
    assert!(density > 0.3, "label density {density}: {:?}", b.diagnostics());
    assert_eq!(diag(&b, "proxy_label_errors"), "0");
    assert_eq!(diag(&b, "trainer_panics"), "0");
    b.shutdown();
}
