//! `sssmnet label` and `sssmnet eval` score the pair the node would receive: rounded to 8 bits a
//! channel, as a camera or a bag delivers frames, unless `--float`. On Midd1's textureless wall the
//! two differ most: the shading a float resize leaves between two grey levels is what labels it.

use std::path::{Path, PathBuf};
use std::process::Command;

fn midd1() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/middlebury/Midd1")
}

/// Runs `sssmnet <command> --data Midd1 --scale 0.6667 --json <json> <extra>` and returns its JSON.
fn run(command: &str, extra: &[&str], json: &Path) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_sssmnet"))
        .args([command, "--scale", "0.6667", "--data"])
        .arg(midd1())
        .arg("--json")
        .arg(json)
        .args(extra)
        .output()
        .unwrap();
    assert!(out.status.success(), "{command}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sssmnet_{name}_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn labels_are_scored_on_the_8_bit_pair_unless_float_is_asked_for() {
    let dir = scratch("label_bits");
    let eight = run("label", &["--segments", "0.7"], &dir.join("8bit.json"));
    let float = run("label", &["--segments", "0.7", "--float"], &dir.join("float.json"));
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!((eight["bits"].as_str(), float["bits"].as_str()), (Some("8"), Some("float")));
    let density = |v: &serde_json::Value| v["mean"]["density"].as_f64().unwrap();
    // Measured: 56.8 % at 8 bits, 83.0 % on the float pair (BENCHMARKS.md, "2026-12-25, Stop 40").
    let (d8, df) = (density(&eight), density(&float));
    assert!(df > d8 + 15.0, "float {df:.1} %, 8 bits {d8:.1} %");
}

#[test]
fn the_network_is_scored_on_the_8_bit_pair_unless_float_is_asked_for() {
    let dir = scratch("eval_bits");
    let eight = run("eval", &["--threads", "1"], &dir.join("8bit.json"));
    let float = run("eval", &["--threads", "1", "--float"], &dir.join("float.json"));
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!((eight["bits"].as_str(), float["bits"].as_str()), (Some("8"), Some("float")));
    let bad1 = |v: &serde_json::Value| v["mean"]["noc"]["bad_1"].as_f64().unwrap();
    // Measured: 35.82 % at 8 bits, 35.24 % on the float pair: the same network on other inputs.
    let (b8, bf) = (bad1(&eight), bad1(&float));
    assert!(b8 != bf && (b8 - bf).abs() < 5.0, "8 bits {b8:.2} %, float {bf:.2} %");
}
