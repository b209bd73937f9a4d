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

/// The trainer's checkpoints, `sssmnet_<unix ms>.safetensors` in `checkpoint.dir`: a series per
/// directory (a new one when the parameter changes), which keeps the newest few of its own and
/// never deletes the one it just wrote, nor files it did not write (see `CheckpointSeries`).
#[derive(Default)]
pub struct Checkpointer {
    series: Option<checkpoint::CheckpointSeries>,
}

impl Checkpointer {
    pub fn save(&mut self, model: &Model, dir: &Path) -> sssmnet::Result<PathBuf> {
        let series = match &mut self.series {
            Some(s) if s.dir() == dir => s,
            slot => slot.insert(checkpoint::CheckpointSeries::new(dir, "sssmnet", KEEP_CHECKPOINTS)),
        };
        series.save(model)
    }
}
