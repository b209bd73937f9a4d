//! The trainer thread's scheduling priority (`online_learning.train_niceness`): the live backend's
//! trainer runs at the niceness set (19 by default), read back from the kernel's view of the
//! threads in /proc, while inference keeps the process's; `/diagnostics` says what is in force.
//! Alone in its test binary: the census reads every thread of the process.

mod live_common;

use std::time::Instant;

use sssmnet_node::pipeline::live::LiveBackend;
use sssmnet_node::pipeline::settings::DEFAULT_TRAIN_NICENESS;

use live_common::{diag, flood, model, settings, tasks, TIMEOUT};

/// The niceness among a thread's stat fields after the `(comm)` (the 17th; field 19 of proc(5)).
fn niceness_in(fields: &[String]) -> i64 {
    fields[16].parse().unwrap()
}

/// Niceness of the threads whose kernel name starts with `prefix`.
fn niceness_of(prefix: &str) -> Vec<i64> {
    tasks().iter().filter(|(comm, _)| comm.starts_with(prefix)).map(|(_, f)| niceness_in(f)).collect()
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
    let stat = std::fs::read_to_string("/proc/thread-self/stat").unwrap();
    let own = niceness_in(&stat.rsplit_once(')').unwrap().1.split_whitespace().map(String::from).collect::<Vec<_>>());
    for niceness in [DEFAULT_TRAIN_NICENESS, 7] {
        let b = started(niceness);
        assert_eq!(niceness_of("sssmnet-inferen"), [own], "inference's priority changed");
        assert_eq!(diag(&b, "train_niceness"), niceness.to_string());
        b.shutdown();
    }
}
