//! Fixtures shared by the tests that drive the live backend in process (`live_backend`,
//! `fault_injection`, `train_budget`): its settings and model, the Motorcycle pair at 185x125 with
//! its rig, reading `/diagnostics`, waiting for an output.
#![allow(dead_code)] // each test binary uses a subset

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use sssmnet::image_io::{load_rgb, RgbImage};
use sssmnet::{Model, NetConfig};
use sssmnet_msgs::builtin_interfaces::Time;
use sssmnet_msgs::sensor_msgs::{CameraInfo, Image};
use sssmnet_msgs::std_msgs::Header;
use sssmnet_node::params::ParamStore;
use sssmnet_node::pipeline::live::LiveBackend;
use sssmnet_node::pipeline::settings::PipelineSettings;
use sssmnet_node::ros::{FrameOutput, StereoBackend};
use sssmnet_node::sync::{stamp_ns, SyncedPair};

/// Generous: two shared CPU cores, a long training run beside us.
pub const TIMEOUT: Duration = Duration::from_secs(120);

/// The declared defaults on the CPU, learning as `online` says, swapping every 2 steps, the
/// trainer unbudgeted.
pub fn settings(online: bool) -> PipelineSettings {
    let mut s = PipelineSettings::from_params(&ParamStore::new()).unwrap();
    s.online_enabled = online;
    s.device = "cpu".into();
    s.online.steps_per_swap = 2;
    // No rests between steps: these tests count steps (`train_budget` and
    // `inference_priority` test the budget).
    s.train_share = 1.0;
    s.inference_priority = false;
    // They count steps on a machine their parallel tests share: at the lowest priority the
    // trainer would get only what those leave (`train_budget` tests the default's).
    s.train_niceness = 0;
    s
}

/// A freshly initialised `fast` network (the tests check plumbing, not accuracy).
pub fn model(seed: i64) -> Model {
    Model::new(&NetConfig::preset("fast").unwrap(), tch::Device::Cpu, seed).unwrap()
}

pub fn diag(b: &LiveBackend, key: &str) -> String {
    b.diagnostics().into_iter().find(|kv| kv.key == key).unwrap_or_else(|| panic!("diagnostics have no `{key}`")).value
}

/// Submits pairs far faster than inference (one every 10 ms, numbered from `k`) for `for_s`
/// seconds, draining the outputs.
pub fn flood(b: &LiveBackend, k: &mut i32, for_s: f64) {
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < for_s {
        b.submit(good_pair(*k));
        *k += 1;
        while b.try_next_output().is_some() {}
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A backend under a flood whose trainer has stepped twice: cheap steps (a 64x128 crop, one
/// intra-op thread each), every frame taken and admitted (admissions are part of the budget),
/// `train_share` and `inference_priority` as given. Returns the next pair number to submit.
pub fn flooded_trainer(train_share: f64, inference_priority: bool) -> (LiveBackend, i32) {
    let mut s = settings(true);
    s.train_share = train_share;
    s.inference_priority = inference_priority;
    s.train_threads = 1;
    s.inference_threads = 1;
    s.steps_per_frame = 1;
    s.online.novelty_gate = false;
    s.online.max_crop = (64, 128);
    let b = LiveBackend::start(model(0), &s).unwrap();
    let mut k = 0;
    let end = Instant::now() + TIMEOUT;
    while b.trainer_steps() < 2 {
        assert!(Instant::now() < end, "trainer never stepped: {:?}", b.diagnostics());
        flood(&b, &mut k, 0.5);
    }
    (b, k)
}

/// The frame number k of an output stamped 1000 + k s.
pub fn stamp_of(o: &FrameOutput) -> i32 {
    o.disparity.header.stamp.sec - 1000
}

/// Waits for the output of the pair with stamp 1000 + k s (earlier ones are discarded).
pub fn wait_output(b: &LiveBackend, k: i32) -> FrameOutput {
    let end = Instant::now() + TIMEOUT;
    while Instant::now() < end {
        while let Some(o) = b.try_next_output() {
            if stamp_of(&o) == k {
                return o;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!("no output for frame {k} within {TIMEOUT:?}: {:?}", b.diagnostics());
}

/// How many samples of a 32FC1 image are not finite.
pub fn non_finite_count(img: &Image) -> usize {
    img.data.chunks_exact(4).filter(|c| !f32::from_le_bytes([c[0], c[1], c[2], c[3]]).is_finite()).count()
}

pub const W: usize = 185;
pub const H: usize = 125;
/// Motorcycle's rig at 741x500.
pub const FULL_W: f64 = 741.0;
pub const FOCAL: f64 = 995.0;
pub const BASELINE: f64 = 0.193;
pub const CX_OFFSET: f64 = 31.1;
pub type Pair = SyncedPair<Image, CameraInfo>;

pub fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/motorcycle")
}

pub fn to_rgb8(img: &RgbImage) -> Vec<u8> {
    img.to_bytes()
}

/// The Motorcycle pair at W x H as rgb8 bytes (loaded once per test binary).
pub fn motorcycle() -> &'static (Vec<u8>, Vec<u8>) {
    static PAIR: OnceLock<(Vec<u8>, Vec<u8>)> = OnceLock::new();
    PAIR.get_or_init(|| {
        let load = |name: &str| {
            let img = load_rgb(&data_dir().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
            to_rgb8(&img.resize_area(W, H).unwrap())
        };
        (load("left.png"), load("right.png"))
    })
}

pub fn camera_info(stamp: Time, frame: &str, right: bool) -> CameraInfo {
    let s = W as f64 / FULL_W;
    let f = FOCAL * s;
    let cx = W as f64 / 2.0 + if right { CX_OFFSET * s } else { 0.0 };
    let cy = H as f64 / 2.0;
    let tx = if right { -f * BASELINE } else { 0.0 };
    CameraInfo {
        header: Header::new(stamp, frame),
        height: H as u32,
        width: W as u32,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [f, 0.0, cx, tx, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        ..Default::default()
    }
}

pub fn make_pair(k: i32, left: Image, right: Image) -> Pair {
    let stamp = Time { sec: 1000 + k, nanosec: 0 };
    let (mut left, mut right) = (left, right);
    left.header = Header::new(stamp, "left");
    right.header = Header::new(stamp, "right");
    SyncedPair {
        left,
        right,
        left_info: camera_info(stamp, "left", false),
        right_info: camera_info(stamp, "right", true),
        stamp_ns: stamp_ns(stamp.sec, stamp.nanosec),
        skew_ns: 0,
    }
}

/// The real Motorcycle pair with stamp 1000 + k s.
pub fn good_pair(k: i32) -> Pair {
    let (l, r) = motorcycle();
    let img = |px: &[u8]| Image::from_rgb8(Header::default(), W as u32, H as u32, px).unwrap();
    make_pair(k, img(l), img(r))
}

/// The threads of this process as the kernel lists them: name, and the fields of their
/// /proc/self/task/*/stat after the `(comm)` (state is the first; `proc(5)` numbers them from 3).
pub fn tasks() -> Vec<(String, Vec<String>)> {
    let mut out = Vec::new();
    for task in std::fs::read_dir("/proc/self/task").unwrap().flatten() {
        let comm = std::fs::read_to_string(task.path().join("comm")).unwrap_or_default();
        let stat = std::fs::read_to_string(task.path().join("stat")).unwrap_or_default();
        let fields = stat.rsplit_once(')').map_or("", |r| r.1).split_whitespace().map(String::from).collect();
        out.push((comm.trim_end().to_string(), fields));
    }
    out
}
