//! Checkpoints of the adapted weights in `checkpoint.dir`: written atomically, the newest few kept,
//! the newest valid one resumed at start. With scene memory on, a checkpoint holds every
//! remembered scene (`sssmnet::scene_checkpoint`) and a restart recalls them, new scenes still
//! starting from the initial weights; without it, the one set of weights becomes the model.

use std::path::{Path, PathBuf};

use sssmnet::online::OnlineLearner;
use sssmnet::scene_checkpoint::{self, SavedScene};
use sssmnet::{checkpoint, Model};

use super::health::weights_finite;

const KEEP_CHECKPOINTS: usize = 3;

/// What [`resume_from_checkpoints`] resumed.
#[derive(Debug)]
pub struct Resumed {
    pub path: PathBuf,
    /// The scenes the checkpoint remembered, least recently seen first (empty when the model
    /// took its weights instead).
    pub scenes: Vec<SavedScene>,
}

/// The newest checkpoint in `dir` that loads into a model of `model`'s configuration; corrupt ones
/// are reported and skipped, never half loaded. With `scenes` (scene memory on) and a checkpoint
/// of the scene memory, `model`, the initial weights new scenes start from, is left as it is and
/// the scenes are returned; otherwise `model` takes the checkpoint's weights (the scene in view's,
/// for a checkpoint of the scene memory).
pub fn resume_from_checkpoints(dir: &Path, model: &mut Model, scenes: bool) -> Option<Resumed> {
    let mut files: Vec<(std::time::SystemTime, PathBuf)> = std::fs::read_dir(dir)
        .ok()?
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .filter_map(|p| Some((std::fs::metadata(&p).ok()?.modified().ok()?, p)))
        .collect();
    files.sort_by(|a, b| b.0.cmp(&a.0).then(b.1.cmp(&a.1)));
    for (_, path) in files {
        match scene_checkpoint::resume(&path, model, scenes) {
            Ok(scenes) => return Some(Resumed { path, scenes }),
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
    /// Saves what inference runs: every remembered scene's published weights with scene memory on
    /// (a parked scene whose weights are not finite is left out and logged), the published
    /// weights otherwise. Published weights of the scene in view that are not finite are an error:
    /// a resume must never load them.
    pub fn save(&mut self, learner: &OnlineLearner, dir: &Path) -> Result<PathBuf, String> {
        let published = learner.published();
        if !weights_finite(published) {
            return Err("the published weights are not finite; not saved".into());
        }
        let mut scenes = learner.remembered_scenes();
        scenes.retain(|s| {
            let finite = s.in_view || weights_finite(s.weights);
            if !finite {
                log::error!("scene {}: its published weights are not finite; left out of the checkpoint", s.id);
            }
            finite
        });
        let saved = if scenes.is_empty() {
            self.series(dir).save(published)
        } else {
            self.series(dir).save_with(|path| scene_checkpoint::save(&scenes, published, path))
        };
        saved.map_err(|e| e.to_string())
    }

    /// Saves one set of weights (the checkpoint of a node without scene memory).
    pub fn save_weights(&mut self, model: &Model, dir: &Path) -> sssmnet::Result<PathBuf> {
        self.series(dir).save(model)
    }

    fn series(&mut self, dir: &Path) -> &mut checkpoint::CheckpointSeries {
        // A new series when the directory changes.
        if self.series.as_ref().is_some_and(|s| s.dir() != dir) {
            self.series = None;
        }
        self.series.get_or_insert_with(|| checkpoint::CheckpointSeries::new(dir, "sssmnet", KEEP_CHECKPOINTS))
    }
}
