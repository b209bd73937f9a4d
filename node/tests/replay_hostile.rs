//! `sssmnet replay` and `sssmnet node` given what a hostile (or merely unlucky) user gives them:
//! bags holding the replay's own output topics or one topic with two types, a file that is not
//! MCAP, parameters that are infinite, NaN or huge, an unwritable `--summary`, `node --help`.
//!
//! Input bags are written in Python, independently of this repository's writer: with rosbags
//! (`replay_bags.py write`) and with the `mcap` library (`hostile_bags.py record_all`). Weights: the
//! shipped `weights/fast.safetensors`, learning off (what is checked is the plumbing).
//!
//!     cargo test --release -p sssmnet-node --test replay_hostile -- --test-threads=1

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use common::sssmnet;
use serde_json::{json, Value};
use sssmnet_msgs::bag::BagReader;

const DISPARITY: &str = "/stereo/disparity";
const LEFT_IMAGE: &str = "/stereo/left/image_rect";
const FRAMES: usize = 3;

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").canonicalize().expect("repository root")
}

fn python() -> PathBuf {
    std::env::var_os("SSSMNET_PYTHON").map(PathBuf::from).unwrap_or_else(|| repo_root().join(".venv/bin/python"))
}

fn py_helper(name: &str) -> PathBuf {
    repo_root().join("node/tests/py").join(name)
}

fn scratch(name: &str) -> PathBuf {
    common::scratch("replay-hostile", name)
}

fn text(o: &Output) -> String {
    format!(
        "status {}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A small input bag (rosbags): FRAMES Motorcycle frames at 185x125.
fn input_bag(dir: &Path) -> PathBuf {
    let frames: Vec<Value> = (0..FRAMES)
        .map(|i| json!({"size": [185, 125], "stamp_ns": 1_700_000_000_000_000_013i64 + i as i64 * 100_000_007}))
        .collect();
    let spec = json!({"data": repo_root().join("../shared/data/motorcycle"), "frames": frames});
    let spec_path = dir.join("in.spec.json");
    std::fs::write(&spec_path, spec.to_string()).unwrap();
    let bag = dir.join("in.mcap");
    let out = Command::new(python()).arg(py_helper("replay_bags.py")).arg("write").arg(&spec_path).arg(&bag).output();
    let out = out.expect("running replay_bags.py");
    assert!(out.status.success(), "writing the input bag: {}", text(&out));
    bag
}

fn replay(bag: &Path, out: &Path, extra: &[&str]) -> Output {
    sssmnet()
        .arg("replay")
        .arg(bag)
        .arg("--out")
        .arg(out)
        .args(["--threads", "1", "--set", "online_learning.enabled=false"])
        .args(extra)
        .output()
        .expect("running sssmnet replay")
}

/// Message count per (topic, type) with this repository's reader.
fn counts(bag: &Path) -> BTreeMap<(String, String), usize> {
    let reader = BagReader::open(bag).unwrap_or_else(|e| panic!("opening {}: {e}", bag.display()));
    let mut c = BTreeMap::new();
    for m in reader.messages() {
        let m = m.unwrap_or_else(|e| panic!("reading {}: {e}", bag.display()));
        *c.entry((m.topic, m.schema_name)).or_insert(0) += 1;
    }
    c
}

fn count(c: &BTreeMap<(String, String), usize>, topic: &str, ty: &str) -> usize {
    c.get(&(topic.to_string(), ty.to_string())).copied().unwrap_or(0)
}

#[test]
fn replay_reads_its_own_output_and_record_all_bags() {
    let dir = scratch("own_output");
    let bag = input_bag(&dir);
    let first = dir.join("first.mcap");
    let o = replay(&bag, &first, &[]);
    assert!(o.status.success(), "first replay: {}", text(&o));

    // Its own output bag, replayed again: the old disparities are passed over, not doubled.
    let second = dir.join("second.mcap");
    let o = replay(&first, &second, &[]);
    assert!(o.status.success(), "replaying a replay's output: {}", text(&o));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("passed over /stereo/disparity: an output topic of this replay"), "{stderr}");
    assert!(String::from_utf8_lossy(&o.stdout).contains(&format!("frames out {FRAMES}")), "{}", text(&o));
    let c = counts(&second);
    assert_eq!(count(&c, DISPARITY, "stereo_msgs/msg/DisparityImage"), FRAMES, "{c:?}");
    assert_eq!(count(&c, LEFT_IMAGE, "sensor_msgs/msg/Image"), FRAMES, "{c:?}");
    assert_eq!(count(&c, "/stereo/disparity_gt", "stereo_msgs/msg/DisparityImage"), FRAMES, "ground truth copied");

    // `ros2 bag record -a` beside a depth node and a publisher of another type (mcap library).
    let recorded = dir.join("record_all.mcap");
    let out = Command::new(python())
        .arg(py_helper("hostile_bags.py"))
        .arg("record_all")
        .arg(&first)
        .arg(&recorded)
        .output()
        .expect("running hostile_bags.py");
    assert!(out.status.success(), "hostile_bags.py: {}", text(&out));
    let third = dir.join("third.mcap");
    let o = replay(&recorded, &third, &[]);
    assert!(o.status.success(), "replaying a record -a bag: {}", text(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains(&format!("frames out {FRAMES}")), "{}", text(&o));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("passed over /stereo/left/image_rect [std_msgs/msg/String]"), "{stderr}");
    assert!(!stderr.contains("undecodable"), "the String messages were read as images: {stderr}");
    let c = counts(&third);
    assert_eq!(count(&c, DISPARITY, "stereo_msgs/msg/DisparityImage"), FRAMES, "{c:?}");
    assert_eq!(count(&c, DISPARITY, "sensor_msgs/msg/Image"), 0, "{c:?}");
    assert_eq!(count(&c, LEFT_IMAGE, "sensor_msgs/msg/Image"), FRAMES, "{c:?}");
    assert_eq!(count(&c, LEFT_IMAGE, "std_msgs/msg/String"), 0, "{c:?}");
}

#[test]
fn a_file_that_is_not_mcap_is_named_so() {
    let dir = scratch("not_mcap");
    for (name, bytes) in [
        ("text.mcap", b"hello, this is not a bag\n".to_vec()),
        ("sqlite.db3", b"SQLite format 3\0and then some pages".to_vec()),
        ("empty.mcap", Vec::new()),
    ] {
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        let o = replay(&path, &dir.join("out.mcap"), &[]);
        assert!(!o.status.success(), "{name}: {}", text(&o));
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(stderr.contains("is not an MCAP file"), "{name}: {stderr}");
        assert!(!stderr.contains("has no topic"), "{name}: {stderr}");
    }
}

#[test]
fn unwritable_summary_and_out_fail_before_the_first_frame() {
    let dir = scratch("unwritable");
    let bag = input_bag(&dir);
    let out = dir.join("out.mcap");
    // A path under a regular file can never be created, whoever runs the test (root included).
    let blocker = dir.join("a_file");
    std::fs::write(&blocker, b"x").unwrap();
    let summary = blocker.join("summary.json");
    let o = replay(&bag, &out, &["--summary", summary.to_str().unwrap()]);
    assert!(!o.status.success(), "{}", text(&o));
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot write"), "{}", text(&o));
    assert!(!String::from_utf8_lossy(&o.stdout).contains("frames in"), "frames were processed first: {}", text(&o));
    assert!(!out.exists(), "the output bag was written before the summary path was checked");
    // A writable summary path is left as it was when the run fails later (no empty file).
    let o = replay(&bag, &blocker.join("out.mcap"), &["--summary", dir.join("s.json").to_str().unwrap()]);
    assert!(!o.status.success(), "{}", text(&o));
    assert!(!String::from_utf8_lossy(&o.stdout).contains("frames in"), "{}", text(&o));
    assert!(!dir.join("s.json").exists(), "an empty summary was left behind");
}

#[test]
fn non_finite_and_huge_parameters_are_refused() {
    let dir = scratch("params");
    let bag = input_bag(&dir);
    let out = dir.join("out.mcap");
    let refused = |extra: &[&str], want: &str| {
        let o = replay(&bag, &out, extra);
        assert!(!o.status.success(), "{extra:?} accepted: {}", text(&o));
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(stderr.contains(want), "{extra:?}: expected `{want}` in\n{stderr}");
        assert!(!String::from_utf8_lossy(&o.stdout).contains("frames in"), "{extra:?}: {}", text(&o));
    };
    refused(&["--set", "confidence_threshold=.inf"], "not a finite number");
    refused(&["--set", "online_learning.learning_rate=.Inf"], "not a finite number");
    // Bare `inf` is a YAML string, refused as one.
    refused(&["--set", "online_learning.learning_rate=inf"], "Wrong parameter type");
    refused(&["--set", "online_learning.rollback_factor=.inf"], "not a finite number");
    refused(&["--set", "confidence_threshold=.nan"], "not a finite number");
    refused(&["--approximate-sync", "inf"], "not a finite number");
    refused(&["--approximate-sync", "nan"], "not a finite number");
    refused(&["--approximate-sync=-1"], "outside its range");
    // A parameter file with an infinite rate, and one with a 1 MB string.
    let file = dir.join("inf.yaml");
    std::fs::write(&file, "/**:\n  ros__parameters:\n    online_learning.learning_rate: -.inf\n").unwrap();
    refused(&["--params", file.to_str().unwrap()], "not a finite number");
    let file = dir.join("long.yaml");
    let long = "a".repeat(1 << 20);
    std::fs::write(&file, format!("/**:\n  ros__parameters:\n    checkpoint.dir: {long}\n")).unwrap();
    refused(&["--params", file.to_str().unwrap()], "more than 4096");
    // Finite values in range still work.
    let o = replay(&bag, &out, &["--approximate-sync", "0.01", "--set", "confidence_threshold=0.5"]);
    assert!(o.status.success(), "{}", text(&o));
}

#[test]
fn node_help_prints_help() {
    for flag in ["--help", "-h"] {
        let o = sssmnet().args(["node", flag]).output().unwrap();
        assert!(o.status.success(), "{flag}: {}", text(&o));
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(stdout.contains("Usage: sssmnet node") && stdout.contains("--params-file"), "{stdout}");
    }
}
