//! End-to-end tests of `sssmnet replay`: the real binary over real bags.
//!
//! Input bags are written in Python with `rosbags` (`node/tests/py/replay_bags.py write`): the
//! Middlebury 2014 Motorcycle pair downscaled to tiny frames (185x125 and 231x156) with the camera
//! model scaled to match, so that every run takes well under a second. Output bags are read back
//! with this repository's reader *and* with the two Python libraries (`rosbags` with the Humble
//! typestore, and `mcap_ros2.reader.read_ros2_messages`; `replay_bags.py dump`).
//!
//! Weights: a one-step checkpoint trained here with `sssmnet train` (once per test process), so the
//! tests never depend on the shipped `weights/fast.safetensors`. Accuracy is therefore meaningless;
//! what is checked is the plumbing: frames, stamps, message fields, drops, exit codes, reports.
//!
//! Needs the project's Python venv (`.venv/bin/python`, set up by `scripts/env.sh`; override with
//! `SSSMNET_PYTHON`) and the data in `../shared/data/motorcycle`.
//!
//!     cargo test --release -p sssmnet-node --test replay -- --test-threads=1

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use common::sssmnet;
use serde_json::{json, Value};
use sssmnet_msgs::bag::BagReader;
use sssmnet_msgs::sensor_msgs::{CameraInfo, Image};
use sssmnet_msgs::stereo_msgs::DisparityImage;
use sssmnet_msgs::RosMessage;

const LEFT_IMAGE: &str = "/stereo/left/image_rect";
const RIGHT_IMAGE: &str = "/stereo/right/image_rect";
const LEFT_INFO: &str = "/stereo/left/camera_info";
const RIGHT_INFO: &str = "/stereo/right/camera_info";
const GT: &str = "/stereo/disparity_gt";
const DISPARITY: &str = "/stereo/disparity";
const DEPTH: &str = "/stereo/depth";
const INPUT_TOPICS: [&str; 5] = [LEFT_INFO, LEFT_IMAGE, RIGHT_INFO, RIGHT_IMAGE, GT];

/// Stamps with non-zero nanoseconds everywhere, so that a lost or rounded nanosecond shows.
const FIRST_STAMP: i64 = 1_700_000_000_000_000_013;
const PERIOD: i64 = 100_000_007;
const SMALL: [u32; 2] = [185, 125];
const LARGER: [u32; 2] = [231, 156];

// ------------------------------------------------------------------------------------------------
// Harness

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").canonicalize().expect("repository root")
}

fn motorcycle_data() -> PathBuf {
    let d = repo_root().join("../shared/data/motorcycle");
    assert!(
        d.join("left.png").is_file() && d.join("disp_left.pfm").is_file(),
        "the Motorcycle data is missing at {} (see ../shared/README.md)",
        d.display()
    );
    d
}

/// The project venv's Python with rosbags, mcap_ros2, numpy and cv2; fails clearly without it.
fn python() -> &'static Path {
    static PY: OnceLock<PathBuf> = OnceLock::new();
    PY.get_or_init(|| {
        let py = std::env::var_os("SSSMNET_PYTHON")
            .map(PathBuf::from)
            .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python"));
        assert!(
            py.exists(),
            "no Python venv at {}: run `source scripts/env.sh` from the repository root (it creates .venv \
             with rosbags, mcap, mcap-ros2-support, numpy, cv2), or set SSSMNET_PYTHON",
            py.display()
        );
        let probe = Command::new(&py)
            .args(["-c", "import rosbags.highlevel, mcap_ros2.reader, numpy, cv2"])
            .output()
            .unwrap_or_else(|e| panic!("cannot run {}: {e}", py.display()));
        assert!(
            probe.status.success(),
            "{} lacks the bag tools (rosbags, mcap_ros2, numpy, cv2): {}\ninstall them with \
             `source scripts/env.sh` (scripts/requirements-dev.txt)",
            py.display(),
            String::from_utf8_lossy(&probe.stderr)
        );
        py
    })
}

fn helper() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/replay_bags.py")
}

/// A fresh, empty directory for one test.
fn scratch(name: &str) -> PathBuf {
    common::scratch("replay-tests", name)
}

/// A one-step checkpoint (tiny crops: seconds on a CPU), trained once per test process.
fn weights() -> &'static Path {
    static W: OnceLock<PathBuf> = OnceLock::new();
    W.get_or_init(|| {
        let dir = scratch("weights");
        let out = sssmnet()
            .arg("train")
            .arg("--data")
            .arg(motorcycle_data())
            .args(["--steps", "1", "--crop-height", "64", "--crop-width", "128", "--threads", "1"])
            .arg("--out")
            .arg(&dir)
            .output()
            .expect("running sssmnet train");
        let path = dir.join("latest.safetensors");
        assert!(
            out.status.success() && path.is_file(),
            "sssmnet train failed ({}):\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
        path
    })
}

fn stamp(i: usize) -> i64 {
    FIRST_STAMP + i as i64 * PERIOD
}

/// Frame specs for `replay_bags.py write`: `sizes[i]` for frame i, stamped `stamp(i)`.
fn frames(sizes: &[[u32; 2]]) -> Vec<Value> {
    sizes.iter().enumerate().map(|(i, s)| json!({"size": s, "stamp_ns": stamp(i)})).collect()
}

/// Writes an input bag with rosbags; returns what the writer reports (stamps, right P per frame).
fn write_bag(dir: &Path, name: &str, mut spec: Value) -> (PathBuf, Value) {
    spec["data"] = json!(motorcycle_data());
    let spec_path = dir.join(format!("{name}.spec.json"));
    std::fs::write(&spec_path, spec.to_string()).unwrap();
    let bag = dir.join(name);
    let out = Command::new(python()).arg(helper()).arg("write").arg(&spec_path).arg(&bag).output().unwrap();
    assert!(out.status.success(), "writing {name} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let report: Value = serde_json::from_slice(&out.stdout).expect("writer report");
    (bag, report)
}

/// Reads a bag back with rosbags and mcap_ros2 (see `replay_bags.py dump`).
fn python_dump(bag: &Path) -> Value {
    let out_json = bag.with_extension("dump.json");
    let out = Command::new(python()).arg(helper()).arg("dump").arg(bag).arg(&out_json).output().unwrap();
    assert!(
        out.status.success(),
        "the Python bag libraries could not read {}:\n{}",
        bag.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(&out_json).unwrap()).unwrap()
}

struct Run {
    out: Output,
    stdout: String,
    stderr: String,
    /// The `--summary` JSON (absent when the run failed before writing it).
    summary: Option<Value>,
}

impl Run {
    fn summary(&self) -> &Value {
        self.summary.as_ref().unwrap_or_else(|| panic!("no --summary written\nstderr:\n{}", self.stderr))
    }

    fn assert_no_panic(&self) {
        assert!(
            !self.stderr.contains("panicked") && self.out.status.code().is_some_and(|c| c != 101),
            "sssmnet panicked or was killed ({}):\n{}",
            self.out.status,
            self.stderr
        );
    }

    fn assert_ok(&self) {
        self.assert_no_panic();
        assert!(self.out.status.success(), "replay failed ({}):\n{}\n{}", self.out.status, self.stdout, self.stderr);
    }

    /// `pairs_dropped` of the summary as reason -> count.
    fn drops(&self) -> BTreeMap<String, u64> {
        let d = self.summary()["pairs_dropped"].as_object().expect("pairs_dropped is an object");
        d.iter().map(|(k, v)| (k.clone(), v.as_u64().expect("a count"))).collect()
    }
}

/// `sssmnet replay BAG --out OUT` with the test weights, one thread, a summary, and (unless the
/// test is about learning) online learning off.
fn replay(bag: &Path, out: &Path, learning: bool, extra: &[&str]) -> Run {
    replay_to(bag, Some(out), &out.with_extension("summary.json"), learning, extra)
}

/// [`replay`], writing an output bag only where `out` is given.
fn replay_to(bag: &Path, out: Option<&Path>, summary_path: &Path, learning: bool, extra: &[&str]) -> Run {
    let _ = std::fs::remove_file(summary_path);
    let mut cmd = sssmnet();
    cmd.arg("replay").arg(bag).arg("--summary").arg(summary_path);
    if let Some(out) = out {
        cmd.arg("--out").arg(out);
    }
    cmd.arg("--set").arg(format!("model.weights={}", weights().display())).args(["--threads", "1"]);
    if !learning {
        cmd.args(["--set", "online_learning.enabled=false"]);
    }
    let out = cmd.args(extra).output().expect("running sssmnet replay");
    let summary = std::fs::read_to_string(summary_path).ok().map(|s| serde_json::from_str(&s).expect("summary JSON"));
    Run {
        stdout: String::from_utf8_lossy(&out.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
        out,
        summary,
    }
}

/// A message as this repository's reader returns it.
#[derive(Debug, Clone, PartialEq)]
struct Msg {
    log_time: u64,
    publish_time: u64,
    data: Vec<u8>,
}

/// Every message of a bag per topic, in log-time order; fails on any read error (damage included).
fn read_all(bag: &Path) -> BTreeMap<String, Vec<Msg>> {
    let reader = BagReader::open(bag).unwrap_or_else(|e| panic!("opening {}: {e}", bag.display()));
    let mut out: BTreeMap<String, Vec<Msg>> = BTreeMap::new();
    for t in reader.topics() {
        out.entry(t.name.clone()).or_default();
    }
    for m in reader.messages() {
        let m = m.unwrap_or_else(|e| panic!("reading {}: {e}", bag.display()));
        out.entry(m.topic).or_default().push(Msg { log_time: m.log_time, publish_time: m.publish_time, data: m.data });
    }
    out
}

fn disparities(msgs: &BTreeMap<String, Vec<Msg>>) -> Vec<DisparityImage> {
    msgs.get(DISPARITY)
        .expect("the output bag has the disparity topic")
        .iter()
        .map(|m| DisparityImage::decode(&m.data).expect("DisparityImage decodes"))
        .collect()
}

fn images(msgs: &BTreeMap<String, Vec<Msg>>, topic: &str) -> Vec<Image> {
    msgs[topic].iter().map(|m| Image::decode(&m.data).expect("Image decodes")).collect()
}

/// Every input message is in the output, unchanged (bytes, log and publish time, order).
fn assert_inputs_copied(input: &BTreeMap<String, Vec<Msg>>, output: &BTreeMap<String, Vec<Msg>>) {
    for (topic, msgs) in input {
        let got = output.get(topic).unwrap_or_else(|| panic!("output lacks input topic {topic}"));
        assert_eq!(got.len(), msgs.len(), "{topic}: message count in the output");
        assert!(got == msgs, "{topic}: input messages are not copied unchanged");
    }
}

fn disparity_stamps(d: &[DisparityImage]) -> Vec<i64> {
    d.iter().map(|m| m.header.stamp.as_nanos()).collect()
}

// ------------------------------------------------------------------------------------------------
// 1. Frames in = frames out, stamps preserved

#[test]
fn every_pair_gives_one_output_with_its_stamp() {
    let dir = scratch("frames_in_out");
    // 20 frames in several zstd chunks (rosbags' writer), like a recorded bag.
    let (bag, _) = write_bag(
        &dir,
        "in.mcap",
        json!({"frames": frames(&[SMALL; 20]), "chunk_size": 250_000, "compression": "zstd"}),
    );
    let out = dir.join("out.mcap");
    let run = replay(&bag, &out, false, &[]);
    run.assert_ok();
    let s = run.summary();
    assert_eq!(s["frames_in"], 20, "summary: {s}");
    assert_eq!(s["frames_out"], 20, "summary: {s}");
    assert!(run.drops().is_empty(), "no drops expected: {s}");
    assert!(s["damage"].is_null(), "summary: {s}");
    assert!(run.stdout.contains("frames in 20, frames out 20"), "stdout:\n{}", run.stdout);

    let input = read_all(&bag);
    assert_eq!(input.keys().map(String::as_str).collect::<std::collections::BTreeSet<_>>(), INPUT_TOPICS.into());
    assert!(input.values().all(|m| m.len() == 20), "20 messages on every input topic");
    let output = read_all(&out);
    assert_inputs_copied(&input, &output);
    let left_stamps: Vec<i64> = images(&input, LEFT_IMAGE).iter().map(|i| i.header.stamp.as_nanos()).collect();
    assert_eq!(left_stamps, (0..20).map(stamp).collect::<Vec<_>>());
    let disp = disparities(&output);
    assert_eq!(disp.len(), 20, "one /stereo/disparity per input pair");
    assert_eq!(disparity_stamps(&disp), left_stamps, "output stamps = input stamps, in order");
    // Log and publish time of each output are its input's (the bag's time, not the wall clock).
    for (m, t) in output[DISPARITY].iter().zip(&left_stamps) {
        assert_eq!((m.log_time, m.publish_time), (*t as u64, *t as u64));
    }
    // publish_depth defaults to true: one depth image per pair, same stamps.
    let depth = images(&output, DEPTH);
    assert_eq!(depth.iter().map(|i| i.header.stamp.as_nanos()).collect::<Vec<_>>(), left_stamps);
    for (d, img) in disp.iter().zip(&depth) {
        assert_eq!((d.image.width, d.image.height), (SMALL[0], SMALL[1]));
        assert_eq!((img.width, img.height, img.encoding.as_str()), (SMALL[0], SMALL[1], "32FC1"));
    }
    assert_eq!(output.len(), input.len() + 2, "outputs: disparity and depth only: {:?}", output.keys());
}

#[test]
fn without_out_no_bag_is_written_and_the_accuracy_is_the_same() {
    let dir = scratch("no_out");
    let (bag, _) = write_bag(&dir, "in.mcap", json!({"frames": frames(&[SMALL; 6])}));
    let with = replay(&bag, &dir.join("out.mcap"), false, &[]);
    with.assert_ok();
    let without = replay_to(&bag, None, &dir.join("no_out.summary.json"), false, &[]);
    without.assert_ok();
    let (a, b) = (with.summary(), without.summary());
    assert!(b["out"].is_null(), "summary: {b}");
    for key in ["frames_in", "frames_out", "pairs_dropped", "mean"] {
        assert_eq!(a[key], b[key], "`{key}` differs with and without --out");
    }
    assert_eq!(b["frames_out"], 6, "summary: {b}");
    assert!(!b["mean"].is_null(), "the bag has ground truth: {b}");
    let mut bags: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.ends_with(".mcap"))
        .collect();
    bags.sort();
    assert_eq!(bags, ["in.mcap", "out.mcap"], "only --out writes a bag");
}

// ------------------------------------------------------------------------------------------------
// 2. Output bags read back by rosbags and mcap_ros2, every DisparityImage field

fn f32_bits(v: &Value) -> f32 {
    f32::from_bits(v.as_u64().expect("float32 bits") as u32)
}

/// One DisparityImage as dumped by Python equals what this repository decodes, field by field.
fn assert_same_disparity(lib: &str, i: usize, py: &Value, rs: &DisparityImage, log_time: u64) {
    let ctx = format!("{lib}, /stereo/disparity #{i}");
    assert_eq!(py["log_time"], log_time, "{ctx}: log time");
    assert_eq!(py["stamp_sec"], rs.header.stamp.sec, "{ctx}: header.stamp.sec");
    assert_eq!(py["stamp_nanosec"], rs.header.stamp.nanosec, "{ctx}: header.stamp.nanosec");
    assert_eq!(py["frame_id"], rs.header.frame_id.as_str(), "{ctx}: header.frame_id");
    assert_eq!(py["image_stamp_sec"], rs.image.header.stamp.sec, "{ctx}: image.header.stamp.sec");
    assert_eq!(py["image_stamp_nanosec"], rs.image.header.stamp.nanosec, "{ctx}: image.header.stamp.nanosec");
    assert_eq!(py["image_frame_id"], rs.image.header.frame_id.as_str(), "{ctx}: image.header.frame_id");
    assert_eq!(py["height"], rs.image.height, "{ctx}: image.height");
    assert_eq!(py["width"], rs.image.width, "{ctx}: image.width");
    assert_eq!(py["encoding"], rs.image.encoding.as_str(), "{ctx}: image.encoding");
    assert_eq!(py["is_bigendian"], rs.image.is_bigendian, "{ctx}: image.is_bigendian");
    assert_eq!(py["step"], rs.image.step, "{ctx}: image.step");
    let hex: String = rs.image.data.iter().map(|b| format!("{b:02x}")).collect();
    assert!(py["data_hex"].as_str() == Some(hex.as_str()), "{ctx}: image.data differs");
    for (key, v) in [
        ("f_bits", rs.f),
        ("t_bits", rs.t),
        ("min_disparity_bits", rs.min_disparity),
        ("max_disparity_bits", rs.max_disparity),
        ("delta_d_bits", rs.delta_d),
    ] {
        assert_eq!(f32_bits(&py[key]).to_bits(), v.to_bits(), "{ctx}: {key} ({} vs {v})", f32_bits(&py[key]));
    }
    let w = &rs.valid_window;
    assert_eq!(
        py["valid_window"],
        json!([w.x_offset, w.y_offset, w.height, w.width, w.do_rectify]),
        "{ctx}: valid_window"
    );
}

/// Both Python libraries read `out` and agree with this repository's reader on every topic's
/// count and stamps and on every field of every DisparityImage.
fn assert_python_reads_back(out: &Path) -> Value {
    let dump = python_dump(out);
    let rust = read_all(out);
    let disp = disparities(&rust);
    for lib in ["rosbags", "mcap_ros2"] {
        let d = &dump[lib];
        for (topic, msgs) in &rust {
            assert_eq!(d["counts"][topic].as_u64().unwrap_or(0), msgs.len() as u64, "{lib}: {topic} count");
        }
        assert_eq!(d["counts"].as_object().unwrap().len(), rust.len(), "{lib}: topics {}", d["counts"]);
        assert_eq!(d["types"][DISPARITY], "stereo_msgs/msg/DisparityImage", "{lib}");
        assert_eq!(d["stamps"][DISPARITY], json!(disparity_stamps(&disp)), "{lib}: disparity stamps");
        assert_eq!(d["stamps"][DISPARITY], d["stamps"][LEFT_IMAGE], "{lib}: disparity stamps = left image stamps");
        let py = d["disparity"].as_array().unwrap();
        assert_eq!(py.len(), disp.len(), "{lib}: disparity messages");
        for (i, ((p, r), m)) in py.iter().zip(&disp).zip(&rust[DISPARITY]).enumerate() {
            assert_same_disparity(lib, i, p, r, m.log_time);
        }
    }
    dump
}

/// The DisparityImage conventions against the inputs of the same frame.
fn assert_conventions(input: &BTreeMap<String, Vec<Msg>>, disp: &[DisparityImage]) {
    let left = images(input, LEFT_IMAGE);
    let right_infos: Vec<CameraInfo> =
        input[RIGHT_INFO].iter().map(|m| CameraInfo::decode(&m.data).expect("CameraInfo decodes")).collect();
    assert_eq!(disp.len(), left.len());
    for ((d, l), ri) in disp.iter().zip(&left).zip(&right_infos) {
        assert_eq!(d.header, l.header, "DisparityImage header = left image header (stamp and frame_id)");
        assert_eq!(d.image.header, l.header, "the disparity image's header too");
        assert_eq!(d.f, ri.p[0] as f32, "f = right P[0]");
        assert_eq!(d.t, (-ri.p[3] / ri.p[0]) as f32, "T = -P[3]/P[0] of the right camera_info");
        assert!((d.t - 0.193).abs() < 1e-6, "T is the 193 mm baseline, got {}", d.t);
        assert_eq!((d.image.width, d.image.height), (l.width, l.height));
        assert_eq!((d.image.encoding.as_str(), d.image.step, d.image.is_bigendian), ("32FC1", 4 * l.width, 0));
        assert_eq!(d.image.data.len(), (4 * l.width * l.height) as usize);
        assert_eq!(d.delta_d, 1.0 / 16.0);
        let v = &d.valid_window;
        assert!(v.y_offset == 0 && v.height == l.height && v.x_offset + v.width == l.width, "valid_window {v:?}");
        assert!(d.min_disparity < d.max_disparity, "disparity range {}..{}", d.min_disparity, d.max_disparity);
    }
}

#[test]
fn output_bags_are_read_back_by_rosbags_and_mcap_ros2() {
    let dir = scratch("python_read_back");
    let (bag, report) = write_bag(&dir, "in.mcap", json!({"frames": frames(&[SMALL; 4])}));
    let input = read_all(&bag);
    // The writer's own record of the camera model agrees with what is in the bag.
    let p0 = CameraInfo::decode(&input[RIGHT_INFO][0].data).unwrap().p;
    let written: Vec<f64> = report["right_p"][0].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(written.len(), 12);
    for (a, b) in p0.iter().zip(&written) {
        assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "right P: bag {p0:?}, writer {written:?}");
    }

    // A single .mcap file.
    let out_file = dir.join("out.mcap");
    let run = replay(&bag, &out_file, false, &[]);
    run.assert_ok();
    assert_eq!((run.summary()["frames_in"].as_u64(), run.summary()["frames_out"].as_u64()), (Some(4), Some(4)));
    let dump = assert_python_reads_back(&out_file);
    assert_eq!(dump["is_dir"], false);
    let from_file = read_all(&out_file);
    assert_inputs_copied(&input, &from_file);
    assert_conventions(&input, &disparities(&from_file));

    // No extension: a rosbag2 directory with metadata.yaml, which rosbags' rosbag2 reader uses.
    let out_dir = dir.join("outbag");
    let run = replay(&bag, &out_dir, false, &[]);
    run.assert_ok();
    assert!(out_dir.is_dir(), "--out without extension makes a directory");
    assert!(out_dir.join("metadata.yaml").is_file(), "the bag directory has metadata.yaml");
    assert!(out_dir.join("outbag_0.mcap").is_file(), "the bag directory holds outbag_0.mcap");
    let dump = assert_python_reads_back(&out_dir);
    assert_eq!((dump["is_dir"].as_bool(), dump["metadata_yaml"].as_bool()), (Some(true), Some(true)));
    let meta = BagReader::open(&out_dir).unwrap().metadata().cloned().expect("metadata.yaml parsed");
    assert_eq!(meta.storage_identifier, "mcap");
    assert_eq!(meta.relative_file_paths, vec!["outbag_0.mcap".to_string()]);
    let count = |name: &str| meta.topics.iter().find(|t| t.name == name).map(|t| t.message_count);
    assert_eq!(count(DISPARITY), Some(4));
    assert_eq!(count(LEFT_IMAGE), Some(4));
    assert_eq!(meta.message_count, 4 * 5 + 4 * 2, "5 input and 2 output messages per frame");
    let from_dir = read_all(&out_dir);
    assert_inputs_copied(&input, &from_dir);
    // Deterministic: the file and the directory hold the same messages.
    assert!(from_dir == from_file, "the .mcap and the directory outputs differ");
}

// ------------------------------------------------------------------------------------------------
// 3. Truncated input

#[test]
fn truncated_bag_processes_what_is_intact_and_fails_unless_allowed() {
    let dir = scratch("truncated");
    // Chunks of about one frame, so that the intact part holds whole frames.
    let (bag, _) = write_bag(
        &dir,
        "in.mcap",
        json!({"frames": frames(&[SMALL; 20]), "chunk_size": 250_000, "compression": "zstd"}),
    );
    let bytes = std::fs::read(&bag).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();

    let out = dir.join("out.mcap");
    let run = replay(&cut, &out, false, &[]);
    run.assert_no_panic();
    assert!(!run.out.status.success(), "a truncated bag must fail without --allow-truncated:\n{}", run.stderr);
    assert!(
        run.stderr.contains("truncated") && run.stderr.contains("cut.mcap") && run.stderr.contains("--allow-truncated"),
        "the error names the truncation, the file and the way out:\n{}",
        run.stderr
    );
    let s = run.summary();
    assert!(s["damage"].as_str().is_some_and(|d| d.contains("truncated")), "summary: {s}");
    let n = s["frames_out"].as_u64().unwrap();
    assert!(n > 0 && n < 20, "the frames before the cut are processed: {n}");
    assert_eq!(s["frames_in"].as_u64(), Some(n), "every intact pair is processed: {s}");
    assert!(run.drops().is_empty(), "{s}");

    // The output is complete and readable (no damage), with the frames before the cut.
    let output = read_all(&out);
    let disp = disparities(&output);
    assert_eq!(disp.len() as u64, n);
    assert_eq!(disparity_stamps(&disp), (0..n as usize).map(stamp).collect::<Vec<_>>());
    let left = images(&output, LEFT_IMAGE);
    assert!(left.len() as u64 >= n, "the intact input messages are copied");
    assert_eq!(python_dump(&out)["rosbags"]["counts"][DISPARITY].as_u64(), Some(n));

    let out2 = dir.join("out_allowed.mcap");
    let run = replay(&cut, &out2, false, &["--allow-truncated"]);
    run.assert_ok();
    assert!(run.stderr.contains("ended early"), "a warning is still printed:\n{}", run.stderr);
    assert_eq!(run.summary()["frames_out"].as_u64(), Some(n));
    assert_eq!(disparities(&read_all(&out2)).len() as u64, n);
}

#[test]
fn unreadable_chunk_is_not_accepted_as_truncation() {
    let dir = scratch("unsupported_chunk");
    let (bag, _) = write_bag(
        &dir,
        "in.mcap",
        json!({"frames": frames(&[SMALL; 20]), "chunk_size": 250_000, "compression": "zstd"}),
    );
    // An intact file whose middle chunk names an unknown compression (same length, so the file
    // stays well-formed; the chunk CRC covers the uncompressed data only).
    let mut bytes = std::fs::read(&bag).unwrap();
    let pattern = b"\x04\x00\x00\x00zstd";
    let at = (bytes.len() * 4 / 10..bytes.len() - pattern.len())
        .find(|&i| &bytes[i..i + pattern.len()] == pattern)
        .expect("a zstd chunk in the second half");
    bytes[at + 4..at + 8].copy_from_slice(b"zsxd");
    let odd = dir.join("odd.mcap");
    std::fs::write(&odd, &bytes).unwrap();

    for allow in [false, true] {
        let out = dir.join(format!("out_{allow}.mcap"));
        let run = replay(&odd, &out, false, if allow { &["--allow-truncated"] } else { &[] });
        run.assert_no_panic();
        assert!(!run.out.status.success(), "an unsupported chunk is not truncation (allow = {allow}):\n{}", run.stderr);
        assert!(run.stderr.contains("unsupported") && run.stderr.contains("zsxd"), "{}", run.stderr);
        // What could be read is still processed and the output is a complete bag.
        let n = disparities(&read_all(&out)).len();
        assert!(n > 0 && n < 20, "{n} frames before the unreadable chunk");
    }
}

// ------------------------------------------------------------------------------------------------
// 4. Bad frames: counted drops, the others processed, no panic

/// Images in = 2 x pairs out + images dropped: every image is accounted for exactly once.
fn assert_accounting(run: &Run, frames_in: u64) {
    let s = run.summary();
    let dropped: u64 = run.drops().values().sum();
    let out = s["frames_out"].as_u64().unwrap();
    assert_eq!(
        2 * frames_in,
        2 * out + dropped,
        "each of the {} images is either output or dropped once: {s}",
        2 * frames_in
    );
}

#[test]
fn unsupported_encoding_is_a_counted_drop() {
    let dir = scratch("bad_encoding");
    let mut f = frames(&[SMALL; 5]);
    f[2]["left_encoding"] = json!("yuv422");
    let (bag, _) = write_bag(&dir, "in.mcap", json!({ "frames": f }));
    let out = dir.join("out.mcap");
    let run = replay(&bag, &out, false, &[]);
    run.assert_ok();
    assert!(run.stderr.contains("yuv422"), "the log names the encoding:\n{}", run.stderr);
    let s = run.summary();
    assert_eq!((s["frames_in"].as_u64(), s["frames_out"].as_u64()), (Some(5), Some(4)), "{s}");
    // Both images of the pair are dropped, and counted.
    assert_eq!(run.drops(), BTreeMap::from([("unsupported_encoding".to_string(), 2)]), "{s}");
    assert_accounting(&run, 5);
    assert!(run.stdout.contains("unsupported_encoding"), "stdout:\n{}", run.stdout);
    let disp = disparities(&read_all(&out));
    assert_eq!(disparity_stamps(&disp), [0, 1, 3, 4].map(stamp).to_vec());
}

#[test]
fn size_mismatch_is_a_counted_drop() {
    let dir = scratch("size_mismatch");
    let mut f = frames(&[SMALL; 5]);
    f[3]["right_size"] = json!([SMALL[0] - 8, SMALL[1]]);
    let (bag, _) = write_bag(&dir, "in.mcap", json!({ "frames": f }));
    let out = dir.join("out.mcap");
    let run = replay(&bag, &out, false, &[]);
    run.assert_ok();
    let s = run.summary();
    assert_eq!((s["frames_in"].as_u64(), s["frames_out"].as_u64()), (Some(5), Some(4)), "{s}");
    assert_eq!(run.drops(), BTreeMap::from([("size_mismatch".to_string(), 2)]), "{s}");
    assert_accounting(&run, 5);
    assert!(run.stdout.contains("size_mismatch"), "stdout:\n{}", run.stdout);
    let disp = disparities(&read_all(&out));
    assert_eq!(disparity_stamps(&disp), [0, 1, 2, 4].map(stamp).to_vec());
}

#[test]
fn missing_camera_info_drops_everything_cleanly() {
    let dir = scratch("no_camera_info");
    let (bag, _) = write_bag(&dir, "in.mcap", json!({"frames": frames(&[SMALL; 3]), "right_info": false}));
    let out = dir.join("out.mcap");
    let run = replay(&bag, &out, false, &[]);
    // Not an error: the bag was read completely; nothing could be paired with a camera model.
    run.assert_ok();
    let s = run.summary();
    assert_eq!((s["frames_in"].as_u64(), s["frames_out"].as_u64()), (Some(3), Some(0)), "{s}");
    assert_eq!(run.drops(), BTreeMap::from([("no_camera_info".to_string(), 6)]), "{s}");
    assert!(run.stdout.contains("frames out 0") && run.stdout.contains("no_camera_info"), "stdout:\n{}", run.stdout);
    assert!(!run.stdout.contains("MEAN"), "no metrics without frames:\n{}", run.stdout);
    let input = read_all(&bag);
    assert!(!input.contains_key(RIGHT_INFO));
    let output = read_all(&out);
    assert_inputs_copied(&input, &output);
    assert!(disparities(&output).is_empty());
}

// ------------------------------------------------------------------------------------------------
// 5. Resolution changes, with online learning

#[test]
fn resolution_change_with_online_learning() {
    let dir = scratch("resolution_change");
    let sizes = [SMALL, SMALL, SMALL, LARGER, LARGER, LARGER];
    let (bag, _) = write_bag(&dir, "in.mcap", json!({ "frames": frames(&sizes) }));
    let out = dir.join("out.mcap");
    let report = dir.join("report");
    let run = replay(&bag, &out, true, &["--adapt-steps", "1", "--report", report.to_str().unwrap()]);
    run.assert_ok();
    let s = run.summary();
    assert_eq!((s["frames_in"].as_u64(), s["frames_out"].as_u64()), (Some(6), Some(6)), "{s}");
    assert!(run.drops().is_empty(), "{s}");
    assert_eq!((s["online_learning"].as_bool(), s["adapt_steps"].as_u64()), (Some(true), Some(1)), "{s}");
    let disp = disparities(&read_all(&out));
    assert_eq!(disparity_stamps(&disp), (0..6).map(stamp).collect::<Vec<_>>());
    for (d, size) in disp.iter().zip(sizes) {
        assert_eq!([d.image.width, d.image.height], size, "output size follows the input size");
        assert_eq!(d.image.data.len(), (4 * size[0] * size[1]) as usize);
    }
    // It did learn: one step before each frame, with a finite loss.
    let report: Value = serde_json::from_str(&std::fs::read_to_string(report.join("frames.json")).unwrap()).unwrap();
    let records = report["frames"].as_array().unwrap();
    assert_eq!(records.len(), 6);
    for (f, size) in records.iter().zip(sizes) {
        assert_eq!(f["train_steps"], 1, "frame {f}");
        assert!(f["loss"].as_f64().is_some_and(f64::is_finite), "finite loss: {f}");
        assert_eq!([f["width"].as_u64().unwrap() as u32, f["height"].as_u64().unwrap() as u32], size);
    }
}

// ------------------------------------------------------------------------------------------------
// 6. Parameters

#[test]
fn params_file_is_applied_and_invalid_values_fail_clearly() {
    let dir = scratch("params");
    let (bag, _) = write_bag(&dir, "in.mcap", json!({"frames": frames(&[SMALL; 2])}));
    let default_yaml = repo_root().join("launch-configs/default.yaml");

    let out = dir.join("default.mcap");
    let run = replay(&bag, &out, false, &["--params", default_yaml.to_str().unwrap()]);
    run.assert_ok();
    assert_eq!(run.summary()["frames_out"].as_u64(), Some(2));
    assert_eq!(read_all(&out)[DEPTH].len(), 2, "default.yaml publishes depth");

    // A parameter file is really applied: the same file with publish_depth off.
    let text = std::fs::read_to_string(&default_yaml).unwrap();
    assert!(text.contains("publish_depth: true"), "default.yaml layout changed");
    let no_depth = dir.join("no_depth.yaml");
    std::fs::write(&no_depth, text.replace("publish_depth: true", "publish_depth: false")).unwrap();
    let out = dir.join("no_depth.mcap");
    let run = replay(&bag, &out, false, &["--params", no_depth.to_str().unwrap()]);
    run.assert_ok();
    let output = read_all(&out);
    assert!(!output.contains_key(DEPTH), "publish_depth: false in the file is honoured");
    assert_eq!(disparities(&output).len(), 2);

    // Out of range on the command line: a clear reason, no output.
    let out = dir.join("bad_lr.mcap");
    let run = replay(&bag, &out, false, &["--set", "online_learning.learning_rate=5"]);
    run.assert_no_panic();
    assert!(!run.out.status.success(), "learning_rate=5 must be refused");
    assert!(
        run.stderr.contains("online_learning.learning_rate") && run.stderr.contains("outside its range"),
        "the error names the parameter and the reason:\n{}",
        run.stderr
    );
    assert!(!out.exists(), "nothing is written when the parameters are invalid");

    // Out of range in a parameter file: the file is named too.
    let bad_file = dir.join("bad_lr.yaml");
    let lr_line =
        text.lines().find(|l| l.trim_start().starts_with("learning_rate:")).expect("default.yaml layout changed");
    let indent = &lr_line[..lr_line.len() - lr_line.trim_start().len()];
    std::fs::write(&bad_file, text.replace(lr_line, &format!("{indent}learning_rate: 5.0"))).unwrap();
    let out = dir.join("bad_lr_file.mcap");
    let run = replay(&bag, &out, false, &["--params", bad_file.to_str().unwrap()]);
    run.assert_no_panic();
    assert!(!run.out.status.success(), "learning_rate: 5.0 in a file must be refused");
    assert!(
        run.stderr.contains("bad_lr.yaml") && run.stderr.contains("online_learning.learning_rate"),
        "the error names the file and the parameter:\n{}",
        run.stderr
    );

    // Unknown parameter names are refused as well.
    let run = replay(&bag, &dir.join("unknown.mcap"), false, &["--set", "online_learning.no_such_thing=1"]);
    run.assert_no_panic();
    assert!(!run.out.status.success() && run.stderr.contains("no_such_thing"), "{}", run.stderr);
}

// ------------------------------------------------------------------------------------------------
// 7. Ground truth: metrics and the report

fn png_size(path: &Path) -> (u32, u32) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{} is not a readable PNG: {e}", path.display()));
    (img.width(), img.height())
}

#[test]
fn ground_truth_metrics_and_report() {
    let dir = scratch("report");
    let (bag, _) = write_bag(&dir, "in.mcap", json!({"frames": frames(&[SMALL; 3])}));
    let out = dir.join("out.mcap");
    let report = dir.join("report");
    let run = replay(&bag, &out, false, &["--report", report.to_str().unwrap(), "--report-images", "2"]);
    run.assert_ok();

    let frames_json: Value =
        serde_json::from_str(&std::fs::read_to_string(report.join("frames.json")).unwrap()).unwrap();
    let records = frames_json["frames"].as_array().unwrap();
    assert_eq!(records.len(), 3);
    // One metric line per frame, with the frame's stamp, size and the numbers of frames.json.
    for (i, f) in records.iter().enumerate() {
        assert_eq!(f["stamp_ns"].as_i64(), Some(stamp(i)));
        let noc = &f["metrics"]["noc"];
        assert!(noc["pixels"].as_u64().unwrap() > 0, "frame {i}: ground truth pixels evaluated: {f}");
        for key in ["bad_0_5", "bad_1", "bad_2", "bad_3", "d1"] {
            let v = noc[key].as_f64().unwrap();
            assert!((0.0..=100.0).contains(&v), "frame {i}: {key} = {v}");
        }
        let epe = noc["epe"].as_f64().unwrap();
        assert!(epe.is_finite() && epe >= 0.0);
        let prefix = format!("frame {i:4} stamp {} {}x{}: bad-0.5", stamp(i), SMALL[0], SMALL[1]);
        let line = run
            .stderr
            .lines()
            .find(|l| l.starts_with(&prefix))
            .unwrap_or_else(|| panic!("no metric line `{prefix} ...` in stderr:\n{}", run.stderr));
        assert!(line.contains(&format!("EPE {epe:6.3}")) && line.contains("(non-occluded)"), "{line}");
    }
    // The MEAN lines, with the summary's mean.
    let mean = &run.summary()["mean"];
    let mean_line = run.stdout.lines().find(|l| l.starts_with("MEAN over 3 frames with ground truth (non-occluded)"));
    let mean_line = mean_line.unwrap_or_else(|| panic!("no MEAN line in stdout:\n{}", run.stdout));
    assert!(mean_line.contains(&format!("EPE {:.3} px", mean["noc"]["epe"].as_f64().unwrap())), "{mean_line}");
    assert!(run.stdout.lines().any(|l| l.starts_with("MEAN (all pixels with ground truth)")), "{}", run.stdout);
    assert_eq!(frames_json["summary"]["mean"], *mean, "frames.json carries the summary");

    // frames.csv: a header and one row per frame.
    let csv = std::fs::read_to_string(report.join("frames.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert!(rows[0].starts_with("frame,stamp_ns,width,height,"), "{}", rows[0]);
    assert_eq!(rows.len(), 4, "{csv}");
    let columns = rows[0].split(',').count();
    for (i, row) in rows[1..].iter().enumerate() {
        let cells: Vec<&str> = row.split(',').collect();
        assert_eq!(cells.len(), columns, "{row}");
        assert_eq!(cells[..4], [i.to_string(), stamp(i).to_string(), "185".into(), "125".into()]);
        assert!(cells[8..].iter().all(|c| c.parse::<f64>().is_ok()), "metrics filled in: {row}");
    }
    // PNGs for the first two frames (--report-images 2), at the frame size, and the plot.
    for i in 0..2 {
        for kind in ["disparity", "ground_truth", "error"] {
            assert_eq!(png_size(&report.join(format!("frame{i:04}_{kind}.png"))), (SMALL[0], SMALL[1]));
        }
    }
    assert!(!report.join("frame0002_disparity.png").exists(), "only --report-images frames get PNGs");
    let (w, h) = png_size(&report.join("error_and_loss_vs_frame.png"));
    assert!(w > 0 && h > 0);

    // Without ground truth: no metric lines, no MEAN, metrics empty in the report.
    let (bag, _) = write_bag(&dir, "no_gt.mcap", json!({"frames": frames(&[SMALL; 2]), "ground_truth": false}));
    let report = dir.join("report_no_gt");
    let run = replay(&bag, &dir.join("out_no_gt.mcap"), false, &["--report", report.to_str().unwrap()]);
    run.assert_ok();
    assert_eq!(run.summary()["frames_out"].as_u64(), Some(2));
    assert!(!run.stdout.contains("MEAN"), "{}", run.stdout);
    assert!(!run.stderr.lines().any(|l| l.starts_with("frame ")), "{}", run.stderr);
    assert!(run.summary()["mean"].is_null());
    let csv = std::fs::read_to_string(report.join("frames.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3);
    assert!(!report.join("frame0000_disparity.png").exists());
}

// ------------------------------------------------------------------------------------------------
// 9. Point clouds and compressed input (issue 13), checked with independent Python tools

fn outputs_helper() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py/ros_outputs.py")
}

/// `ros_outputs.py check_points` on `bag`: its JSON report; fails the test on any failure it lists.
fn check_points(bag: &Path, max_range: Option<f64>) -> Value {
    let mut cmd = Command::new(python());
    cmd.arg(outputs_helper()).arg("check_points").arg(bag);
    if let Some(r) = max_range {
        cmd.arg(r.to_string());
    }
    let out = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "point cloud check failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_str(&stdout).expect("check_points report")
}

#[test]
fn point_cloud_reprojects_to_its_pixels_with_depth_f_t_over_d() {
    let dir = scratch("point_cloud");
    let (bag, _) = write_bag(&dir, "in.mcap", json!({"frames": frames(&[SMALL, SMALL, LARGER])}));
    // Off by default: no points2 topic.
    let plain = dir.join("plain.mcap");
    replay(&bag, &plain, false, &[]).assert_ok();
    assert!(!read_all(&plain).contains_key("/stereo/points2"), "points2 is written only with publish_point_cloud");

    let out = dir.join("out.mcap");
    replay(&bag, &out, false, &["--set", "publish_point_cloud=true"]).assert_ok();
    let msgs = read_all(&out);
    assert_eq!(msgs["/stereo/points2"].len(), 3, "one cloud per frame");
    let report = check_points(&out, None);
    assert_eq!(report["clouds"], 3);
    assert!(report["valid_points"].as_u64().unwrap() > 0, "{report}");

    // A range limit turns the far points into NaN points (and no near one): just below the median
    // depth, whatever the test weights infer, about half of them (off the median itself, so that
    // no point sits on the limit).
    let median = 0.999 * report["median_depth"].as_f64().expect("valid points have a median depth");
    let limited = dir.join("limited.mcap");
    let range = format!("point_cloud.max_range={median}");
    replay(&bag, &limited, false, &["--set", "publish_point_cloud=true", "--set", &range]).assert_ok();
    let limited_report = check_points(&limited, Some(median));
    assert!(
        limited_report["nan_points"].as_u64() > report["nan_points"].as_u64(),
        "max_range {median} m leaves as many NaN points: {limited_report} vs {report}"
    );
}

/// Replays `bag` with `image_transport: compressed`; returns the run and its output's messages.
fn replay_compressed(bag: &Path, out: &Path) -> (Run, BTreeMap<String, Vec<Msg>>) {
    let run = replay(bag, out, false, &["--set", "image_transport=compressed"]);
    run.assert_ok();
    let msgs = read_all(out);
    (run, msgs)
}

#[test]
fn compressed_images_written_by_opencv_are_decoded() {
    let dir = scratch("compressed");
    let (bag, _) = write_bag(&dir, "raw.mcap", json!({"frames": frames(&[SMALL; 3])}));
    let raw_out = dir.join("raw_out.mcap");
    replay(&bag, &raw_out, false, &[]).assert_ok();
    let raw_disparity = disparities(&read_all(&raw_out));
    assert_eq!(raw_disparity.len(), 3);

    for codec in ["png", "jpeg", "mono-jpeg"] {
        let cbag = dir.join(format!("{codec}_bag"));
        let _ = std::fs::remove_dir_all(&cbag);
        let out = Command::new(python()).arg(outputs_helper()).arg("compress").arg(&bag).arg(&cbag).arg(codec).output();
        let out = out.unwrap();
        assert!(out.status.success(), "compress {codec}: {}", String::from_utf8_lossy(&out.stderr));
        let (run, msgs) = replay_compressed(&cbag, &dir.join(format!("{codec}_out.mcap")));
        assert_eq!(run.summary()["frames_out"].as_u64(), Some(3), "{codec}: {}", run.stderr);
        assert!(run.drops().values().all(|&n| n == 0), "{codec}: drops {:?}", run.drops());
        assert_eq!(msgs[&format!("{LEFT_IMAGE}/compressed")].len(), 3, "{codec}: compressed inputs copied");
        let d = disparities(&msgs);
        assert_eq!(disparity_stamps(&d), disparity_stamps(&raw_disparity), "{codec}: stamps");
        if codec == "png" {
            // Lossless: the decoded pixels are the raw ones, so the outputs are identical.
            for (a, b) in d.iter().zip(&raw_disparity) {
                assert!(a == b, "png input gives other disparities than the raw input");
            }
        }
    }

    // A raw replay of a compressed-only bag says what is missing.
    let run = replay(&dir.join("png_bag"), &dir.join("raw_of_png.mcap"), false, &[]);
    assert!(!run.out.status.success() && run.stderr.contains("has no topic"), "{}", run.stderr);
}

// ------------------------------------------------------------------------------------------------
// `--realtime`: the live pipeline in wall-clock time

#[test]
fn realtime_supersedes_what_inference_cannot_keep_up_with_and_counts_it() {
    let dir = scratch("realtime");
    const N: usize = 40;
    let (bag, _) = write_bag(&dir, "in.mcap", json!({"frames": frames(&[SMALL; N])}));
    // 10 Hz recorded, played 40 times faster: a pair every 2.5 ms, far faster than inference.
    let out = dir.join("out.mcap");
    let t0 = std::time::Instant::now();
    let run = replay(&bag, &out, false, &["--realtime", "--rate", "40"]);
    let wall = t0.elapsed().as_secs_f64();
    run.assert_ok();
    let s = run.summary();
    let rt = &s["realtime"];
    let (out_n, superseded) = (rt["frames_out"].as_u64().unwrap(), rt["pairs_superseded"].as_u64().unwrap());
    assert_eq!(rt["pairs_submitted"], N as u64, "summary: {s}");
    assert_eq!(out_n + superseded, N as u64, "every pair is out or superseded: {s}");
    assert!(superseded > 0, "nothing superseded at 400 Hz: {s}");
    assert_eq!(s["frames_out"], out_n);
    // Counted as the node counts them: 2 images a pair, under `superseded`.
    assert_eq!(run.drops(), BTreeMap::from([("superseded".to_string(), 2 * superseded)]), "summary: {s}");
    assert!(run.stdout.contains(&format!("{superseded} superseded")), "stdout:\n{}", run.stdout);
    // The bag's 3.9 s take about a tenth of a second, plus the inference still running.
    assert!(rt["wall_s"].as_f64().unwrap() < wall, "summary: {s}");
    // The outputs are the pairs that were inferred, in order; the newest pair is never superseded.
    let output = read_all(&out);
    let stamps = disparity_stamps(&disparities(&output));
    assert_eq!(stamps.len() as u64, out_n);
    assert!(stamps.windows(2).all(|w| w[0] < w[1]), "{stamps:?}");
    assert_eq!(*stamps.last().unwrap(), stamp(N - 1));
    assert!(stamps.iter().all(|t| (0..N).map(stamp).any(|s| s == *t)));
    assert_inputs_copied(&read_all(&bag), &output);
    // The budget is in the summary, as /diagnostics reports it.
    assert_eq!(rt["diagnostics"]["online_learning_enabled"], "false");
    assert!(rt["diagnostics"]["train_share"].is_string(), "summary: {s}");
    // At the recorded rate with learning on, the trainer gets steps and nothing is lost.
    let slow = replay(&bag, &dir.join("slow.mcap"), true, &["--realtime", "--rate", "2"]);
    slow.assert_ok();
    let rt = &slow.summary()["realtime"];
    assert_eq!(rt["frames_out"].as_u64().unwrap() + rt["pairs_superseded"].as_u64().unwrap(), N as u64);
    assert!(rt["trainer_steps"].as_u64().unwrap() > 0, "summary: {}", slow.summary());
    // Where the cores went: inference and the trainer each used some, and it is printed.
    let cores = |role: &str| rt["cpu_cores"][role].as_f64().unwrap_or_else(|| panic!("no `{role}`: {rt}"));
    assert!(cores("inference") > 0.0 && cores("trainer") > 0.0, "summary: {rt}");
    assert!(cores("other") >= 0.0 && cores("exited") >= 0.0, "summary: {rt}");
    assert!(slow.stdout.contains("cores used: inference "), "stdout:\n{}", slow.stdout);
    // The offline protocol and the realtime mode do not mix.
    let both = replay(&bag, &dir.join("both.mcap"), true, &["--realtime", "--adapt-steps", "2"]);
    assert!(!both.out.status.success() && both.stderr.contains("--adapt-steps"), "{}", both.stderr);
}

// ------------------------------------------------------------------------------------------------
// `--trainer-ms`: the node's trainer in the bag's time

/// The disparity images of an output bag, as their bytes.
fn disparity_bytes(bag: &Path) -> Vec<Vec<u8>> {
    disparities(&read_all(bag)).into_iter().map(|d| d.image.data).collect()
}

#[test]
fn trainer_ms_replays_the_node_s_trainer_in_the_bag_s_time_and_deterministically() {
    let dir = scratch("trainer_ms");
    const N: usize = 12; // 10 Hz: 1.1 s from the first frame to the last
    let (bag, _) = write_bag(&dir, "in.mcap", json!({"frames": frames(&[SMALL; N])}));
    let learn = |name: &str, step_ms: &str| {
        let args = ["--trainer-ms", step_ms, "0", "--set", "online_learning.steps_per_swap=1"];
        let run = replay(&bag, &dir.join(name), true, &args);
        run.assert_ok();
        run
    };
    let off = replay(&bag, &dir.join("off.mcap"), false, &[]);
    off.assert_ok();
    let off_bytes = disparity_bytes(&dir.join("off.mcap"));

    // A step per frame period (100 ms of the bag's time): weights published before a frame arrives
    // infer it.
    let a = learn("a.mcap", "100");
    let steps = a.summary()["virtual_trainer"]["trainer_steps"].as_u64().unwrap();
    assert!((N as u64 - 1..=N as u64 + 1).contains(&steps), "{steps} steps in 1.1 s at 100 ms: {}", a.summary());
    assert_eq!(a.summary()["trainer_steps"], steps, "the frames' steps add up to the trainer's");
    // The guard's judgements are listed, in the trainer's time, as its counters count them.
    let vt = &a.summary()["virtual_trainer"];
    let judgements = vt["judgements"].as_array().expect("judgements");
    let said = |verdict: &str| judgements.iter().filter(|j| j[2] == verdict).count() as u64;
    assert_eq!(said("published"), vt["weight_swaps"].as_u64().unwrap(), "{vt}");
    assert_eq!(said("discarded"), vt["trainer_validation_rejections"].as_u64().unwrap(), "{vt}");
    assert!(judgements.windows(2).all(|w| w[0][0].as_i64() <= w[1][0].as_i64()), "{vt}");
    assert!(judgements.iter().any(|j| j[3].is_f64()), "no judgement on a held-back frame: {vt}");
    let a_bytes = disparity_bytes(&dir.join("a.mcap"));
    assert_eq!(a_bytes.len(), N);
    assert_eq!(a_bytes[0], off_bytes[0], "the first frame came before any step");
    assert!(a_bytes[1..].iter().zip(&off_bytes[1..]).any(|(x, y)| x != y), "no published weights reached inference");
    // Deterministic: the same run again gives the same outputs, bit for bit.
    let b = learn("b.mcap", "100");
    assert_eq!(b.summary()["virtual_trainer"], a.summary()["virtual_trainer"]);
    assert!(disparity_bytes(&dir.join("b.mcap")) == a_bytes, "two identical runs inferred different disparities");

    // A trainer whose first step outlasts the bag publishes nothing that reaches inference.
    let slow = learn("slow.mcap", "5000");
    assert_eq!(slow.summary()["virtual_trainer"]["trainer_steps"], 1, "{}", slow.summary());
    assert!(disparity_bytes(&dir.join("slow.mcap")) == off_bytes, "weights published after the bag reached it");

    // Neither the wall-clock mode nor the protocol mixes with it; a step must take some time.
    for (extra, says) in
        [(&["--realtime"][..], "cannot be used with"), (&["--adapt-steps", "2"][..], "cannot be used with")]
    {
        let mut args = vec!["--trainer-ms", "100", "0"];
        args.extend(extra);
        let run = replay(&bag, &dir.join("mixed.mcap"), true, &args);
        assert!(!run.out.status.success() && run.stderr.contains(says), "{extra:?}: {}", run.stderr);
    }
    let zero = replay(&bag, &dir.join("zero.mcap"), true, &["--trainer-ms", "0", "0"]);
    assert!(!zero.out.status.success() && zero.stderr.contains("step time > 0"), "{}", zero.stderr);

    // A gap of 1000 s in the bag (a paused recording) is not trained through: at 10 s a step, 100
    // steps; the trainer resumes 60 s before the next frame instead.
    let mut spec = frames(&[SMALL; 4]);
    spec[3]["stamp_ns"] = json!(stamp(3) + 1_000_000_000_000);
    let (gap_bag, _) = write_bag(&dir, "gap.mcap", json!({ "frames": spec }));
    let gap = replay(&gap_bag, &dir.join("gap_out.mcap"), true, &["--trainer-ms", "10000", "0"]);
    gap.assert_ok();
    let steps = gap.summary()["virtual_trainer"]["trainer_steps"].as_u64().unwrap();
    assert!(steps <= 8, "{steps} steps through a gap of 1000 s: {}", gap.summary());
    assert!(gap.stderr.contains("without frames: the virtual trainer skips"), "{}", gap.stderr);
}
