//! Helpers shared by the `bag_*` tests (included with `mod bag_common;`).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use sssmnet_msgs::bag::{BagError, BagMessage, BagReader, QosProfile};

/// The workspace venv interpreter. Missing is a failure, not a skip: these tests exist to compare
/// with the independent Python implementations.
pub fn python() -> PathBuf {
    let python = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    assert!(
        python.is_file(),
        "{} is missing: create the venv (scripts/env.sh) with rosbags, mcap, mcap-ros2-support \
         and numpy; the bag tests compare against them",
        python.display()
    );
    python
}

/// Runs `msgs/tests/py/<script>` with `args`; panics with its output unless it succeeds.
pub fn run_python(script: &str, args: &[&Path]) -> String {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/py").join(script);
    let output = Command::new(python())
        .arg(&script)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", script.display()));
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    assert!(
        output.status.success(),
        "{} failed ({}):\n{stdout}\n{}",
        script.display(),
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    stdout
}

/// A fresh, empty directory for one test.
pub fn fresh_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("bag").join(name);
    if dir.exists() {
        std::fs::remove_dir_all(&dir).unwrap();
    }
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Every message, and the errors that came after them (asserting none came before a message).
pub fn read_all(bag: &BagReader) -> (Vec<BagMessage>, Vec<BagError>) {
    let mut messages = Vec::new();
    let mut errors = Vec::new();
    for item in bag.messages() {
        match item {
            Ok(m) => {
                assert!(errors.is_empty(), "message after an error: {errors:?}");
                messages.push(m);
            }
            Err(e) => errors.push(e),
        }
    }
    (messages, errors)
}

pub fn from_hex(text: &str) -> Vec<u8> {
    (0..text.len()).step_by(2).map(|i| u8::from_str_radix(&text[i..i + 2], 16).unwrap()).collect()
}

pub fn to_hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// A QoS profile in the JSON form the Python scripts use.
pub fn qos_json(q: &QosProfile) -> serde_json::Value {
    serde_json::json!({
        "history": q.history.name(),
        "depth": q.depth,
        "reliability": q.reliability.name(),
        "durability": q.durability.name(),
        "deadline": [q.deadline.sec, q.deadline.nsec],
        "lifespan": [q.lifespan.sec, q.lifespan.nsec],
        "liveliness": q.liveliness.name(),
        "liveliness_lease_duration": [q.liveliness_lease_duration.sec,
                                      q.liveliness_lease_duration.nsec],
        "avoid_ros_namespace_conventions": q.avoid_ros_namespace_conventions,
    })
}

/// `std_msgs/msg/String` CDR, built by hand: encapsulation header, u32 length with the NUL, bytes,
/// NUL.
pub fn string_cdr(text: &str) -> Vec<u8> {
    let mut out = vec![0x00, 0x01, 0x00, 0x00];
    out.extend_from_slice(&(text.len() as u32 + 1).to_le_bytes());
    out.extend_from_slice(text.as_bytes());
    out.push(0);
    out
}
