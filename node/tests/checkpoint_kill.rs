//! SIGKILL at every stage of a checkpoint save. The stages are `checkpoint::SaveStage::ALL`, the
//! one list the writer reaches them from; `SSSMNET_CHECKPOINT_KILL_AT=<stage>:<n>` makes a child
//! process SIGKILL itself the n-th time a save reaches that stage. After each kill: the previous
//! valid checkpoint is still there, unchanged; no file under a checkpoint's name is incomplete;
//! loading picks the newest complete one; the next start removes the killed save's temporary
//! file; and the next run continues.
//!
//! * `sssmnet train` (the real binary, two steps on tiny crops of Motorcycle, a checkpoint after
//!   each) killed at each stage of each file of each save, then `--resume`d: it ends with the
//!   same weights, optimiser state and log as a run that was never killed.
//! * The node's checkpoint series (`Checkpointer`, what the trainer thread saves with) in a child
//!   process of this test, killed at each stage including pruning; then a restarted series.
//!
//!     cargo test --release -p sssmnet-node --test checkpoint_kill -- --test-threads=1

mod live_common;

mod common;

use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use sssmnet::checkpoint::{self, SaveStage, KILL_AT_ENV};
use sssmnet_node::pipeline::checkpoints::{resume_from_checkpoints, Checkpointer};

use live_common::model;

/// A fresh, empty directory.
fn scratch(name: &str) -> PathBuf {
    common::scratch("checkpoint-kill", name)
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().filter_map(|e| e.ok()?.file_name().into_string().ok()).collect();
    v.sort();
    v
}

fn temp_files(dir: &Path) -> Vec<String> {
    names(dir).into_iter().filter(|n| n.contains(".tmp")).collect()
}

fn position(stage: SaveStage) -> usize {
    SaveStage::ALL.iter().position(|s| *s == stage).unwrap()
}

/// Runs `cmd`, killed at the n-th time a save reaches `stage`; whether it was killed (else it
/// completed: fewer than n saves reached that stage).
fn run_killed(mut cmd: Command, stage: SaveStage, n: usize) -> (bool, Output) {
    let out = cmd.env(KILL_AT_ENV, format!("{}:{n}", stage.name())).output().expect("starting the child");
    let killed = out.status.signal() == Some(libc::SIGKILL);
    assert!(
        killed || out.status.success(),
        "{}:{n}: neither killed nor successful ({}):\n{}",
        stage.name(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    (killed, out)
}

// ------------------------------------------------------------------------------------------------
// `sssmnet train`

const STEPS: u64 = 2;

fn train(out: &Path) -> Command {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/motorcycle");
    let mut c = Command::new(env!("CARGO_BIN_EXE_sssmnet"));
    c.arg("train").arg("--data").arg(data).arg("--out").arg(out).arg("--resume");
    c.args(["--steps", &STEPS.to_string(), "--checkpoint-every", "1", "--log-every", "1"]);
    c.args(["--crop-height", "32", "--crop-width", "64", "--scale", "0.1", "--threads", "1"]);
    c.env("OMP_NUM_THREADS", "1").env("RUST_BACKTRACE", "0").env_remove(KILL_AT_ENV);
    c
}

fn expect_success(out: &Output, what: &str) {
    assert!(out.status.success(), "{what}: {}:\n{}", out.status, String::from_utf8_lossy(&out.stderr));
}

/// The run that is never killed.
fn reference() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = scratch("train-reference");
        expect_success(&train(&dir).output().unwrap(), "the reference run");
        dir
    })
}

/// The step of the save that state.json commits.
fn committed_step(dir: &Path) -> Option<u64> {
    let text = std::fs::read_to_string(dir.join("state.json")).ok()?;
    serde_json::from_str::<serde_json::Value>(&text).ok()?["step"].as_u64()
}

/// The steps log.csv has rows for, in order.
fn logged_steps(dir: &Path) -> Vec<u64> {
    let text = std::fs::read_to_string(dir.join("log.csv")).unwrap_or_default();
    text.lines().skip(1).filter_map(|l| l.split(',').next()?.parse().ok()).collect()
}

/// What a killed run left: every file under its final name is complete, and a weights file is
/// the reference run's.
fn check_killed_run(dir: &Path, case: &str) {
    for name in names(dir).iter().filter(|n| !n.contains(".tmp")) {
        let path = dir.join(name);
        if name.ends_with(".safetensors") {
            checkpoint::load_tensors(&path).unwrap_or_else(|e| panic!("{case}: {name} is incomplete: {e}"));
        }
        if name.starts_with("step") {
            let same = std::fs::read(&path).unwrap() == std::fs::read(reference().join(name)).unwrap();
            assert!(same, "{case}: {name} differs from the reference run's");
        }
        if name == "state.json" {
            let text = std::fs::read_to_string(&path).unwrap();
            serde_json::from_str::<serde_json::Value>(&text).unwrap_or_else(|e| panic!("{case}: state.json: {e}"));
        }
    }
}

/// One kill: `sssmnet train` killed the n-th time a save reaches `stage`, then run again. False
/// when it was not killed (fewer than n files reached that stage).
fn train_killed_then_resumed(stage: SaveStage, n: usize) -> bool {
    let reference = reference();
    let case = format!("{}:{n}", stage.name());
    let dir = scratch("train-killed");
    let (killed, _) = run_killed(train(&dir), stage, n);
    if !killed {
        return false;
    }
    check_killed_run(&dir, &case);
    let leftover = temp_files(&dir);
    let mid_write = position(stage) < position(SaveStage::Renamed);
    assert_eq!(!leftover.is_empty(), mid_write, "{case}: temporary files {leftover:?}");
    let committed = committed_step(&dir);
    if logged_steps(&dir).len() as u64 == STEPS {
        // Killed in the last save: the save before it is still there.
        assert!(committed >= Some(STEPS - 1), "{case}: committed {committed:?}");
    }
    // The next run: resumes from the last committed save (fresh before the first) and ends
    // exactly where an uninterrupted run ends.
    let out = train(&dir).output().unwrap();
    expect_success(&out, &case);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let resumed = stdout.lines().find_map(|l| l.strip_prefix("resuming from ")).map(str::to_owned);
    let resumed_step = resumed.as_deref().and_then(|r| r.rsplit_once("at step ")?.1.parse().ok());
    assert_eq!(resumed_step, committed, "{case}: resumed {resumed:?}");
    assert!(temp_files(&dir).is_empty(), "{case}: temporary files left: {:?}", temp_files(&dir));
    for name in ["latest.safetensors", "optimizer.safetensors"] {
        let same = std::fs::read(dir.join(name)).unwrap() == std::fs::read(reference.join(name)).unwrap();
        assert!(same, "{case}: {name} differs from the uninterrupted run's (resumed {resumed:?})");
    }
    assert_eq!(logged_steps(&dir), (1..=STEPS).collect::<Vec<_>>(), "{case}: log.csv");
    true
}

#[test]
fn train_killed_at_every_stage_of_every_save_resumes_as_if_never_killed() {
    let stages: Vec<SaveStage> = SaveStage::ALL.iter().copied().filter(|s| s.in_every_write()).collect();
    let (mut kills, mut failed) = (0, Vec::new());
    for &stage in &stages {
        // The n-th file the run writes, until n is past the last.
        for n in 1.. {
            match std::panic::catch_unwind(|| train_killed_then_resumed(stage, n)) {
                Ok(false) => {
                    assert!(n > 2, "{}: reached by fewer than 2 files in 2 saves", stage.name());
                    break;
                }
                Ok(true) => kills += 1,
                Err(_) => {
                    kills += 1;
                    failed.push(format!("{}:{n}", stage.name()));
                }
            }
        }
    }
    println!("train: {kills} kills at {} stages, {} failed", stages.len(), failed.len());
    assert!(failed.is_empty(), "{} of {kills} kills failed: {failed:?}", failed.len());
}

// ------------------------------------------------------------------------------------------------
// The node's checkpoint series

const SERIES_CHILD: &str = "SSSMNET_CK_SERIES_DIR";

/// In the child: one checkpoint of model(2), as the node's trainer writes it.
#[test]
fn series_child() {
    let Some(dir) = std::env::var_os(SERIES_CHILD) else { return };
    Checkpointer::default().save_weights(&model(2), Path::new(&dir)).unwrap();
}

fn same_weights(a: &sssmnet::Model, b: &sssmnet::Model) -> bool {
    let (a, b) = (a.vs.variables(), b.vs.variables());
    a.len() == b.len() && a.iter().all(|(n, t)| b.get(n).is_some_and(|u| t.equal(u)))
}

#[test]
fn node_checkpoints_killed_at_every_stage_keep_the_previous_and_resume_the_newest() {
    let exe = std::env::current_exe().unwrap();
    let (previous, saved) = (model(1), model(2));
    for &stage in SaveStage::ALL {
        let case = stage.name();
        let dir = scratch(&format!("series-{case}"));
        // A previous run's four checkpoints: the new series prunes two (it keeps 3).
        let mut earlier = checkpoint::CheckpointSeries::new(&dir, "sssmnet", 10);
        let before: Vec<PathBuf> = (0..4).map(|_| earlier.save(&previous).unwrap()).collect();
        let newest_before = std::fs::read(before.last().unwrap()).unwrap();
        let mut child = Command::new(&exe);
        child.args(["series_child", "--exact", "--test-threads=1"]).env(SERIES_CHILD, &dir);
        let (killed, out) = run_killed(child, stage, 1);
        assert!(killed, "{case}: the save never reached this stage:\n{}", String::from_utf8_lossy(&out.stdout));

        let left = names(&dir);
        let checkpoints: Vec<PathBuf> =
            left.iter().filter(|n| n.ends_with(".safetensors")).map(|n| dir.join(n)).collect();
        for p in &checkpoints {
            assert!(checkpoint::looks_complete(p), "{case}: {} is incomplete", p.display());
        }
        assert_eq!(std::fs::read(before.last().unwrap()).unwrap(), newest_before, "{case}: the previous newest");
        let new_written = checkpoints.iter().any(|p| !before.contains(p));
        assert_eq!(new_written, position(stage) >= position(SaveStage::Renamed), "{case}: {left:?}");
        assert_eq!(!temp_files(&dir).is_empty(), position(stage) < position(SaveStage::Renamed), "{case}: {left:?}");

        // The restarted node resumes the newest complete checkpoint ...
        let mut resumed = model(5);
        let from = resume_from_checkpoints(&dir, &mut resumed, false).expect("nothing resumed").path;
        let expected = if new_written { &saved } else { &previous };
        assert!(same_weights(&resumed, expected), "{case}: resumed {} holds other weights", from.display());
        assert!(new_written || from == *before.last().unwrap(), "{case}: resumed {}", from.display());
        // ... and its first save removes the killed save's temporary file and prunes to 3.
        let next = Checkpointer::default().save_weights(&resumed, &dir).unwrap();
        assert!(temp_files(&dir).is_empty(), "{case}: temporary files left: {:?}", names(&dir));
        assert_eq!(names(&dir).len(), 3, "{case}: {:?}", names(&dir));
        assert_eq!(resume_from_checkpoints(&dir, &mut model(6), false).map(|r| r.path), Some(next), "{case}");
    }
}
