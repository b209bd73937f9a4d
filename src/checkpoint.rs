//! Checkpoints: the weights and the configuration that built them, in one safetensors file. The
//! configuration travels as a JSON byte tensor named `__config__`, so a file is self-describing
//! and loading it into a different configuration fails with an error naming the mismatch.
//! Writes are atomic (temporary file, fsync, rename): a crash never leaves half a checkpoint.
//! [`CheckpointSeries`] names, rotates and prunes the checkpoints of a run.

use std::collections::HashMap;
use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;
use std::time::{SystemTime, UNIX_EPOCH};

use tch::{Device, Kind, Tensor};

use crate::config::NetConfig;
use crate::error::{Error, Result};
use crate::model::Model;

const CONFIG_KEY: &str = "__config__";

/// Entries named `__...` are not weights: the configuration, and what other writers add beside
/// the weights (`crate::scene_checkpoint`). Loading weights passes over them.
pub(crate) fn is_reserved(name: &str) -> bool {
    name.starts_with("__")
}

pub(crate) fn err(path: &Path, reason: impl Into<String>) -> Error {
    Error::Checkpoint { path: path.to_path_buf(), reason: reason.into() }
}

/// Saves `model` to `path` atomically: written to `<path>.tmp<PID>`, synced, renamed over `path`.
/// A failure (full disk, read-only directory) is an [`Error::Io`] carrying the operating system's
/// error, leaves `path` as it was (the previous checkpoint there, if any, intact) and removes the
/// temporary file.
pub fn save(model: &Model, path: &Path) -> Result<()> {
    save_tensors(&checkpoint_tensors(model, path)?, path)
}

/// What [`save`] writes: the weights by name, sorted, and the configuration.
pub(crate) fn checkpoint_tensors(model: &Model, path: &Path) -> Result<Vec<(String, Tensor)>> {
    let json = serde_json::to_vec(model.config()).map_err(|e| err(path, e.to_string()))?;
    let mut named = weight_tensors(model, "");
    named.push((CONFIG_KEY.to_string(), Tensor::from_slice(&json)));
    Ok(named)
}

/// A model's weights on the CPU, named `prefix` + the variable's name, sorted.
pub(crate) fn weight_tensors(model: &Model, prefix: &str) -> Vec<(String, Tensor)> {
    let mut named: Vec<(String, Tensor)> = (model.vs.variables().into_iter())
        .map(|(name, t)| (format!("{prefix}{name}"), t.detach().to_device(Device::Cpu)))
        .collect();
    named.sort_by(|a, b| a.0.cmp(&b.0));
    named
}

/// Saves named tensors (weights, or an optimiser's state) as `save` does: atomically, with the
/// operating system's error on failure and the previous file intact.
pub fn save_tensors(named: &[(String, Tensor)], path: &Path) -> Result<()> {
    let bytes = safetensors_bytes(named).map_err(|reason| err(path, reason))?;
    write_atomic(path, &bytes)
}

/// Writes `bytes` to `path` atomically: to `<path>.tmp<PID>`, synced, renamed over `path`, the
/// directory synced. On failure `path` is as it was and the temporary file is removed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::Io { path: dir.to_path_buf(), source: e })?;
    }
    let tmp = tmp_path(path);
    let written = write_synced(&tmp, bytes).and_then(|()| {
        std::fs::rename(&tmp, path).map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?;
        reached(SaveStage::Renamed);
        Ok(())
    });
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
        return written;
    }
    // Make the rename itself durable; a directory that cannot be synced is not an error.
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        let _ = File::open(dir).and_then(|d| d.sync_all());
    }
    reached(SaveStage::DirSynced);
    Ok(())
}

fn write_synced(path: &Path, bytes: &[u8]) -> Result<()> {
    let io = |e| Error::Io { path: path.to_path_buf(), source: e };
    let mut file = File::create(path).map_err(io)?;
    reached(SaveStage::TempCreated);
    // In two halves, so that a kill can leave a torn file behind (SaveStage::TempHalfWritten).
    let (head, tail) = bytes.split_at(bytes.len() / 2);
    file.write_all(head).map_err(io)?;
    reached(SaveStage::TempHalfWritten);
    file.write_all(tail).map_err(io)?;
    reached(SaveStage::TempWritten);
    file.sync_all().map_err(io)?;
    reached(SaveStage::TempSynced);
    Ok(())
}

/// Declares [`SaveStage`] and its list [`SaveStage::ALL`] from one list, so that no stage can be
/// missing from what the tests iterate.
macro_rules! save_stages {
    ($($(#[$doc:meta])* $stage:ident = $name:literal,)*) => {
        /// The stages of a save, in order: the points where the fault-injection tests kill the
        /// process (see [`KILL_AT_ENV`]).
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub enum SaveStage {
            $($(#[$doc])* $stage,)*
        }

        impl SaveStage {
            /// Every stage, in the order a save reaches them.
            pub const ALL: &'static [SaveStage] = &[$(SaveStage::$stage,)*];

            /// The name [`KILL_AT_ENV`] takes.
            pub fn name(self) -> &'static str {
                match self {
                    $(SaveStage::$stage => $name,)*
                }
            }
        }
    };
}

save_stages! {
    /// The temporary file is created, empty.
    TempCreated = "temp-created",
    /// Half of the bytes are in the temporary file.
    TempHalfWritten = "temp-half-written",
    /// Every byte is in the temporary file, not yet synced.
    TempWritten = "temp-written",
    /// The temporary file is synced, not yet renamed.
    TempSynced = "temp-synced",
    /// Renamed over the destination; the directory is not yet synced.
    Renamed = "renamed",
    /// The directory is synced: the file is complete and durable.
    DirSynced = "dir-synced",
    /// A [`CheckpointSeries`] has deleted one of the checkpoints it prunes (reached once per
    /// deletion; the others are still there).
    PrunedOne = "pruned-one",
    /// A [`CheckpointSeries`] has pruned.
    Pruned = "pruned",
}

impl SaveStage {
    /// Whether every [`write_atomic`] reaches this stage (the others are a series' pruning).
    pub fn in_every_write(self) -> bool {
        match self {
            SaveStage::TempCreated
            | SaveStage::TempHalfWritten
            | SaveStage::TempWritten
            | SaveStage::TempSynced
            | SaveStage::Renamed
            | SaveStage::DirSynced => true,
            SaveStage::PrunedOne | SaveStage::Pruned => false,
        }
    }
}

/// For the fault-injection tests only: `SSSMNET_CHECKPOINT_KILL_AT=<stage>[:<n>]` (a
/// [`SaveStage::name`], n from 1, default 1) makes the process SIGKILL itself the n-th time a
/// save reaches that stage. Read once per process; unset, a stage costs one atomic load.
pub const KILL_AT_ENV: &str = "SSSMNET_CHECKPOINT_KILL_AT";

fn reached(stage: SaveStage) {
    static KILL_AT: OnceLock<Option<(SaveStage, usize)>> = OnceLock::new();
    static COUNT: AtomicUsize = AtomicUsize::new(0);
    let Some((at, n)) = *KILL_AT.get_or_init(kill_at_from_env) else { return };
    if at == stage && COUNT.fetch_add(1, Ordering::SeqCst) + 1 == n {
        // SAFETY: kill(2) with this process's own PID; nothing is borrowed.
        unsafe { libc::kill(libc::getpid(), libc::SIGKILL) };
    }
}

fn kill_at_from_env() -> Option<(SaveStage, usize)> {
    let value = std::env::var(KILL_AT_ENV).ok()?;
    let (name, n) = value.split_once(':').unwrap_or((&value, "1"));
    let stage = SaveStage::ALL.iter().copied().find(|s| s.name() == name);
    match (stage, n.parse::<usize>()) {
        (Some(stage), Ok(n)) if n >= 1 => Some((stage, n)),
        _ => {
            eprintln!("warning: ignoring {KILL_AT_ENV}={value}: not <stage>[:<n>], n >= 1");
            None
        }
    }
}

/// The safetensors encoding (https://huggingface.co/docs/safetensors): u64 header length, JSON
/// header padded with spaces to 8 bytes, then the tensors' bytes back to back in `named` order.
/// Written here rather than by tch so that the file is written by our own I/O calls, whose errors
/// keep their kind (tch turns them into text).
fn safetensors_bytes(named: &[(String, Tensor)]) -> std::result::Result<Vec<u8>, String> {
    let mut header = serde_json::Map::new();
    let mut data: Vec<u8> = Vec::new();
    for (name, tensor) in named {
        let dtype = match tensor.kind() {
            Kind::Bool => "BOOL",
            Kind::Uint8 => "U8",
            Kind::Int8 => "I8",
            Kind::Int16 => "I16",
            Kind::Int => "I32",
            Kind::Int64 => "I64",
            Kind::BFloat16 => "BF16",
            Kind::Half => "F16",
            Kind::Float => "F32",
            Kind::Double => "F64",
            kind => return Err(format!("weight `{name}` has kind {kind:?}, which safetensors cannot store")),
        };
        let tensor = tensor.contiguous();
        let numel = tensor.numel();
        let start = data.len();
        data.resize(start + numel * tensor.kind().elt_size_in_bytes(), 0);
        tensor.f_copy_data_u8(&mut data[start..], numel).map_err(|e| format!("weight `{name}`: {e}"))?;
        header.insert(
            name.clone(),
            serde_json::json!({ "dtype": dtype, "shape": tensor.size(), "data_offsets": [start, data.len()] }),
        );
    }
    let mut json = serde_json::to_vec(&header).map_err(|e| e.to_string())?;
    json.resize(json.len().div_ceil(8) * 8, b' ');
    let mut out = Vec::with_capacity(8 + json.len() + data.len());
    out.extend_from_slice(&(json.len() as u64).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&data);
    Ok(out)
}

/// Whether `path` is a complete checkpoint as [`save`] writes them, judged from its header alone:
/// a safetensors header that parses, lists a `__config__` entry, and whose tensors exactly fill
/// the rest of the file. Cheap (reads the header only); used to decide what pruning may delete.
pub fn looks_complete(path: &Path) -> bool {
    fn check(path: &Path) -> Option<bool> {
        let mut file = File::open(path).ok()?;
        let len = file.metadata().ok()?.len();
        let mut n = [0u8; 8];
        file.read_exact(&mut n).ok()?;
        let n = u64::from_le_bytes(n);
        if n > 100_000_000 || n > len.saturating_sub(8) {
            return Some(false);
        }
        let mut json = vec![0u8; n as usize];
        file.read_exact(&mut json).ok()?;
        let header: serde_json::Map<String, serde_json::Value> = serde_json::from_slice(&json).ok()?;
        let mut spans: Vec<(u64, u64)> = header
            .iter()
            .filter(|(k, _)| k.as_str() != "__metadata__")
            .map(|(_, v)| {
                let o = v.get("data_offsets")?.as_array()?;
                Some((o.first()?.as_u64()?, o.get(1)?.as_u64()?))
            })
            .collect::<Option<_>>()?;
        spans.sort_unstable();
        let mut end = 0;
        for (s, e) in spans {
            if s != end || e < s {
                return Some(false);
            }
            end = e;
        }
        Some(header.contains_key(CONFIG_KEY) && 8 + n + end == len)
    }
    check(path).unwrap_or(false)
}

fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(format!(".tmp{}", std::process::id()));
    path.with_file_name(name)
}

/// The checkpoints one run writes into one directory, `<prefix>_<milliseconds>.safetensors`, at
/// most `keep` of them kept.
///
/// Pruning goes by this run's own write order, never by name or clock: the checkpoint just
/// written is never deleted, whatever the names of the other files (a clock set back, a file
/// with a larger name). Only files matching the strict name pattern are ever deleted, and of
/// those only ones this series wrote or complete checkpoints ([`looks_complete`]) that were
/// already there, last modified before the series was created (a previous run's); those go
/// first, oldest first. Corrupt, foreign and newer files are left alone. Before each save,
/// `.tmp<PID>` files that a killed save left behind (their process no longer runs) are removed.
/// A failed save leaves every existing checkpoint as it was and returns the error.
pub struct CheckpointSeries {
    dir: PathBuf,
    prefix: String,
    keep: usize,
    created: SystemTime,
    /// This series' checkpoints, oldest first.
    written: Vec<PathBuf>,
    last_stamp: u128,
}

impl CheckpointSeries {
    /// `keep` is at least 1.
    pub fn new(dir: impl Into<PathBuf>, prefix: &str, keep: usize) -> Self {
        CheckpointSeries {
            dir: dir.into(),
            prefix: prefix.to_string(),
            keep: keep.max(1),
            created: SystemTime::now(),
            written: Vec::new(),
            last_stamp: 0,
        }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// This series' checkpoints that were kept, oldest first.
    pub fn written(&self) -> &[PathBuf] {
        &self.written
    }

    /// The checkpoint this series wrote last.
    pub fn latest(&self) -> Option<&Path> {
        self.written.last().map(PathBuf::as_path)
    }

    /// Saves a new checkpoint named after the current time, then prunes; returns its path.
    pub fn save(&mut self, model: &Model) -> Result<PathBuf> {
        self.save_at(model, SystemTime::now())
    }

    /// [`CheckpointSeries::save`] of a file that `write` writes (atomically) at the path given.
    pub fn save_with(&mut self, write: impl FnOnce(&Path) -> Result<()>) -> Result<PathBuf> {
        self.save_with_at(write, SystemTime::now())
    }

    /// [`CheckpointSeries::save`] with the time that names the file given. Names increase within
    /// a series even if the clock goes back, and never replace an existing file.
    pub fn save_at(&mut self, model: &Model, now: SystemTime) -> Result<PathBuf> {
        self.save_with_at(|path| save(model, path), now)
    }

    fn save_with_at(&mut self, write: impl FnOnce(&Path) -> Result<()>, now: SystemTime) -> Result<PathBuf> {
        std::fs::create_dir_all(&self.dir).map_err(|e| Error::Io { path: self.dir.clone(), source: e })?;
        let millis = now.duration_since(UNIX_EPOCH).map(|d| d.as_millis()).unwrap_or(0);
        let mut stamp = millis.max(self.last_stamp + 1);
        while self.path_for(stamp).exists() {
            stamp += 1;
        }
        let path = self.path_for(stamp);
        self.remove_stale_tmp_files(&tmp_path(&path));
        write(&path)?;
        self.last_stamp = stamp;
        self.written.push(path.clone());
        self.prune();
        Ok(path)
    }

    fn path_for(&self, stamp: u128) -> PathBuf {
        self.dir.join(format!("{}_{stamp}.safetensors", self.prefix))
    }

    /// `<prefix>_<digits>.safetensors`.
    fn is_checkpoint_name(&self, name: &str) -> bool {
        let Some(rest) = name.strip_prefix(self.prefix.as_str()).and_then(|r| r.strip_prefix('_')) else {
            return false;
        };
        let digits = rest.len() - rest.trim_start_matches(|c: char| c.is_ascii_digit()).len();
        (1..=39).contains(&digits) && &rest[digits..] == ".safetensors"
    }

    /// This directory's files named like this series' checkpoints.
    fn checkpoints(&self) -> Vec<PathBuf> {
        let Ok(entries) = std::fs::read_dir(&self.dir) else { return Vec::new() };
        entries
            .filter_map(|e| e.ok())
            .filter(|e| e.file_type().is_ok_and(|t| t.is_file() || t.is_symlink()))
            .filter(|e| e.file_name().to_str().is_some_and(|n| self.is_checkpoint_name(n)))
            .map(|e| e.path())
            .collect()
    }

    /// Removes temporary files of saves whose process is gone (and this process's own, except
    /// `keep_tmp`, the one about to be written: this series saves one file at a time).
    fn remove_stale_tmp_files(&self, keep_tmp: &Path) {
        remove_stale_temp_files(&self.dir, |base| self.is_checkpoint_name(base), Some(keep_tmp));
    }

    fn prune(&mut self) {
        let mut adopted: Vec<(SystemTime, PathBuf)> = self
            .checkpoints()
            .into_iter()
            .filter(|path| !self.written.contains(path))
            .filter_map(|path| {
                let modified = std::fs::symlink_metadata(&path).ok().filter(|m| m.is_file())?.modified().ok()?;
                (modified < self.created && looks_complete(&path)).then_some((modified, path))
            })
            .collect();
        adopted.sort();
        let mut order: Vec<PathBuf> = adopted.into_iter().map(|(_, p)| p).collect();
        order.extend(self.written.iter().cloned());
        // The last one, just written, is never among the excess (keep >= 1).
        let excess = order.len().saturating_sub(self.keep);
        for path in order.iter().take(excess) {
            let _ = std::fs::remove_file(path);
            reached(SaveStage::PrunedOne);
        }
        self.written.retain(|p| p.exists());
        reached(SaveStage::Pruned);
    }
}

/// Removes the temporary files that [`write_atomic`] left in `dir` when its process was killed:
/// `<base>.tmp<PID>` with `ours(base)`, whose process no longer runs or is this one (a PID reused,
/// as in a restarted container), except `keep`.
pub fn remove_stale_temp_files(dir: &Path, ours: impl Fn(&str) -> bool, keep: Option<&Path>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let own = std::process::id();
    for entry in entries.filter_map(|e| e.ok()) {
        let name = entry.file_name();
        let Some((base, pid)) = name.to_str().and_then(temp_name) else { continue };
        let path = entry.path();
        let file = entry.file_type().is_ok_and(|t| t.is_file() || t.is_symlink());
        let stale = if pid == own { keep != Some(path.as_path()) } else { !process_alive(pid, &path) };
        if file && ours(base) && stale {
            let _ = std::fs::remove_file(&path);
        }
    }
}

/// The base name and PID of a temporary file's name, `<base>.tmp<PID>`.
fn temp_name(name: &str) -> Option<(&str, u32)> {
    let (base, pid) = name.rsplit_once(".tmp")?;
    if pid.is_empty() || !pid.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    Some((base, pid.parse().ok()?))
}

/// Whether process `pid` still runs; where that cannot be known, a temporary file counts as
/// live for a day.
fn process_alive(pid: u32, tmp: &Path) -> bool {
    if cfg!(target_os = "linux") {
        return Path::new("/proc").join(pid.to_string()).exists();
    }
    let age = std::fs::metadata(tmp).ok().and_then(|m| m.modified().ok()).and_then(|t| t.elapsed().ok());
    age.is_none_or(|a| a < std::time::Duration::from_secs(24 * 3600))
}

/// Reads only the configuration stored in a checkpoint.
pub fn read_config(path: &Path) -> Result<NetConfig> {
    let tensors = read(path)?;
    config_of(path, &tensors)
}

pub(crate) fn read(path: &Path) -> Result<HashMap<String, Tensor>> {
    if !path.exists() {
        return Err(err(path, "file does not exist"));
    }
    let tensors =
        Tensor::read_safetensors(path).map_err(|e| err(path, format!("not a readable safetensors file: {e}")))?;
    Ok(tensors.into_iter().collect())
}

pub(crate) fn config_of(path: &Path, tensors: &HashMap<String, Tensor>) -> Result<NetConfig> {
    let t = tensors.get(CONFIG_KEY).ok_or_else(|| err(path, format!("no `{CONFIG_KEY}` entry")))?;
    let bytes: Vec<u8> =
        Vec::<u8>::try_from(t.to_kind(Kind::Uint8).flatten(0, -1)).map_err(|e| err(path, e.to_string()))?;
    serde_json::from_slice(&bytes).map_err(|e| err(path, format!("configuration is not valid: {e}")))
}

/// Loads a checkpoint, building the network from the configuration it carries.
pub fn load(path: &Path, device: Device) -> Result<Model> {
    let tensors = read(path)?;
    let config = config_of(path, &tensors)?;
    let mut model = Model::new(&config, device, 0)?;
    fill(&mut model, path, &tensors)?;
    Ok(model)
}

/// Loads weights into an existing model; the stored configuration must equal the model's.
pub fn load_into(model: &mut Model, path: &Path) -> Result<()> {
    let tensors = read(path)?;
    let stored = config_of(path, &tensors)?;
    if &stored != model.config() {
        return Err(err(path, format!("configuration mismatch: {}", describe_mismatch(&stored, model.config()))));
    }
    fill(model, path, &tensors)
}

/// Warm start of a larger network: copies every weight of the checkpoint into the model variable
/// of the same name and shape, and returns the names of the model's variables the checkpoint does
/// not have (left at their initialisation). A checkpoint weight the model lacks, or of another
/// shape, is an error: this grows a network, it does not reshape one.
pub fn load_matching(model: &mut Model, path: &Path) -> Result<Vec<String>> {
    let tensors = read(path)?;
    copy_weights(model, path, &tensors, Missing::Keep)
}

/// Lists the fields that differ, e.g. `feature.channels: checkpoint 64, expected 16`.
pub fn describe_mismatch(stored: &NetConfig, expected: &NetConfig) -> String {
    let (a, b) = (serde_json::to_value(stored).unwrap_or_default(), serde_json::to_value(expected).unwrap_or_default());
    let mut diffs = Vec::new();
    diff_json("", &a, &b, &mut diffs);
    if diffs.is_empty() {
        "none".into()
    } else {
        diffs.join(", ")
    }
}

fn diff_json(prefix: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
    match (a, b) {
        (serde_json::Value::Object(x), serde_json::Value::Object(y)) => {
            for (k, va) in x {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                match y.get(k) {
                    Some(vb) => diff_json(&key, va, vb, out),
                    None => out.push(format!("{key}: only in checkpoint")),
                }
            }
        }
        _ if a != b => out.push(format!("{prefix}: checkpoint {a}, expected {b}")),
        _ => {}
    }
}

pub(crate) fn fill(model: &mut Model, path: &Path, tensors: &HashMap<String, Tensor>) -> Result<()> {
    copy_weights(model, path, tensors, Missing::Refuse).map(|_| ())
}

/// What to do with a model variable the checkpoint lacks.
#[derive(Clone, Copy, PartialEq)]
enum Missing {
    Refuse,
    /// Leave it at its initialisation (and report its name).
    Keep,
}

/// Copies the checkpoint's weights into the model's variables of the same name. Every checkpoint
/// weight must fit a variable; the model's variables it lacks are refused or kept (`missing`) and
/// returned, sorted. Validated in full first, then copied: a bad file never leaves a half-loaded model.
fn copy_weights(
    model: &mut Model,
    path: &Path,
    tensors: &HashMap<String, Tensor>,
    missing: Missing,
) -> Result<Vec<String>> {
    let vars = model.vs.variables();
    let mut fresh: Vec<String> = vars.keys().filter(|k| !tensors.contains_key(*k)).cloned().collect();
    fresh.sort();
    if let (Missing::Refuse, Some(name)) = (missing, fresh.first()) {
        return Err(err(path, format!("missing weight `{name}`")));
    }
    for (name, src) in tensors.iter().filter(|(k, _)| !is_reserved(k)) {
        match vars.get(name) {
            None => return Err(err(path, format!("unexpected weight `{name}`: no place in this network"))),
            Some(v) if v.size() != src.size() => {
                return Err(err(
                    path,
                    format!("weight `{name}` has shape {:?}, the network needs {:?}", src.size(), v.size()),
                ))
            }
            Some(_) => {}
        }
    }
    tch::no_grad(|| {
        for (name, mut var) in vars {
            if let Some(src) = tensors.get(&name) {
                var.copy_(&src.to_device(var.device()).to_kind(var.kind()));
            }
        }
    });
    Ok(fresh)
}

/// Reads the named tensors of a file written by `save_tensors`.
pub fn load_tensors(path: &Path) -> Result<HashMap<String, Tensor>> {
    read(path)
}
