//! The compute budget under a flood: pairs submitted far faster than inference, online learning
//! on, `online_learning.train_share` set to 0.15 and then to 0.45 while running. Measured from
//! outside the pipeline: the trainer's steps per second of wall time, and the CPU time of the
//! threads the kernel names after the trainer (its OpenMP workers and matcher threads inherit the
//! name).
//!
//! * the pipeline's own measure of the trainer's compute is the share that was set;
//! * the trainer's CPU time is at most its share of wall time on its one thread, and never
//!   exceeds its share of the inference thread's (both one thread
//!   on two cores; under a flood inference computes all the time). From below only "not
//!   starved" is checked: on cores shared with other processes the scheduler decides how much
//!   CPU a busy thread gets (seen here: 21 % of its busy wall time for the trainer, 61 % for
//!   inference, on a machine at load 4.5);
//! * tripling the share roughly triples the steps per second;
//! * the threads the pipeline keeps are the ones assigned: one for the trainer, one for
//!   inference, no OpenMP workers (the matcher's scoped threads come and go, one at a time);
//! * `/diagnostics` reports the budget and what the trainer got.
//!
//! Alone in its test binary: the thread census counts every trainer of the process.

mod live_common;

use std::time::{Duration, Instant};

use sssmnet_node::params::ParamValue;
use sssmnet_node::pipeline::live::LiveBackend;
use sssmnet_node::ros::StereoBackend;

use live_common::{diag, flooded_trainer};

/// Thread names as the kernel keeps them (15 bytes).
const TRAINER: &str = "sssmnet-trainer";
const INFERENCE: &str = "sssmnet-inferen";

/// Linux's USER_HZ, the unit of utime and stime in /proc (100 on every architecture Linux runs).
const TICKS_PER_S: f64 = 100.0;

/// The threads of this process: name and CPU seconds.
fn tasks() -> Vec<(String, f64)> {
    let ticks = |f: &[String], i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // utime and stime are the 12th and 13th fields after the `(comm)`.
    live_common::tasks().into_iter().map(|(comm, f)| (comm, (ticks(&f, 11) + ticks(&f, 12)) / TICKS_PER_S)).collect()
}

/// How many threads have a name starting with `prefix`, and their CPU seconds (the kernel names
/// a thread after the one that created it: OpenMP workers and matcher threads count with theirs).
fn threads_named(prefix: &str) -> (usize, f64) {
    tasks().iter().filter(|t| t.0.starts_with(prefix)).fold((0, 0.0), |(n, cpu), t| (n + 1, cpu + t.1))
}

/// What a flood of some seconds got.
struct Phase {
    steps: u64,
    trainer_cpu: f64,
    inference_cpu: f64,
    wall: f64,
}

/// Floods the backend for `for_s` seconds.
fn flood(b: &LiveBackend, k: &mut i32, for_s: f64) -> Phase {
    let cpu = || (threads_named(TRAINER).1, threads_named(INFERENCE).1);
    let (steps0, cpu0, t0) = (b.trainer_steps(), cpu(), Instant::now());
    live_common::flood(b, k, for_s);
    let cpu1 = cpu();
    Phase {
        steps: b.trainer_steps() - steps0,
        trainer_cpu: cpu1.0 - cpu0.0,
        inference_cpu: cpu1.1 - cpu0.1,
        wall: t0.elapsed().as_secs_f64(),
    }
}

#[test]
fn the_budget_holds_under_a_flood() {
    // Priority off: a flood keeps inference behind, and the share set is what is tested here.
    let (b, mut k) = flooded_trainer(0.15, false);
    let low = flood(&b, &mut k, 12.0);
    let low_share = diag(&b, "train_share_measured").parse::<f64>().unwrap();
    b.on_parameter_changed("online_learning.train_share", &ParamValue::Double(0.45));
    flood(&b, &mut k, 2.0); // the rest that was running ends
    let high = flood(&b, &mut k, 12.0);
    let high_share = diag(&b, "train_share_measured").parse::<f64>().unwrap();
    let diagnostics = b.diagnostics();
    // The threads the pipeline keeps, once the trainer is paused (the step in flight ends).
    b.on_parameter_changed("online_learning.enabled", &ParamValue::Bool(false));
    std::thread::sleep(Duration::from_secs(3));
    let (trainers, inferences) = (threads_named(TRAINER).0, threads_named(INFERENCE).0);
    let frames_out = b.frames_out();
    b.shutdown();
    let rate = |p: &Phase| p.steps as f64 / p.wall;
    let ratio = |p: &Phase| p.trainer_cpu / p.inference_cpu.max(1e-9);
    let line = |set: f64, p: &Phase, measured: f64| {
        format!(
            "share {set}: {} steps in {:.1}s ({:.2}/s), CPU trainer {:.2}s inference {:.2}s (ratio {:.3}), measured share {measured:.3}",
            p.steps, p.wall, rate(p), p.trainer_cpu, p.inference_cpu, ratio(p)
        )
    };
    println!(
        "budget: {}; {}; {frames_out} frames out; threads: {trainers} trainer, {inferences} inference",
        line(0.15, &low, low_share),
        line(0.45, &high, high_share)
    );
    assert_eq!((trainers, inferences), (1, 1), "the pipeline's threads: {:?}", tasks());
    for (set, p, measured) in [(0.15, &low, low_share), (0.45, &high, high_share)] {
        let cpu = p.trainer_cpu / p.wall;
        assert!(cpu <= 1.1 * set + 0.02, "share {set}: the trainer used {cpu:.3} of a core");
        let r = ratio(p);
        assert!(r <= 1.3 * set + 0.05, "share {set}: the trainer took {r:.3} of inference's CPU time");
        assert!(r >= 0.1 * set, "share {set}: the trainer got only {r:.3} of inference's CPU time");
        assert!((0.6 * set..=1.4 * set).contains(&measured), "share {set}: the pipeline measured {measured:.3}");
    }
    assert!(low.steps >= 2 && rate(&high) >= 1.8 * rate(&low), "steps/s {:.2} -> {:.2}", rate(&low), rate(&high));
    let kv = |key: &str| diagnostics.iter().find(|kv| kv.key == key).map(|kv| kv.value.clone());
    assert_eq!(kv("train_share").as_deref(), Some("0.45"));
    assert_eq!(kv("train_threads").as_deref(), Some("1"));
    assert_eq!(kv("inference_threads").as_deref(), Some("1"));
    assert!(kv("trainer_steps_per_s").unwrap().parse::<f64>().unwrap() > 0.0);
    assert!(kv("trainer_step_ms").unwrap().parse::<f64>().unwrap() > 0.0);
    assert_eq!(kv("trainer_rollbacks").as_deref(), Some("0"));
}
