//! Checkpoints of the adapted weights in `checkpoint.dir`: written atomically, the newest few kept,
//! the newest valid one resumed at start.

use std::path::{Path, PathBuf};

use sssmnet::{checkpoint, Model};

const KEEP_CHECKPOINTS: usize = 3;

/// The newest checkpoint in `dir` that loads into a model of `config`; corrupt ones are reported
/// and skipped, never half loaded.
pub fn resume_from_checkpoints(dir: &Path, model: &mut Model) -> Option<PathBuf> {
    let mut files: Vec<(std::time::SystemTime, PathBuf)> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .filter_map(|p| Some((std::fs::metadata(&p).ok()?.modified().ok()?, p)))
        .collect();
    files.sort_by(|a, b| b.0.cmp(&a.0).then(b.1.cmp(&a.1)));
    for (_, path) in files {
        match checkpoint::load_into(model, &path) {
            Ok(()) => return Some(path),
            Err(e) => log::warn!("skipping checkpoint {}: {e}", path.display()),
        }
    }
    None
}

/// Writes `model` as `sssmnet_<unix ms>.safetensors` in `dir` and prunes the oldest beyond the
/// newest few.
pub fn save(model: &Model, dir: &Path) -> sssmnet::Result<PathBuf> {
    let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_millis()).unwrap_or(0);
    let path = dir.join(format!("sssmnet_{stamp}.safetensors"));
    checkpoint::save(model, &path)?;
    prune_checkpoints(dir);
    Ok(path)
}

fn prune_checkpoints(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("sssmnet_") && n.ends_with(".safetensors"))
        })
        .collect();
    files.sort();
    while files.len() > KEEP_CHECKPOINTS {
        let _ = std::fs::remove_file(files.remove(0));
    }
}
