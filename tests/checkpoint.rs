//! Checkpoints: a round trip gives identical outputs; a different configuration is refused with
//! an error naming the mismatch; a damaged file is refused without touching the model.

use sssmnet::{checkpoint, Model, NetConfig};
use tch::{Device, Kind, Tensor};

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("sssmnet-ckpt-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join("w.safetensors")
}

#[test]
fn round_trip_gives_identical_outputs() {
    let path = tmp("roundtrip");
    let a = Model::new(&NetConfig::fast(), Device::Cpu, 7).unwrap();
    checkpoint::save(&a, &path).unwrap();
    let b = checkpoint::load(&path, Device::Cpu).unwrap();
    assert_eq!(b.config(), a.config());
    tch::manual_seed(0);
    let l = Tensor::rand([1, 3, 64, 96], (Kind::Float, Device::Cpu));
    let r = Tensor::rand([1, 3, 64, 96], (Kind::Float, Device::Cpu));
    let (pa, pb) = (a.predict(&l, &r).unwrap(), b.predict(&l, &r).unwrap());
    assert!(pa.disparity.equal(&pb.disparity), "outputs differ after a round trip");
    // A different seed really gives different weights, so the equality above is not vacuous.
    let c = Model::new(&NetConfig::fast(), Device::Cpu, 8).unwrap();
    assert!(!c.predict(&l, &r).unwrap().disparity.equal(&pa.disparity));
}

#[test]
fn mismatched_configuration_is_refused_with_the_field_named() {
    let path = tmp("mismatch");
    checkpoint::save(&Model::new(&NetConfig::fast(), Device::Cpu, 0).unwrap(), &path).unwrap();
    let mut other_cfg = NetConfig::fast();
    other_cfg.feature.channels = 24;
    let mut other = Model::new(&other_cfg, Device::Cpu, 0).unwrap();
    let err = checkpoint::load_into(&mut other, &path).unwrap_err().to_string();
    assert!(err.contains("feature.channels") && err.contains("16") && err.contains("24"), "{err}");
    let mut paper = Model::new(&NetConfig::paper(), Device::Cpu, 0).unwrap();
    let err = checkpoint::load_into(&mut paper, &path).unwrap_err().to_string();
    assert!(err.contains("preset"), "{err}");
}

#[test]
fn damaged_file_is_refused() {
    let path = tmp("damaged");
    checkpoint::save(&Model::new(&NetConfig::fast(), Device::Cpu, 0).unwrap(), &path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let mut m = Model::new(&NetConfig::fast(), Device::Cpu, 3).unwrap();
    let before: Vec<Tensor> = m.vs.trainable_variables().iter().map(|t| t.copy()).collect();
    assert!(checkpoint::load_into(&mut m, &path).is_err());
    for (a, b) in before.iter().zip(m.vs.trainable_variables()) {
        assert!(a.equal(&b), "a failed load changed the model");
    }
    std::fs::write(&path, b"not a checkpoint").unwrap();
    assert!(checkpoint::load(&path, Device::Cpu).is_err());
}

#[test]
fn warm_start_grows_a_network_that_starts_as_the_old_one() {
    let path = tmp("warmstart");
    let mut small_cfg = NetConfig::fast();
    small_cfg.refinement = Default::default();
    let small = Model::new(&small_cfg, Device::Cpu, 5).unwrap();
    checkpoint::save(&small, &path).unwrap();
    let mut grown = Model::new(&NetConfig::fast(), Device::Cpu, 9).unwrap();
    let fresh = checkpoint::load_matching(&mut grown, &path).unwrap();
    assert!(!fresh.is_empty() && fresh.iter().all(|n| n.starts_with("refinement.")), "{fresh:?}");
    tch::manual_seed(1);
    let l = Tensor::rand([1, 3, 64, 96], (Kind::Float, Device::Cpu));
    let r = Tensor::rand([1, 3, 64, 96], (Kind::Float, Device::Cpu));
    // The refinement's output layer starts at zero: the grown network predicts what the old one did.
    let (a, b) = (small.predict(&l, &r).unwrap().disparity, grown.predict(&l, &r).unwrap().disparity);
    assert!(a.allclose(&b, 1e-5, 1e-5, false), "max diff {}", (a - b).abs().max().double_value(&[]));
    // Weights of another shape are refused.
    let paper = tmp("warmstart-paper");
    let mut p = NetConfig::paper();
    p.feature.conv_layers = 4;
    checkpoint::save(&Model::new(&p, Device::Cpu, 0).unwrap(), &paper).unwrap();
    let err = checkpoint::load_matching(&mut grown, &paper).unwrap_err().to_string();
    assert!(err.contains("shape") || err.contains("no place"), "{err}");
}

// ---------------------------------------------------------------------------------------------
// CheckpointSeries: rotation that never loses the newest checkpoint.

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use sssmnet::checkpoint::CheckpointSeries;
use sssmnet::error::Error;

fn series_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sssmnet-series-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn names(dir: &Path) -> Vec<String> {
    let mut out: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    out.sort();
    out
}

fn small_model(seed: i64) -> Model {
    Model::new(&NetConfig::fast(), Device::Cpu, seed).unwrap()
}

#[test]
fn files_with_larger_names_never_make_pruning_delete_the_new_checkpoint() {
    let dir = series_dir("larger-names");
    // What the old name-sorted pruning kept instead of each new checkpoint: files named later.
    std::fs::write(dir.join("sssmnet_9999999999999.safetensors"), b"corrupt").unwrap();
    std::fs::write(dir.join("sssmnet_9999999999998.safetensors"), b"").unwrap();
    std::fs::write(dir.join("sssmnet_best.safetensors"), b"foreign").unwrap();
    std::fs::write(dir.join("notes.txt"), b"foreign").unwrap();
    // A complete checkpoint of an earlier run, also named later: adopted, oldest, pruned first.
    checkpoint::save(&small_model(1), &dir.join("sssmnet_9999999999997.safetensors")).unwrap();
    assert!(checkpoint::looks_complete(&dir.join("sssmnet_9999999999997.safetensors")));
    assert!(!checkpoint::looks_complete(&dir.join("sssmnet_9999999999999.safetensors")));
    std::thread::sleep(Duration::from_millis(20));
    let model = small_model(2);
    let mut series = CheckpointSeries::new(&dir, "sssmnet", 3);
    let mut saved = Vec::new();
    for _ in 0..5 {
        let path = series.save(&model).unwrap();
        assert!(path.exists(), "the checkpoint just written was deleted: {:?}", names(&dir));
        checkpoint::load(&path, Device::Cpu).unwrap();
        saved.push(path);
    }
    assert_eq!(series.written(), &saved[2..], "the three newest of this run are kept");
    let left = names(&dir);
    for foreign in [
        "sssmnet_9999999999999.safetensors",
        "sssmnet_9999999999998.safetensors",
        "sssmnet_best.safetensors",
        "notes.txt",
    ] {
        assert!(left.iter().any(|n| n == foreign), "{foreign} was deleted: {left:?}");
    }
    assert!(!left.iter().any(|n| n == "sssmnet_9999999999997.safetensors"), "{left:?}");
    assert_eq!(left.len(), 4 + 3, "{left:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_clock_set_back_does_not_reorder_the_checkpoints() {
    let dir = series_dir("clock-back");
    let model = small_model(3);
    let mut series = CheckpointSeries::new(&dir, "sssmnet", 2);
    let t0 = SystemTime::now();
    let mut saved = Vec::new();
    for i in 0..4u64 {
        // Each save an hour earlier than the one before.
        let path = series.save_at(&model, t0 - Duration::from_secs(3600 * i)).unwrap();
        assert!(path.exists(), "save {i}: the checkpoint just written was deleted");
        saved.push(path);
    }
    assert_eq!(series.written(), &saved[2..]);
    assert_eq!(series.latest(), Some(saved[3].as_path()));
    let mut on_disk: Vec<PathBuf> = names(&dir).into_iter().map(|n| dir.join(n)).collect();
    on_disk.sort();
    assert_eq!(on_disk, &saved[2..], "names still increase in write order");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A PID that no process has.
fn dead_pid() -> u32 {
    (2..32768u32).rev().find(|p| !Path::new("/proc").join(p.to_string()).exists()).unwrap()
}

#[test]
fn stale_temporary_files_of_killed_saves_are_removed() {
    if !Path::new("/proc/self").exists() {
        return; // liveness of a PID is read from /proc
    }
    let dir = series_dir("stale-tmp");
    let own = std::process::id();
    let stale = [format!("sssmnet_1.safetensors.tmp{}", dead_pid()), format!("sssmnet_2.safetensors.tmp{own}")];
    let kept = ["sssmnet_3.safetensors.tmp1".to_string(), "other_4.safetensors.tmp99999".into(), "x.tmp5".into()];
    for name in stale.iter().chain(&kept) {
        std::fs::write(dir.join(name), vec![0u8; 1000]).unwrap();
    }
    let mut series = CheckpointSeries::new(&dir, "sssmnet", 3);
    let path = series.save(&small_model(4)).unwrap();
    let left = names(&dir);
    for name in &stale {
        assert!(!left.contains(name), "{name} left behind: {left:?}");
    }
    for name in &kept {
        assert!(left.contains(name), "{name} (a live process's or not ours) was deleted: {left:?}");
    }
    assert!(left.contains(&path.file_name().unwrap().to_string_lossy().into_owned()));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Makes `dir` unwritable even for root (chmod, else the immutable attribute); undone on drop.
struct ReadOnly<'a>(&'a Path, bool);

impl<'a> ReadOnly<'a> {
    fn new(dir: &'a Path) -> Option<Self> {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o555)).unwrap();
        if !writable(dir) {
            return Some(ReadOnly(dir, false));
        }
        let immutable = std::process::Command::new("chattr").arg("+i").arg(dir).status().is_ok_and(|s| s.success());
        let guard = ReadOnly(dir, immutable);
        (!writable(dir)).then_some(guard)
    }
}

impl Drop for ReadOnly<'_> {
    fn drop(&mut self) {
        use std::os::unix::fs::PermissionsExt;
        if self.1 {
            let _ = std::process::Command::new("chattr").arg("-i").arg(self.0).status();
        }
        let _ = std::fs::set_permissions(self.0, std::fs::Permissions::from_mode(0o755));
    }
}

fn writable(dir: &Path) -> bool {
    let probe = dir.join(".probe");
    let ok = std::fs::write(&probe, b"x").is_ok();
    let _ = std::fs::remove_file(&probe);
    ok
}

#[test]
fn a_failed_save_keeps_the_previous_checkpoint_and_reports_an_io_error() {
    let dir = series_dir("failed-save");
    let mut series = CheckpointSeries::new(&dir, "sssmnet", 3);
    let t0 = SystemTime::now();
    let first = series.save_at(&small_model(5), t0).unwrap();
    let before = std::fs::read(&first).unwrap();
    let check_intact = |what: &str, series: &CheckpointSeries| {
        assert_eq!(std::fs::read(&first).unwrap(), before, "{what}: the previous checkpoint changed");
        checkpoint::load(&first, Device::Cpu).unwrap_or_else(|e| panic!("{what}: {e}"));
        assert_eq!(series.written(), std::slice::from_ref(&first), "{what}");
        let left = names(&dir);
        assert!(left.iter().all(|n| !n.contains(".tmp")), "{what}: temporary file left: {left:?}");
    };

    // A full disk: the temporary file of the next save leads to /dev/full (ENOSPC on write).
    if Path::new("/dev/full").exists() {
        let t1 = t0 + Duration::from_secs(60);
        let millis = t1.duration_since(std::time::UNIX_EPOCH).unwrap().as_millis();
        let tmp = dir.join(format!("sssmnet_{millis}.safetensors.tmp{}", std::process::id()));
        std::os::unix::fs::symlink("/dev/full", &tmp).unwrap();
        let e = series.save_at(&small_model(6), t1).unwrap_err();
        match &e {
            Error::Io { source, .. } => assert_eq!(source.raw_os_error(), Some(28), "{e}"),
            _ => panic!("not an I/O error: {e}"),
        }
        assert!(!dir.join(format!("sssmnet_{millis}.safetensors")).exists());
        check_intact("full disk", &series);
    }

    // A read-only directory.
    match ReadOnly::new(&dir) {
        Some(_guard) => {
            let e = series.save_at(&small_model(7), t0 + Duration::from_secs(120)).unwrap_err();
            assert!(matches!(&e, Error::Io { .. }), "not an I/O error: {e}");
            check_intact("read-only directory", &series);
        }
        None => eprintln!("cannot make a directory read-only here; that case is not checked"),
    }

    // A checkpoint directory that cannot be created (its parent is a file).
    let blocked = dir.join("notes.txt");
    std::fs::write(&blocked, b"x").unwrap();
    let mut elsewhere = CheckpointSeries::new(blocked.join("ckpt"), "sssmnet", 3);
    assert!(matches!(elsewhere.save(&small_model(8)), Err(Error::Io { .. })));
    check_intact("uncreatable directory", &series);
    // And the series goes on once the disk is writable again.
    let next = series.save_at(&small_model(9), t0 + Duration::from_secs(180)).unwrap();
    assert!(next.exists() && first.exists());
    let _ = std::fs::remove_dir_all(&dir);
}
