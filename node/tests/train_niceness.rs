//! The trainer thread's scheduling priority (`online_learning.train_niceness`): the live backend's
//! trainer runs at the niceness set (19 by default), read back from the kernel's view of the
//! threads in /proc, while inference keeps the process's; `/diagnostics` says what is in force.
//! Alone in its test binary: the census reads every thread of the process.

mod live_common;

use std::time::Instant;

use sssmnet_node::pipeline::live::LiveBackend;
use sssmnet_node::pipeline::settings::DEFAULT_TRAIN_NICENESS;

use live_common::{diag, flood, model, settings, TIMEOUT};

/// The niceness in a /proc stat line (field 19, the 17th after the `(comm)`).
fn niceness_in(stat: &str) -> i64 {
    let rest: Vec<&str> = stat.rsplit_once(')').map_or("", |r| r.1).split_whitespace().collect();
    rest[16].parse().unwrap()
}

/// Niceness of the threads whose kernel name starts with `prefix`.
fn niceness_of(prefix: &str) -> Vec<i64> {
    let mut out = Vec::new();
    for task in std::fs::read_dir("/proc/self/task").unwrap().flatten() {
        let comm = std::fs::read_to_string(task.path().join("comm")).unwrap_or_default();
        if comm.starts_with(prefix) {
            out.push(niceness_in(&std::fs::read_to_string(task.path().join("stat")).unwrap_or_default()));
        }
    }
    out
}

/// Starts a backend with the trainer at `niceness` and waits until the trainer has set it and the
/// inference thread has named itself (a new thread has its creator's name until it runs).
fn started(niceness: i64) -> LiveBackend {
    let mut s = settings(true);
    s.train_niceness = niceness;
    let b = LiveBackend::start(model(0), &s).unwrap();
    let (end, mut k) = (Instant::now() + TIMEOUT, 0);
    while niceness_of("sssmnet-trainer") != [niceness] || niceness_of("sssmnet-inferen").is_empty() {
        assert!(Instant::now() < end, "trainer at {:?}, not {niceness}", niceness_of("sssmnet-trainer"));
        flood(&b, &mut k, 0.1);
    }
    b
}

#[test]
fn the_trainer_runs_at_the_niceness_set_and_inference_at_the_processs() {
    assert_eq!(DEFAULT_TRAIN_NICENESS, 19);
    let own = niceness_in(&std::fs::read_to_string("/proc/thread-self/stat").unwrap());
    for niceness in [DEFAULT_TRAIN_NICENESS, 7] {
        let b = started(niceness);
        assert_eq!(niceness_of("sssmnet-inferen"), [own], "inference's priority changed");
        assert_eq!(diag(&b, "train_niceness"), niceness.to_string());
        b.shutdown();
    }
}
