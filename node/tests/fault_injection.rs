//! Fault injection into the live pipeline (`LiveBackend`, no DDS): a trainer panic, NaN weights in
//! the trainer and in the weights handed to inference, a checkpoint directory that is full,
//! read-only or impossible, a few NaN input pixels, and shutdown after a flood (SIGKILL at each
//! stage of a checkpoint save: `checkpoint_kill.rs`). In every case inference goes on with finite
//! outputs, nothing valid is lost, and the health the node publishes on `/diagnostics`
//! (`StereoBackend::health`) says what happened.
//!
//! The full and read-only directories are real file systems: the test re-runs itself in a user and
//! mount namespace (`unshare -rm`) with a 16 KiB tmpfs and a read-only tmpfs. Images: Motorcycle
//! (Middlebury 2014, `../shared/data/motorcycle`) at 185x125, weights freshly initialised.
//!
//!     cargo test --release -p sssmnet-node --test fault_injection -- --test-threads=1

mod live_common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use sssmnet::checkpoint;
use sssmnet::image_io::{load_rgb, RgbImage};
use sssmnet_msgs::builtin_interfaces::Time;
use sssmnet_msgs::diagnostic_msgs::DiagnosticStatus;
use sssmnet_msgs::sensor_msgs::{CameraInfo, Image};
use sssmnet_msgs::std_msgs::Header;
use sssmnet_node::params::ParamValue;
use sssmnet_node::pipeline::live::{resume_from_checkpoints, weights_finite, Fault, LiveBackend, SHUTDOWN_DEADLINE};
use sssmnet_node::ros::StereoBackend;
use sssmnet_node::sync::{stamp_ns, SyncedPair};

use live_common::{diag, model, non_finite_count, settings, wait_output, TIMEOUT};

const W: usize = 185;
const H: usize = 125;
const FULL_W: f64 = 741.0;
const FOCAL: f64 = 995.0;
const BASELINE: f64 = 0.193;
const CX_OFFSET: f64 = 31.1;

type Pair = SyncedPair<Image, CameraInfo>;

fn motorcycle(w: usize, h: usize) -> (Vec<u8>, Vec<u8>) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/motorcycle");
    let load = |name: &str| {
        let img = load_rgb(&dir.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        let img: RgbImage = img.resize_area(w, h).unwrap();
        img.to_bytes()
    };
    (load("left.png"), load("right.png"))
}

fn small() -> &'static (Vec<u8>, Vec<u8>) {
    static PAIR: OnceLock<(Vec<u8>, Vec<u8>)> = OnceLock::new();
    PAIR.get_or_init(|| motorcycle(W, H))
}

fn camera_info(stamp: Time, w: usize, h: usize, right: bool) -> CameraInfo {
    let s = w as f64 / FULL_W;
    let f = FOCAL * s;
    let cx = w as f64 / 2.0 + if right { CX_OFFSET * s } else { 0.0 };
    let tx = if right { -f * BASELINE } else { 0.0 };
    CameraInfo {
        header: Header::new(stamp, if right { "right" } else { "left" }),
        height: h as u32,
        width: w as u32,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [f, 0.0, cx, 0.0, f, h as f64 / 2.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [f, 0.0, cx, tx, 0.0, f, h as f64 / 2.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        ..Default::default()
    }
}

fn make_pair(k: i32, mut left: Image, mut right: Image) -> Pair {
    let stamp = Time { sec: 1000 + k, nanosec: 0 };
    let (w, h) = (left.width as usize, left.height as usize);
    left.header = Header::new(stamp, "left");
    right.header = Header::new(stamp, "right");
    SyncedPair {
        left,
        right,
        left_info: camera_info(stamp, w, h, false),
        right_info: camera_info(stamp, w, h, true),
        stamp_ns: stamp_ns(stamp.sec, stamp.nanosec),
        skew_ns: 0,
    }
}

fn rgb_pair(k: i32, w: usize, h: usize, px: &(Vec<u8>, Vec<u8>)) -> Pair {
    let img = |p: &[u8]| Image::from_rgb8(Header::default(), w as u32, h as u32, p).unwrap();
    make_pair(k, img(&px.0), img(&px.1))
}

fn good_pair(k: i32) -> Pair {
    rgb_pair(k, W, H, small())
}

fn diag_u64(b: &LiveBackend, key: &str) -> u64 {
    diag(b, key).parse().unwrap()
}

/// Submits frame k and checks its output is a finite disparity: inference goes on.
fn round_trip(b: &LiveBackend, k: i32) {
    b.submit(good_pair(k));
    let o = wait_output(b, k);
    assert_eq!(non_finite_count(&o.disparity.image), 0, "frame {k}: non-finite disparity ({:?})", b.diagnostics());
}

/// Feeds frames until `done` holds; returns the next frame number.
fn feed_until(b: &LiveBackend, mut k: i32, what: &str, done: impl Fn(&LiveBackend) -> bool) -> i32 {
    let end = Instant::now() + TIMEOUT;
    while !done(b) {
        assert!(Instant::now() < end, "{what}: not reached within {TIMEOUT:?}: {:?}", b.diagnostics());
        round_trip(b, k);
        k += 1;
    }
    k
}

/// The health messages at `level` or worse.
fn problems(health: &[(u8, String)], level: u8) -> Vec<String> {
    health.iter().filter(|(l, _)| *l >= level).map(|(_, m)| m.clone()).collect()
}

#[test]
fn trainer_panic_is_caught_counted_and_reported() {
    let b = LiveBackend::start(model(0), &settings(true)).unwrap();
    let k = feed_until(&b, 0, "first step", |b| b.trainer_steps() >= 1);
    assert!(b.health().is_empty(), "{:?}", b.health());
    b.inject(Fault::TrainerPanic);
    let k = feed_until(&b, k, "the injected panic", |b| diag(b, "trainer_panics") == "1");
    let h = b.health();
    let warn = problems(&h, DiagnosticStatus::WARN);
    assert!(warn.iter().any(|m| m.contains("trainer panicked 1 time(s)")), "{h:?}");
    // Training goes on after the panic, and the report clears once nothing new happened.
    let steps = b.trainer_steps();
    feed_until(&b, k, "steps after the panic", |b| b.trainer_steps() >= steps + 2);
    assert_eq!(diag(&b, "trainer_alive"), "true");
    assert!(b.health().iter().all(|(_, m)| !m.contains("panicked")), "{:?}", b.health());
    assert_eq!(diag(&b, "inference_errors"), "0");
    b.shutdown();
}

#[test]
fn trainer_error_is_counted_and_reported_and_training_goes_on() {
    let b = LiveBackend::start(model(0), &settings(true)).unwrap();
    let k = feed_until(&b, 0, "first step", |b| b.trainer_steps() >= 1);
    assert!(b.health().is_empty(), "{:?}", b.health());
    b.inject(Fault::TrainerError);
    let k = feed_until(&b, k, "the injected error", |b| diag(b, "trainer_errors") == "1");
    let h = b.health();
    let warn = problems(&h, DiagnosticStatus::WARN);
    assert!(warn.iter().any(|m| m.starts_with("1 training step(s) or offered frame(s) failed")), "{h:?}");
    let steps = b.trainer_steps();
    feed_until(&b, k, "steps after the error", |b| b.trainer_steps() >= steps + 2);
    assert_eq!((diag(&b, "trainer_panics").as_str(), diag(&b, "trainer_alive").as_str()), ("0", "true"));
    assert!(b.health().iter().all(|(_, m)| !m.contains("failed")), "{:?}", b.health());
    b.shutdown();
}

#[test]
fn nan_trainer_weights_roll_back_and_reach_neither_inference_nor_disk() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("fi_nan_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut s = settings(true);
    s.checkpoint_dir = dir.display().to_string();
    s.checkpoint_interval_s = 0.001; // after every step
    let b = LiveBackend::start(model(0), &s).unwrap();
    let k = feed_until(&b, 0, "first step", |b| b.trainer_steps() >= 1);
    b.inject(Fault::NanTrainerWeights);
    let k = feed_until(&b, k, "the rollback", |b| b.rollbacks() >= 1);
    let h = b.health();
    assert!(problems(&h, DiagnosticStatus::WARN).iter().any(|m| m.contains("rolled back 1 time(s)")), "{h:?}");
    let steps = b.trainer_steps();
    feed_until(&b, k, "steps after the rollback", |b| b.trainer_steps() >= steps + 2);
    b.shutdown();
    assert_eq!(diag(&b, "weight_swaps_refused"), "0", "NaN weights were offered to inference");
    let files: Vec<PathBuf> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    assert!(!files.is_empty(), "no checkpoint written");
    for f in &files {
        let m = checkpoint::load(f, tch::Device::Cpu).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        assert!(weights_finite(&m), "{} holds non-finite weights", f.display());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn nan_weights_handed_to_inference_are_refused() {
    let b = LiveBackend::start(model(0), &settings(true)).unwrap();
    let k = feed_until(&b, 0, "first swap", |b| diag_u64(b, "weight_swaps") >= 1);
    b.inject(Fault::NanSwapWeights);
    let k = feed_until(&b, k, "the refused swap", |b| diag(b, "weight_swaps_refused") == "1");
    let h = b.health();
    assert!(problems(&h, DiagnosticStatus::WARN).iter().any(|m| m.contains("1 weight swap(s) refused")), "{h:?}");
    // Inference kept finite weights; later swaps go through again.
    let swaps = diag_u64(&b, "weight_swaps");
    feed_until(&b, k, "a later swap", |b| diag_u64(b, "weight_swaps") > swaps);
    assert_eq!(diag(&b, "weight_swaps_refused"), "1");
    b.shutdown();
}

#[test]
fn a_few_nan_pixels_do_not_blank_the_output() {
    let b = LiveBackend::start(model(0), &settings(true)).unwrap();
    let (l, r) = small();
    let grey = |px: &[u8], bad: &[usize]| {
        let mut v: Vec<f32> = px.chunks_exact(3).map(|p| (p[0] as f32 + p[1] as f32 + p[2] as f32) / 765.0).collect();
        bad.iter().for_each(|&i| v[i] = f32::NAN);
        Image::from_mono_f32(Header::default(), W as u32, H as u32, &v).unwrap()
    };
    let left_bad = [10 * W + 20, 60 * W + 90, 61 * W + 90, 100 * W + 150, 124 * W + 184];
    b.submit(make_pair(0, grey(l, &left_bad), grey(r, &[5, 70 * W + 100, 71 * W + 100])));
    let o = wait_output(&b, 0);
    let d = &o.disparity.image;
    assert_eq!(non_finite_count(d), left_bad.len(), "only the left pixels without input are invalid");
    for &i in &left_bad {
        let c = &d.data[4 * i..4 * i + 4];
        assert!(f32::from_le_bytes([c[0], c[1], c[2], c[3]]).is_nan(), "pixel {i} has a disparity");
    }
    assert_eq!(diag(&b, "input_pixels_non_finite"), "8");
    assert_eq!(diag(&b, "train_frames_non_finite"), "1", "a frame with replaced pixels is not trained on");
    let h = b.health();
    assert!(h.iter().any(|(_, m)| m.contains("1 frame(s) with non-finite pixels")), "{h:?}");
    b.shutdown();
}

// ------------------------------------------------------------------------------------------------
// Checkpoint directories that cannot take a checkpoint.

const FS_CHILD: &str = "SSSMNET_FI_FS_CHILD";

/// Runs `test` of this binary again in a user and mount namespace, with a full tmpfs at `full`
/// and a read-only one at `ro`.
fn run_with_small_filesystems(test: &str, full: &Path, ro: &Path) {
    std::fs::create_dir_all(full).unwrap();
    std::fs::create_dir_all(ro).unwrap();
    let exe = std::env::current_exe().unwrap();
    let status = Command::new("unshare")
        .args(["-rm", "sh", "-c"])
        .arg(format!(
            "mount -t tmpfs -o size=16k tmpfs '{}' && mount -t tmpfs -o ro,size=16k tmpfs '{}' && exec \"$0\" \"$@\"",
            full.display(),
            ro.display()
        ))
        .arg(&exe)
        .args([test, "--exact", "--nocapture", "--test-threads=1"])
        .env(FS_CHILD, "1")
        .status()
        .unwrap_or_else(|e| panic!("cannot run `unshare -rm` for the small file systems: {e}"));
    assert!(status.success(), "{test} failed in the mount namespace ({status})");
}

#[test]
fn checkpoint_dir_full_read_only_or_impossible_is_an_error_until_a_save_succeeds() {
    let base = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fi_ckpt_fs");
    let (full, ro, good) = (base.join("full"), base.join("ro"), base.join("good"));
    if std::env::var_os(FS_CHILD).is_none() {
        let _ = std::fs::remove_dir_all(&base);
        return run_with_small_filesystems(
            "checkpoint_dir_full_read_only_or_impossible_is_an_error_until_a_save_succeeds",
            &full,
            &ro,
        );
    }
    let blocker = base.join("a_file");
    std::fs::write(&blocker, b"x").unwrap();
    let mut s = settings(true);
    s.checkpoint_dir = full.display().to_string();
    s.checkpoint_interval_s = 0.2;
    let b = LiveBackend::start(model(0), &s).unwrap();
    let mut k = 0;
    let cases = [
        (full.clone(), "No space left on device"),
        (ro.clone(), "Read-only file system"),
        (blocker.join("ckpt"), "Not a directory"),
    ];
    for (i, (dir, why)) in cases.iter().enumerate() {
        b.on_parameter_changed("checkpoint.dir", &ParamValue::String(dir.display().to_string()));
        let failures = diag_u64(&b, "checkpoint_failures");
        k = feed_until(&b, k, why, |b| diag_u64(b, "checkpoint_failures") > failures);
        let err = diag(&b, "last_checkpoint_error");
        assert!(err.contains(why), "case {i}: last_checkpoint_error `{err}`, expected `{why}`");
        let h = b.health();
        let errors = problems(&h, DiagnosticStatus::ERROR);
        assert!(errors.iter().any(|m| m.starts_with("checkpoint failed: ") && m.contains(why)), "case {i}: {h:?}");
        if dir.is_dir() {
            let left: Vec<_> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name()).collect();
            assert!(left.is_empty(), "case {i}: a failed save left {left:?}");
        }
    }
    assert_eq!(diag(&b, "last_checkpoint"), "", "no checkpoint could have been written");
    // A writable directory: the next save succeeds and the error level clears.
    b.on_parameter_changed("checkpoint.dir", &ParamValue::String(good.display().to_string()));
    feed_until(&b, k, "a good checkpoint", |b| !diag(b, "last_checkpoint").is_empty());
    let h = b.health();
    assert!(problems(&h, DiagnosticStatus::ERROR).is_empty(), "{h:?}");
    b.shutdown();
    let mut m = model(3);
    assert!(resume_from_checkpoints(&good, &mut m, true).is_some());
}

// ------------------------------------------------------------------------------------------------
// Shutdown after a flood.

#[test]
fn shutdown_after_a_flood_of_640x480_pairs_is_bounded() {
    let px = motorcycle(640, 480);
    let b = LiveBackend::start(model(0), &settings(true)).unwrap();
    let t0 = Instant::now();
    let mut k = 0;
    // 30 Hz for 6 s, with online learning on: the trainer's queue is full when SIGINT comes.
    while t0.elapsed() < Duration::from_secs(6) {
        b.submit(rgb_pair(k, 640, 480, &px));
        k += 1;
        std::thread::sleep(Duration::from_millis(33));
    }
    let t = Instant::now();
    let finished = b.shutdown_within(SHUTDOWN_DEADLINE);
    let took = t.elapsed().as_secs_f64();
    println!("shutdown after {k} pairs: {took:.1} s ({:?})", b.diagnostics());
    assert!(finished && took < 12.0, "shutdown took {took:.1} s (finished: {finished})");
}

#[test]
fn shutdown_gives_up_at_its_deadline_on_a_step_that_does_not_end() {
    let b = LiveBackend::start(model(0), &settings(true)).unwrap();
    let k = feed_until(&b, 0, "first step", |b| b.trainer_steps() >= 1);
    // The next step sleeps for a minute, deaf to the stop flag (a step on a starved CPU).
    b.inject(Fault::SlowStep);
    feed_until(&b, k, "the slow step", |b| !b.fault_pending(Fault::SlowStep));
    let t = Instant::now();
    let finished = b.shutdown_within(Duration::from_secs(2));
    let took = t.elapsed().as_secs_f64();
    assert!(!finished, "the trainer cannot have finished a minute-long step");
    assert!((2.0..5.0).contains(&took), "shutdown took {took:.1} s with a 2 s deadline");
    // Given up once, the backend is stopped: dropping it does not wait again.
    let t = Instant::now();
    drop(b);
    assert!(t.elapsed() < Duration::from_secs(1), "drop waited {:?}", t.elapsed());
}
