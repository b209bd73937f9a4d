//! Harness shared by the node's integration tests: the `sssmnet` program, scratch directories,
//! the project's Python, a private network namespace with a multicast-capable loopback, random
//! domains, and the Python peers.
#![allow(dead_code)] // each test binary uses a subset

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// The `sssmnet` program without backtraces: they would make the error messages under test long
/// and slow to produce.
pub fn sssmnet() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_sssmnet"));
    c.env("RUST_BACKTRACE", "0").env("RUST_LIB_BACKTRACE", "0");
    c
}

/// A fresh, empty directory `suite/name` under the tests' temporary directory.
pub fn scratch(suite: &str, name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(suite).join(name);
    if dir.exists() {
        std::fs::remove_dir_all(&dir).unwrap();
    }
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

pub fn python() -> PathBuf {
    std::env::var_os("SSSMNET_PYTHON").map(PathBuf::from).unwrap_or_else(|| repo_root().join(".venv/bin/python"))
}

/// Re-runs `test` of this binary inside a new network namespace with a multicast-capable lo.
pub fn run_in_netns(test: &str, child_env: &str) {
    let py = python();
    match Command::new(&py).args(["-c", "import cyclonedds"]).output() {
        Ok(o) if o.status.success() => {}
        Ok(o) => panic!(
            "the Cyclone DDS Python peer is missing: `{} -c 'import cyclonedds'` failed: {}\n\
             install it with `source scripts/env.sh` (PyPI cyclonedds) or set SSSMNET_PYTHON",
            py.display(),
            String::from_utf8_lossy(&o.stderr)
        ),
        Err(e) => panic!("no Python for the Cyclone DDS peer at {} ({e}); run `source scripts/env.sh`", py.display()),
    }
    let exe = std::env::current_exe().expect("test executable path");
    let status = Command::new("unshare")
        .args(["-rn", "sh", "-c"])
        .arg(
            "ip link set lo up && ip link set lo multicast on && \
             ip route add 224.0.0.0/4 dev lo && exec \"$0\" \"$@\"",
        )
        .arg(&exe)
        .args([test, "--exact", "--nocapture", "--test-threads=1"])
        .env(child_env, "1")
        .status()
        .unwrap_or_else(|e| panic!("cannot run `unshare -rn` to isolate the DDS traffic: {e}"));
    assert!(status.success(), "{test} failed inside the network namespace ({status})");
}

pub fn random_domain() -> u16 {
    let n = SystemTime::now().duration_since(UNIX_EPOCH).unwrap().subsec_nanos() ^ std::process::id();
    1 + (n % 200) as u16
}

/// Runs a Python peer from node/tests/py with the loopback Cyclone configuration.
pub fn run_peer(script: &str, args: &[String]) -> (bool, String) {
    let py_dir = repo_root().join("node/tests/py");
    let t = Instant::now();
    let out = Command::new(python())
        .arg(py_dir.join(script))
        .args(args)
        .env("CYCLONEDDS_URI", format!("file://{}", py_dir.join("cyclonedds-lo.xml").display()))
        .env("PYTHONPATH", &py_dir)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {script}: {e}"));
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    println!("[{script}] ({:.1}s) {stdout}", t.elapsed().as_secs_f64());
    let stderr = String::from_utf8_lossy(&out.stderr);
    if !stderr.is_empty() {
        println!("[{script}] stderr: {stderr}");
    }
    (out.status.success(), stdout)
}
