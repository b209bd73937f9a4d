//! The real `sssmnet node` binary, end to end, against independent Cyclone DDS peers (PyPI
//! `cyclonedds`, `node/tests/py/e2e_*.py`) with a real stereo pair (Middlebury 2014 Motorcycle,
//! `../shared/data/motorcycle`, downscaled; its rig f = 995 px, baseline 193 mm, cx_r - cx_l =
//! 31.1 px at 741x500, scaled with the image):
//! * `cyclone_camera_gets_an_accurate_disparity`: a Cyclone camera publishes the pair and its
//!   camera_infos, a Cyclone subscriber gets `disparity` with the input stamp, the size, f and T;
//!   the pixels equal the same weights' inference in this process (so nothing is lost or reordered
//!   on the way) and are scored against the ground truth (bounded with trained weights, below);
//!   SIGTERM ends the node with exit status 0.
//! * `parameters_pause_and_resume_the_trainer_then_sigterm_checkpoints`: a Cyclone parameter
//!   client sets `online_learning.enabled` false in the rmw_cyclonedds request layout (the
//!   trainer's `trainer_steps` on /diagnostics stops growing while disparities keep coming), then
//!   true in the plain (rmw_fastrtps) layout (it grows again); invalid values are refused with a
//!   reason; list/get answer. SIGTERM: exit status 0 and a loadable checkpoint in
//!   `checkpoint.dir` (none before: `checkpoint.interval_s` is 0); a restart resumes from it and
//!   skips a corrupt newer file.
//!
//! Weights: `$SSSMNET_E2E_WEIGHTS` if set, else `weights/realtime.safetensors` (the shipped ones of the default preset)
//! when present, else a 1-step checkpoint made here with `sssmnet train` (then accuracy is not
//! asserted, only shape, finiteness and agreement with in-process inference). With trained
//! weights, bad-3 must beat the best constant disparity on the same ground truth (any network
//! that sees structure does; no measured figure of the shipped weights is assumed), and
//! `$SSSMNET_E2E_MAX_BAD3` (percent) adds an absolute bound.
//!
//! Isolation as in `ros_dds.rs`: each test re-executes itself inside a fresh network namespace
//! (`unshare -rn`) whose only interface is `lo` with multicast on, plus a random ROS domain; the
//! node child process inherits the namespace.

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use sssmnet::image_io::{load_pfm, load_rgb, DisparityMap, RgbImage};
use sssmnet::{checkpoint, metrics};
use sssmnet_node::pipeline::settings::PipelineSettings;

mod common;

use common::{random_domain, repo_root, run_in_netns, run_peer};

const CHILD_ENV: &str = "SSSMNET_E2E_IN_NETNS";
const FULL_W: f64 = 741.0;
const FOCAL: f64 = 995.0;
const BASELINE: f64 = 0.193;
const CX_OFFSET: f64 = 31.1;

fn work_dir(test: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("node_e2e_{test}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The Motorcycle pair at w x h: rgb8 files for the peer, the images as the node decodes them, and
/// the ground truth in the node's convention (corrected for the principal-point offset).
struct Scene {
    w: usize,
    h: usize,
    scale: f64,
    left_file: PathBuf,
    right_file: PathBuf,
    left: RgbImage,
    right: RgbImage,
    gt: DisparityMap,
}

fn scene(dir: &Path, w: usize, h: usize) -> Scene {
    let data = repo_root().join("../shared/data/motorcycle");
    let scale = w as f64 / FULL_W;
    let load = |name: &str, file: &str| {
        let img = load_rgb(&data.join(name)).unwrap_or_else(|e| panic!("{name}: {e}")).resize_area(w, h).unwrap();
        let bytes = img.to_bytes();
        std::fs::write(dir.join(file), &bytes).unwrap();
        // Exactly what the node gets: the rgb8 bytes / 255.
        let data = bytes.iter().map(|&b| b as f32 / 255.0).collect();
        (RgbImage { width: w, height: h, data }, dir.join(file))
    };
    let (left, left_file) = load("left.png", "left.rgb");
    let (right, right_file) = load("right.png", "right.rgb");
    let mut gt = load_pfm(&data.join("disp_left.pfm")).unwrap().resize_nearest(w, h);
    gt.data.iter_mut().for_each(|d| *d += (CX_OFFSET * scale) as f32);
    Scene { w, h, scale, left_file, right_file, left, right, gt }
}

fn camera_args(s: &Scene, domain: u16) -> Vec<String> {
    [
        "--domain".to_string(),
        domain.to_string(),
        "--ns".into(),
        "/stereo".into(),
        "--left".into(),
        s.left_file.display().to_string(),
        "--right".into(),
        s.right_file.display().to_string(),
        "--width".into(),
        s.w.to_string(),
        "--height".into(),
        s.h.to_string(),
        "--focal".into(),
        (FOCAL * s.scale).to_string(),
        "--baseline".into(),
        BASELINE.to_string(),
        "--offset".into(),
        (CX_OFFSET * s.scale).to_string(),
    ]
    .into()
}

/// Trained weights if there are any (true), else a 1-step checkpoint trained here (false).
fn weights(dir: &Path) -> (PathBuf, bool) {
    if let Some(p) = std::env::var_os("SSSMNET_E2E_WEIGHTS") {
        return (PathBuf::from(p), true);
    }
    let shipped = repo_root().join("weights/realtime.safetensors");
    if shipped.exists() {
        return (shipped, true);
    }
    let out = dir.join("tiny_weights");
    let data = repo_root().join("../shared/data/motorcycle");
    let o = Command::new(env!("CARGO_BIN_EXE_sssmnet"))
        .args(["train", "--data"])
        .arg(&data)
        .args(["--steps", "1", "--crop-height", "64", "--crop-width", "128", "--out"])
        .arg(&out)
        .output()
        .expect("run sssmnet train");
    assert!(o.status.success(), "sssmnet train failed: {}", String::from_utf8_lossy(&o.stderr));
    (out.join("latest.safetensors"), false)
}

/// `--ros-args` for the node under /stereo on the CPU with `weights`, plus `-p` for each of
/// `params` (`name:=value`).
fn node_args(weights: &Path, params: &[&str]) -> Vec<String> {
    let mut args: Vec<String> = ["-r", "__ns:=/stereo", "-p", "device:=cpu", "-p"].map(String::from).into();
    args.push(format!("model.weights:={}", weights.display()));
    params.iter().for_each(|p| args.extend(["-p".to_string(), p.to_string()]));
    args
}

/// [`node_args`] with online learning on and checkpoints in `ckpt` every `interval_s`.
fn learning_node_args(weights: &Path, ckpt: &Path, interval_s: &str) -> Vec<String> {
    let dir = format!("checkpoint.dir:={}", ckpt.display());
    let interval = format!("checkpoint.interval_s:={interval_s}");
    node_args(weights, &["online_learning.enabled:=true", &dir, &interval])
}

/// The node as a child process; killed (SIGKILL) if a test fails before it is stopped.
struct NodeProcess {
    child: Child,
    log: PathBuf,
}

impl NodeProcess {
    fn start(domain: u16, ros_args: &[String], log: PathBuf) -> Self {
        let out = File::create(&log).unwrap();
        let child = Command::new(env!("CARGO_BIN_EXE_sssmnet"))
            .arg("node")
            .arg("--ros-args")
            .args(ros_args)
            .env("ROS_DOMAIN_ID", domain.to_string())
            .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            .env("RUST_LOG", "warn,rustdds=error,sssmnet=info,sssmnet_node=info")
            .stdin(Stdio::null())
            .stdout(out.try_clone().unwrap())
            .stderr(out)
            .spawn()
            .expect("start sssmnet node");
        Self { child, log }
    }

    fn log(&self) -> String {
        let mut s = String::new();
        let _ = File::open(&self.log).and_then(|mut f| f.read_to_string(&mut s));
        s
    }

    fn assert_running(&mut self) {
        if let Some(status) = self.child.try_wait().unwrap() {
            panic!("the node exited early ({status}):\n{}", self.log());
        }
    }

    /// SIGTERM, then waits (at most `timeout`) for the exit.
    fn terminate(&mut self, timeout: Duration) -> ExitStatus {
        self.signal("TERM", timeout).0
    }

    /// SIG`name`, then waits (at most `timeout`) for the exit; the status and how long it took.
    fn signal(&mut self, name: &str, timeout: Duration) -> (ExitStatus, Duration) {
        self.assert_running();
        let t0 = Instant::now();
        let kill = Command::new("kill").arg(format!("-{name}")).arg(self.child.id().to_string()).status();
        assert!(kill.expect("run kill").success());
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                return (status, t0.elapsed());
            }
            assert!(t0.elapsed() < timeout, "the node did not exit within {timeout:?} of SIG{name}:\n{}", self.log());
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for NodeProcess {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

fn checkpoints_in(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> =
        std::fs::read_dir(dir).map(|rd| rd.filter_map(|e| e.ok().map(|e| e.path())).collect()).unwrap_or_default();
    v.retain(|p| p.extension().is_some_and(|x| x == "safetensors"));
    v.sort();
    v
}

/// The lowest bad-3 (percent, all pixels with ground truth) any constant disparity reaches.
fn best_constant_bad3(gt: &DisparityMap) -> f64 {
    let valid: Vec<f32> = gt.data.iter().copied().filter(|d| d.is_finite() && *d > 0.0).collect();
    let top = valid.iter().copied().fold(0f32, f32::max);
    let bad = |c: f32| valid.iter().filter(|&&g| (g - c).abs() > 3.0).count();
    let best = (0..=(top * 4.0) as usize).map(|i| bad(i as f32 / 4.0)).min().unwrap_or(valid.len());
    100.0 * best as f64 / valid.len().max(1) as f64
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn cyclone_camera_gets_an_accurate_disparity() {
    if std::env::var_os(CHILD_ENV).is_none() {
        run_in_netns("cyclone_camera_gets_an_accurate_disparity", CHILD_ENV);
        return;
    }
    let t0 = Instant::now();
    let dir = work_dir("accuracy");
    let s = scene(&dir, 370, 250);
    let (weights, trained) = weights(&dir);
    let domain = random_domain();
    let ros_args = node_args(&weights, &["online_learning.enabled:=false"]);
    let mut node = NodeProcess::start(domain, &ros_args, dir.join("node.log"));
    let frames = 2;
    let mut args = camera_args(&s, domain);
    args.extend(["--frames".into(), frames.to_string(), "--out".into(), dir.display().to_string()]);
    let (ok, stdout) = run_peer("e2e_stereo.py", &args);
    node.assert_running();
    let status = node.terminate(Duration::from_secs(60));
    assert!(ok, "e2e_stereo.py: {stdout}\nnode log:\n{}", node.log());
    assert_eq!(status.code(), Some(0), "exit status after SIGTERM: {status}\n{}", node.log());
    assert!(node.log().contains("SIGTERM"), "{}", node.log());

    let result: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("result.json")).unwrap()).unwrap();
    let got = result["frames"].as_array().unwrap();
    assert_eq!(got.len(), frames);

    // The same weights and inference settings, in this process, on exactly the bytes the node
    // received.
    let mut model = checkpoint::load(&weights, tch::Device::Cpu).unwrap();
    PipelineSettings::default().configure_inference(&mut model);
    let (raw, _) = model.predict_images(&s.left, &s.right).unwrap();
    let offset = (CX_OFFSET * s.scale) as f32;
    let max_search = model.config().output_max_disparity() as f32;
    let (w, h) = (s.w as u64, s.h as u64);
    let constant_bad3 = best_constant_bad3(&s.gt);
    let max_bad3: Option<f64> = std::env::var("SSSMNET_E2E_MAX_BAD3").ok().map(|v| v.parse().expect("a percentage"));
    let mut report = Vec::new();
    for (i, fr) in got.iter().enumerate() {
        let num = |k: &str| fr[k].as_f64().unwrap_or_else(|| panic!("frame {i}: no `{k}`: {fr}"));
        assert_eq!(fr["stamp"], serde_json::json!([1000 + i, 123_456_789]), "frame {i} stamp");
        assert_eq!(fr["image_stamp"], fr["stamp"], "frame {i}: image stamp");
        assert_eq!(fr["frame_id"], "left_optical", "frame {i}: header is the left image's");
        assert_eq!((fr["width"].as_u64(), fr["height"].as_u64()), (Some(w), Some(h)), "frame {i} size");
        assert_eq!(fr["encoding"], "32FC1");
        assert_eq!(
            (fr["step"].as_u64(), fr["bytes"].as_u64(), fr["is_bigendian"].as_u64()),
            (Some(4 * w), Some(4 * w * h), Some(0))
        );
        assert!(close(num("f"), FOCAL * s.scale, 1e-3), "frame {i}: f {} != {}", num("f"), FOCAL * s.scale);
        assert!(close(num("t"), BASELINE, 1e-6), "frame {i}: T {} != {BASELINE}", num("t"));
        assert!(close(num("min_disparity"), offset as f64, 1e-3), "min_disparity {}", num("min_disparity"));
        assert!(
            close(num("max_disparity"), (max_search + offset) as f64, 1e-3),
            "max_disparity {}",
            num("max_disparity")
        );
        assert!(close(num("delta_d"), 1.0 / 16.0, 1e-9));
        let vw: Vec<u64> = fr["valid_window"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
        assert!(vw[0] + vw[2] == w && vw[1] == 0 && vw[3] == h, "valid_window {vw:?}");

        let bytes = std::fs::read(dir.join(format!("disp_{i}.bin"))).unwrap();
        let data: Vec<f32> = bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        assert!(data.iter().all(|d| d.is_finite()), "frame {i}: non-finite disparity (dense output expected)");
        let max_diff = data.iter().zip(&raw.data).map(|(d, r)| (d - (r + offset)).abs()).fold(0f32, f32::max);
        assert!(max_diff < 1e-2, "frame {i}: the node's disparity differs from in-process inference by {max_diff} px");
        let pred = DisparityMap { width: s.w, height: s.h, data };
        let m = metrics::evaluate(&pred, &s.gt, None);
        report.push((m.bad_3, m.epe));
        if trained {
            assert!(
                m.bad_3 < constant_bad3,
                "frame {i}: bad-3 {:.2} % not below a constant's {constant_bad3:.2} %",
                m.bad_3
            );
            if let Some(max) = max_bad3 {
                assert!(m.bad_3 < max, "frame {i}: bad-3 {:.2} % >= SSSMNET_E2E_MAX_BAD3 {max} %", m.bad_3);
            }
        }
    }
    println!(
        "accuracy: weights {} (trained: {trained}), {}x{}, (bad-3 %, EPE px) per frame {report:?}, \
         best constant bad-3 {constant_bad3:.2} %, {:.1}s",
        weights.display(),
        s.w,
        s.h,
        t0.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn parameters_pause_and_resume_the_trainer_then_sigterm_checkpoints() {
    if std::env::var_os(CHILD_ENV).is_none() {
        run_in_netns("parameters_pause_and_resume_the_trainer_then_sigterm_checkpoints", CHILD_ENV);
        return;
    }
    let t0 = Instant::now();
    let dir = work_dir("trainer");
    let s = scene(&dir, 185, 125);
    let (weights, _) = weights(&dir);
    let ckpt = dir.join("checkpoints");
    let domain = random_domain();
    let ros_args = learning_node_args(&weights, &ckpt, "0.0");
    let mut node = NodeProcess::start(domain, &ros_args, dir.join("node.log"));
    let mut outcomes = Vec::new();
    for (phase, layout) in [("pause", "cyclone"), ("resume", "plain")] {
        let mut args = camera_args(&s, domain);
        args.extend(["--phase", phase, "--layout", layout, "--node", "/stereo/sssmnet"].map(String::from));
        let (ok, stdout) = run_peer("e2e_trainer.py", &args);
        node.assert_running();
        assert!(ok, "{phase} ({layout} layout): {stdout}\nnode log:\n{}", node.log());
        outcomes.push(serde_json::from_str::<serde_json::Value>(stdout.trim()).expect("peer JSON"));
    }
    // The trainer was still paused when the resume phase started, where the pause phase left it.
    assert_eq!(outcomes[1]["steps_start"], outcomes[0]["steps_after_hold"], "{outcomes:?}");
    assert!(checkpoints_in(&ckpt).is_empty(), "checkpoint.interval_s 0 wrote {:?}", checkpoints_in(&ckpt));

    let status = node.terminate(Duration::from_secs(60));
    assert_eq!(status.code(), Some(0), "exit status after SIGTERM: {status}\n{}", node.log());
    let files = checkpoints_in(&ckpt);
    assert_eq!(files.len(), 1, "checkpoints after SIGTERM: {files:?}\n{}", node.log());
    let saved = checkpoint::load(&files[0], tch::Device::Cpu).expect("the final checkpoint loads");
    let initial = checkpoint::load(&weights, tch::Device::Cpu).unwrap();
    let (a, b) = (saved.vs.variables(), initial.vs.variables());
    assert!(a.iter().any(|(n, t)| !t.equal(&b[n])), "the final checkpoint holds the initial weights");

    // A restart with the same checkpoint.dir resumes from it, skipping a corrupt newer file.
    std::thread::sleep(Duration::from_millis(20));
    let corrupt = ckpt.join("sssmnet_9999999999999.safetensors");
    std::fs::write(&corrupt, b"not a checkpoint").unwrap();
    let mut again = NodeProcess::start(domain, &ros_args, dir.join("node2.log"));
    let end = Instant::now() + Duration::from_secs(60);
    while !again.log().contains("listening on") {
        again.assert_running();
        assert!(Instant::now() < end, "the restarted node never came up:\n{}", again.log());
        std::thread::sleep(Duration::from_millis(50));
    }
    let log = again.log();
    assert!(log.contains(&format!("resumed from checkpoint {}", files[0].display())), "{log}");
    assert!(log.contains(&format!("skipping checkpoint {}", corrupt.display())), "{log}");
    let status = again.terminate(Duration::from_secs(60));
    assert_eq!(status.code(), Some(0), "exit status after SIGTERM: {status}\n{}", again.log());
    println!("trainer: {outcomes:?}, checkpoint {}, {:.1}s", files[0].display(), t0.elapsed().as_secs_f64());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `image_transport: compressed` and `publish_point_cloud: true` (issue 13): a Cyclone camera
/// publishes PNG `CompressedImage`s as image_transport's compressed plugin does; the Cyclone
/// consumer gets `disparity` and `points2` for each frame and checks (e2e_outputs.py) that every
/// point reprojects to its pixel with depth f*T/d.
#[test]
fn compressed_camera_gets_disparity_and_point_cloud() {
    if std::env::var_os(CHILD_ENV).is_none() {
        run_in_netns("compressed_camera_gets_disparity_and_point_cloud", CHILD_ENV);
        return;
    }
    let dir = work_dir("outputs");
    let s = scene(&dir, 185, 125);
    let (weights, _) = weights(&dir);
    let domain = random_domain();
    let ros_args = node_args(
        &weights,
        &["online_learning.enabled:=false", "image_transport:=compressed", "publish_point_cloud:=true"],
    );
    let mut node = NodeProcess::start(domain, &ros_args, dir.join("node.log"));
    let mut args = camera_args(&s, domain);
    args.extend(["--frames".into(), "2".into()]);
    let (ok, stdout) = run_peer("e2e_outputs.py", &args);
    node.assert_running();
    let status = node.terminate(Duration::from_secs(60));
    assert!(ok, "e2e_outputs.py: {stdout}\nnode log:\n{}", node.log());
    assert_eq!(status.code(), Some(0), "exit status after SIGTERM: {status}\n{}", node.log());
    assert!(node.log().contains("/compressed"), "the node names the compressed topics:\n{}", node.log());
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 11: one of four SIGINT shutdowns after a flood took over 30 s. The real node, learning
/// online, flooded with 640x480 pairs at 30 Hz by a Cyclone camera (scripts/soak_peer.py), gets
/// SIGINT in the middle of the flood: it exits within the bound, with status 0 and its final
/// checkpoint when the trainer finished within the shutdown deadline (20 s), else with status 1
/// and a log line naming what it gave up on.
#[test]
fn sigint_during_a_640x480_flood_with_online_learning_exits_within_30_s() {
    if std::env::var_os(CHILD_ENV).is_none() {
        run_in_netns("sigint_during_a_640x480_flood_with_online_learning_exits_within_30_s", CHILD_ENV);
        return;
    }
    const BOUND: Duration = Duration::from_secs(30);
    let dir = work_dir("flood");
    let (weights, _) = weights(&dir);
    let ckpt = dir.join("checkpoints");
    let domain = random_domain();
    let ros_args = learning_node_args(&weights, &ckpt, "600.0");
    let mut node = NodeProcess::start(domain, &ros_args, dir.join("node.log"));
    let py_dir = repo_root().join("node/tests/py");
    let mut peer = Command::new(common::python())
        .arg(repo_root().join("scripts/soak_peer.py"))
        .args(["--domain", &domain.to_string(), "--node-pid", &node.child.id().to_string()])
        .arg("--data")
        .arg(repo_root().join("../shared/data/motorcycle"))
        .args(["--duration", "120", "--rate", "30", "--width", "640", "--height", "480", "--every", "1"])
        .args(["--capacity", "32"])
        .env("CYCLONEDDS_URI", format!("file://{}", py_dir.join("cyclonedds-lo.xml").display()))
        .env("PYTHONPATH", &py_dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("start soak_peer.py");
    // The peer prints a row a second once the flood runs (t_s rss sent outputs steps ...):
    // SIGINT after 8 of them, once the trainer has stepped (so that there is a final checkpoint).
    let mut rows = std::io::BufRead::lines(std::io::BufReader::new(peer.stdout.take().unwrap()));
    let (mut flooding, mut steps) = (0, 0);
    while flooding < 8 || steps == 0 {
        let line = match rows.next() {
            Some(Ok(line)) => line,
            _ => panic!("the peer ended before the flood ({:?}):\n{}", peer.wait(), node.log()),
        };
        println!("[soak_peer.py] {line}");
        if let Some(n) = line.split_whitespace().nth(4).and_then(|v| v.parse::<u64>().ok()) {
            (flooding, steps) = (flooding + 1, n);
        }
    }
    let (status, took) = node.signal("INT", BOUND);
    let _ = peer.kill();
    let _ = peer.wait();
    let log = node.log();
    assert!(log.contains("SIGINT: shutting down"), "{log}");
    let checkpoints = checkpoints_in(&ckpt);
    match status.code() {
        Some(0) => {
            assert!(log.contains("shutdown: pipeline stopped"), "{log}");
            assert_eq!(checkpoints.len(), 1, "the final checkpoint: {checkpoints:?}\n{log}");
            checkpoint::load(&checkpoints[0], tch::Device::Cpu).expect("the final checkpoint loads");
        }
        Some(1) => assert!(log.contains("shutdown: gave up after"), "{log}"),
        _ => panic!("exit status after SIGINT: {status}\n{log}"),
    }
    let waited: Vec<&str> = log.lines().filter(|l| l.contains("shutdown: ")).collect();
    println!("flood: exit {status} {:.1} s after SIGINT; {waited:?}", took.as_secs_f64());
    let _ = std::fs::remove_dir_all(&dir);
}
