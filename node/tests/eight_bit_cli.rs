//! `sssmnet label` and `sssmnet eval` score the pair the node would receive: rounded to 8 bits a
//! channel, as a camera or a bag delivers frames, unless `--float`. On Midd1's textureless wall the
//! two differ most: the shading a float resize leaves between two grey levels is what labels it.

mod common;

use std::path::Path;

/// Runs `sssmnet <command> --data Midd1 --scale 0.6667 --json <json> <extra>` and returns its JSON.
fn run(command: &str, extra: &[&str], json: &Path) -> serde_json::Value {
    let out = common::sssmnet()
        .args([command, "--scale", "0.6667", "--data"])
        .arg(common::repo_root().join("../shared/data/middlebury/Midd1"))
        .arg("--json")
        .arg(json)
        .args(extra)
        .output()
        .unwrap();
    assert!(out.status.success(), "{command}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap()
}

/// `sssmnet <command> ... <extra>` at 8 bits and with `--float`, in a scratch folder of its own:
/// the two JSON reports, each checked to say which it scored.
fn both_ways(command: &str, extra: &[&str]) -> (serde_json::Value, serde_json::Value) {
    let dir = common::scratch("eight_bit_cli", command);
    let eight = run(command, extra, &dir.join("8bit.json"));
    let float = run(command, &[extra, &["--float"]].concat(), &dir.join("float.json"));
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!((eight["bits"].as_str(), float["bits"].as_str()), (Some("8"), Some("float")), "{command}");
    (eight, float)
}

#[test]
fn labels_are_scored_on_the_8_bit_pair_unless_float_is_asked_for() {
    let (eight, float) = both_ways("label", &["--segments", "0.7"]);
    let density = |v: &serde_json::Value| v["mean"]["density"].as_f64().unwrap();
    // Measured: 56.8 % at 8 bits, 83.0 % on the float pair (BENCHMARKS.md, "2026-12-25, Stop 40").
    let (d8, df) = (density(&eight), density(&float));
    assert!(df > d8 + 15.0, "float {df:.1} %, 8 bits {d8:.1} %");
}

#[test]
fn the_network_is_scored_on_the_8_bit_pair_unless_float_is_asked_for() {
    let (eight, float) = both_ways("eval", &["--threads", "1"]);
    let bad1 = |v: &serde_json::Value| v["mean"]["noc"]["bad_1"].as_f64().unwrap();
    // Measured: 35.82 % at 8 bits, 35.24 % on the float pair: the same network on other inputs.
    let (b8, bf) = (bad1(&eight), bad1(&float));
    assert!(b8 != bf && (b8 - bf).abs() < 5.0, "8 bits {b8:.2} %, float {bf:.2} %");
}
