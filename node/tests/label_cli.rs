//! `sssmnet label` scores the labels the node would train on: the pair at 8 bits a channel, as a
//! camera or a bag delivers it, unless `--float`. On Midd1's textureless wall the two differ most:
//! the shading a float resize leaves between two grey levels is what labels it.

use std::path::Path;
use std::process::Command;

/// Midd1's mean label density (percent of non-occluded pixels) and the bits the JSON says it matched.
fn midd1_labels(extra: &[&str], json: &Path) -> (f64, String) {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/middlebury/Midd1");
    let out = Command::new(env!("CARGO_BIN_EXE_sssmnet"))
        .args(["label", "--scale", "0.6667", "--segments", "0.7", "--data"])
        .arg(&data)
        .arg("--json")
        .arg(json)
        .args(extra)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(json).unwrap()).unwrap();
    (v["mean"]["density"].as_f64().unwrap(), v["bits"].as_str().unwrap().to_string())
}

#[test]
fn labels_are_scored_on_the_8_bit_pair_unless_float_is_asked_for() {
    let dir = std::env::temp_dir().join(format!("sssmnet_label_cli_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (eight, bits) = midd1_labels(&[], &dir.join("8bit.json"));
    let (float, float_bits) = midd1_labels(&["--float"], &dir.join("float.json"));
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!((bits.as_str(), float_bits.as_str()), ("8", "float"));
    // Measured: 56.8 % at 8 bits, 83.0 % on the float pair (BENCHMARKS.md, "2026-12-25, Stop 40").
    assert!(float > eight + 15.0, "float {float:.1} %, 8 bits {eight:.1} %");
}
