//! Checkpoints of the scene memory: every remembered scene's published weights and appearance
//! in one file, so that a restarted node recalls the scenes it had adapted to, and new scenes
//! still start from the initial (shipped) weights. Saving only the scene in view, and resuming
//! it as the model, made that one scene's adaptation the starting point of every other scene.
//!
//! The file is a checkpoint ([`crate::checkpoint`]) of the scene in view's weights, which any
//! checkpoint reader loads as before, with two kinds of entry besides, passed over by those
//! readers (`__`-names, [`crate::checkpoint`]):
//! - `__scenes__`: JSON, the scenes least recently seen first: `{"id", "in_view", "descriptor"}`
//!   ([`SceneDescriptor::shares`]);
//! - `__scene__.<id>.<weight>`: each scene's weights.
//!
//! Only the published weights are saved, what inference ran for the scene: its optimiser, replay
//! buffer and held-back frames start afresh when the scene comes back.

use std::collections::HashMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use tch::Tensor;

use crate::checkpoint::{
    checkpoint_tensors, config_of, describe_mismatch, err, fill, read, save_tensors, weight_tensors,
};
use crate::error::Result;
use crate::model::Model;
use crate::scene_memory::SceneDescriptor;

const SCENES_KEY: &str = "__scenes__";

fn weights_prefix(id: u64) -> String {
    format!("__scene__.{id}.")
}

/// One remembered scene: its number, its appearance, its published weights (`M`: borrowed when
/// saved, owned when loaded) and whether it was in view.
#[derive(Debug)]
pub struct SceneEntry<M> {
    pub id: u64,
    pub key: SceneDescriptor,
    pub weights: M,
    pub in_view: bool,
}

pub type SavedScene = SceneEntry<Model>;

#[derive(Serialize, Deserialize)]
struct SceneRecord {
    id: u64,
    in_view: bool,
    descriptor: Vec<f64>,
}

/// Saves `scenes` (least recently seen first) atomically to `path`; the weights any checkpoint
/// reader loads are those of the scene in view, or `fallback`'s when none is.
pub fn save(scenes: &[SceneEntry<&Model>], fallback: &Model, path: &Path) -> Result<()> {
    let in_view = scenes.iter().find(|s| s.in_view).map_or(fallback, |s| s.weights);
    let mut named = checkpoint_tensors(in_view, path)?;
    let records: Vec<SceneRecord> = (scenes.iter())
        .map(|s| SceneRecord { id: s.id, in_view: s.in_view, descriptor: s.key.shares().to_vec() })
        .collect();
    let json = serde_json::to_vec(&records).map_err(|e| err(path, e.to_string()))?;
    named.push((SCENES_KEY.to_string(), Tensor::from_slice(&json)));
    for s in scenes {
        named.extend(weight_tensors(s.weights, &weights_prefix(s.id)));
    }
    save_tensors(&named, path)
}

/// The scenes of a checkpoint written by [`save`], least recently seen first, each a copy of
/// `like` (same configuration, same device) with its weights; `None` for a checkpoint without
/// scenes. A file whose configuration is not `like`'s, or whose scenes are incomplete or
/// malformed, is an error, and nothing of it is returned.
pub fn load(path: &Path, like: &Model) -> Result<Option<Vec<SavedScene>>> {
    let tensors = read(path)?;
    check_config(path, &tensors, like)?;
    scenes_in(path, &tensors, like)
}

/// A node's resume from one checkpoint, read once: with `scenes` and a checkpoint of the scene
/// memory, its scenes ([`load`]), `model` (the weights new scenes start from) left as it is;
/// otherwise `model` takes the checkpoint's weights (the scene in view's, for a checkpoint of the
/// scene memory) and no scenes are returned. Malformed scenes are an error either way, and an
/// error leaves `model` as it was.
pub fn resume(path: &Path, model: &mut Model, scenes: bool) -> Result<Vec<SavedScene>> {
    let tensors = read(path)?;
    check_config(path, &tensors, model)?;
    match scenes_in(path, &tensors, model)? {
        Some(saved) if scenes => Ok(saved),
        _ => fill(model, path, &tensors).map(|()| Vec::new()),
    }
}

fn check_config(path: &Path, tensors: &HashMap<String, Tensor>, like: &Model) -> Result<()> {
    let stored = config_of(path, tensors)?;
    if &stored != like.config() {
        return Err(err(path, format!("configuration mismatch: {}", describe_mismatch(&stored, like.config()))));
    }
    Ok(())
}

fn scenes_in(path: &Path, tensors: &HashMap<String, Tensor>, like: &Model) -> Result<Option<Vec<SavedScene>>> {
    let Some(json) = tensors.get(SCENES_KEY) else { return Ok(None) };
    let bytes = Vec::<u8>::try_from(json.flatten(0, -1)).map_err(|e| err(path, e.to_string()))?;
    let records: Vec<SceneRecord> =
        serde_json::from_slice(&bytes).map_err(|e| err(path, format!("`{SCENES_KEY}` is not valid: {e}")))?;
    let mut scenes = Vec::with_capacity(records.len());
    for r in records {
        if scenes.iter().any(|s: &SavedScene| s.id == r.id) {
            return Err(err(path, format!("scene {} is listed twice", r.id)));
        }
        let key = SceneDescriptor::from_shares(&r.descriptor).map_err(|e| err(path, format!("scene {}: {e}", r.id)))?;
        let prefix = weights_prefix(r.id);
        let own: HashMap<String, Tensor> = (tensors.iter())
            .filter_map(|(k, t)| Some((k.strip_prefix(&prefix)?.to_string(), t.shallow_clone())))
            .collect();
        let mut weights = like.duplicate()?;
        fill(&mut weights, path, &own).map_err(|e| err(path, format!("scene {}: {e}", r.id)))?;
        scenes.push(SceneEntry { id: r.id, key, weights, in_view: r.in_view });
    }
    if scenes.iter().filter(|s| s.in_view).count() > 1 {
        return Err(err(path, "more than one scene in view"));
    }
    Ok(Some(scenes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::NetConfig;
    use tch::{Device, Kind};

    fn model(seed: i64) -> Model {
        Model::new(&NetConfig::fast(), Device::Cpu, seed).unwrap()
    }

    fn grey(v: f64) -> SceneDescriptor {
        SceneDescriptor::of(&Tensor::full([1, 3, 4, 4], v, (Kind::Float, Device::Cpu))).unwrap()
    }

    fn same(a: &Model, b: &Model) -> bool {
        let (va, vb) = (a.vs.variables(), b.vs.variables());
        va.len() == vb.len() && va.iter().all(|(k, t)| vb.get(k).is_some_and(|u| t.equal(u)))
    }

    fn dir(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("sssmnet_scene_ckpt_{name}_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn scenes_round_trip_and_plain_readers_get_the_scene_in_view() {
        let (a, b, initial) = (model(1), model(2), model(0));
        let scenes = [
            SceneEntry { id: 3, key: grey(0.1), weights: &a, in_view: false },
            SceneEntry { id: 5, key: grey(0.9), weights: &b, in_view: true },
        ];
        let d = dir("round_trip");
        let path = d.join("s.safetensors");
        save(&scenes, &initial, &path).unwrap();
        let back = load(&path, &initial).unwrap().expect("the scenes are in the file");
        assert_eq!(back.iter().map(|s| (s.id, s.in_view)).collect::<Vec<_>>(), vec![(3, false), (5, true)]);
        assert_eq!((back[0].key.clone(), back[1].key.clone()), (grey(0.1), grey(0.9)));
        assert!(same(&back[0].weights, &a) && same(&back[1].weights, &b));
        // Any checkpoint reader gets the weights of the scene in view.
        assert!(same(&crate::checkpoint::load(&path, Device::Cpu).unwrap(), &b));
        let mut into = model(7);
        crate::checkpoint::load_into(&mut into, &path).unwrap();
        assert!(same(&into, &b));
        // A resume returns the scenes and leaves the model, or gives the model the in-view weights.
        let mut resumed = model(7);
        assert_eq!(resume(&path, &mut resumed, true).unwrap().len(), 2);
        assert!(same(&resumed, &model(7)), "a resume with the scenes changed the model");
        assert!(resume(&path, &mut resumed, false).unwrap().is_empty());
        assert!(same(&resumed, &b));
        // A plain checkpoint has no scenes: the model takes its weights either way.
        let plain = d.join("plain.safetensors");
        crate::checkpoint::save(&a, &plain).unwrap();
        assert!(load(&plain, &initial).unwrap().is_none());
        assert!(resume(&plain, &mut resumed, true).unwrap().is_empty());
        assert!(same(&resumed, &a));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn malformed_scenes_are_refused_whole() {
        let (a, initial) = (model(1), model(0));
        let d = dir("malformed");
        let path = d.join("s.safetensors");
        let write = |records: &[u8], with_weights: bool| {
            let mut named = checkpoint_tensors(&a, &path).unwrap();
            named.push((SCENES_KEY.to_string(), Tensor::from_slice(records)));
            if with_weights {
                named.extend(weight_tensors(&a, &weights_prefix(1)));
            }
            save_tensors(&named, &path).unwrap();
            load(&path, &initial).map(|s| s.map(|s| s.len()))
        };
        let good = serde_json::to_vec(&[SceneRecord { id: 1, in_view: true, descriptor: grey(0.5).shares().to_vec() }])
            .unwrap();
        assert_eq!(write(&good, true).unwrap(), Some(1));
        let record = |id, in_view, descriptor: Vec<f64>| SceneRecord { id, in_view, descriptor };
        let json = |r: &[SceneRecord]| serde_json::to_vec(r).unwrap();
        let shares = grey(0.5).shares().to_vec();
        let cases: [(Vec<u8>, bool, &str); 6] = [
            (good.clone(), false, "missing weight"),
            (b"{not json".to_vec(), true, "is not valid"),
            (json(&[record(1, true, vec![0.5])]), true, "shares"),
            (json(&[record(1, true, vec![1.0; 24])]), true, "1/3"),
            (json(&[record(1, false, shares.clone()), record(1, false, shares.clone())]), true, "twice"),
            (json(&[record(1, true, shares.iter().map(|v| -v).collect())]), true, "non-negative"),
        ];
        for (records, with_weights, says) in cases {
            let e = write(&records, with_weights).expect_err(says).to_string();
            assert!(e.contains(says), "`{e}` does not say `{says}`");
        }
        // Another network's checkpoint.
        let other = Model::new(&NetConfig::preset("realtime").unwrap(), Device::Cpu, 0).unwrap();
        assert!(load(&path, &other).unwrap_err().to_string().contains("configuration mismatch"));
        let _ = std::fs::remove_dir_all(&d);
    }
}
