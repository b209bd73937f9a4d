//! Checkpoints: the weights and the configuration that built them, in one safetensors file. The
//! configuration travels as a JSON byte tensor named `__config__`, so a file is self-describing
//! and loading it into a different configuration fails with an error naming the mismatch.
//! Writes are atomic (temporary file, fsync, rename): a crash never leaves half a checkpoint.

use std::collections::HashMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use tch::{Device, Kind, Tensor};

use crate::config::NetConfig;
use crate::error::{Error, Result};
use crate::model::Model;

const CONFIG_KEY: &str = "__config__";

fn err(path: &Path, reason: impl Into<String>) -> Error {
    Error::Checkpoint { path: path.to_path_buf(), reason: reason.into() }
}

/// Saves `model` to `path` atomically.
pub fn save(model: &Model, path: &Path) -> Result<()> {
    let json = serde_json::to_vec(model.config()).map_err(|e| err(path, e.to_string()))?;
    let mut named: Vec<(String, Tensor)> =
        model.vs.variables().into_iter().map(|(name, t)| (name, t.detach().to_device(Device::Cpu))).collect();
    named.sort_by(|a, b| a.0.cmp(&b.0));
    named.push((CONFIG_KEY.to_string(), Tensor::from_slice(&json)));
    let tmp = tmp_path(path);
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::Io { path: dir.to_path_buf(), source: e })?;
    }
    Tensor::write_safetensors(&named, &tmp).map_err(|e| err(&tmp, e.to_string()))?;
    let io = |e| Error::Io { path: tmp.clone(), source: e };
    File::open(&tmp).and_then(|f| f.sync_all()).map_err(io)?;
    std::fs::rename(&tmp, path).map_err(|e| Error::Io { path: path.to_path_buf(), source: e })?;
    Ok(())
}

fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(format!(".tmp{}", std::process::id()));
    path.with_file_name(name)
}

/// Reads only the configuration stored in a checkpoint.
pub fn read_config(path: &Path) -> Result<NetConfig> {
    let tensors = read(path)?;
    config_of(path, &tensors)
}

fn read(path: &Path) -> Result<HashMap<String, Tensor>> {
    if !path.exists() {
        return Err(err(path, "file does not exist"));
    }
    let tensors =
        Tensor::read_safetensors(path).map_err(|e| err(path, format!("not a readable safetensors file: {e}")))?;
    Ok(tensors.into_iter().collect())
}

fn config_of(path: &Path, tensors: &HashMap<String, Tensor>) -> Result<NetConfig> {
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

fn fill(model: &mut Model, path: &Path, tensors: &HashMap<String, Tensor>) -> Result<()> {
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
    for (name, src) in tensors.iter().filter(|(k, _)| *k != CONFIG_KEY) {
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

/// Saves any named tensors (an optimiser's state, say) atomically, as `save` does weights.
pub fn save_tensors(named: &[(String, Tensor)], path: &Path) -> Result<()> {
    let tmp = tmp_path(path);
    Tensor::write_safetensors(named, &tmp).map_err(|e| err(&tmp, e.to_string()))?;
    File::open(&tmp).and_then(|f| f.sync_all()).map_err(|e| Error::Io { path: tmp.clone(), source: e })?;
    std::fs::rename(&tmp, path).map_err(|e| Error::Io { path: path.to_path_buf(), source: e })
}

/// Reads the named tensors of a file written by `save_tensors`.
pub fn load_tensors(path: &Path) -> Result<HashMap<String, Tensor>> {
    read(path)
}
