//! Inference's copy of the weights the trainer last published for each scene it remembers
//! (`online_learning.scene_memory`), so that inference changes weights on the first frame of
//! another scene. The trainer notices a change only after the step it is in and the frame's
//! admission (about 0.8 s at 463x370 on one core, BENCHMARKS.md): a remembered scene would
//! otherwise be inferred with the last scene's weights for the first few frames.

use sssmnet::scene_memory::{recognise_among, Recognition, SceneDescriptor};
use sssmnet::Model;

struct Entry {
    id: u64,
    key: SceneDescriptor,
    weights: Model,
    used_at: u64,
}

/// What inference is to run a frame with.
enum Choice<'a> {
    /// The weights in use are for the frame's scene (or for any scene).
    Keep,
    /// A remembered scene's weights.
    Scene(&'a Model),
    /// No remembered scene is the frame's: the initial weights.
    Initial,
}

#[derive(Default)]
pub(crate) struct SceneWeights {
    entries: Vec<Entry>,
    /// The scene of the weights in use (None: the initial weights, or weights for any scene).
    in_use: Option<u64>,
    clock: u64,
}

impl SceneWeights {
    /// Stores the trainer's handover for scene `id` (now in use), keeping at most `capacity`
    /// scenes (the least recently used forgotten).
    pub(crate) fn store(&mut self, id: u64, key: SceneDescriptor, weights: Model, capacity: usize) {
        self.clock += 1;
        self.in_use = Some(id);
        self.entries.retain(|e| e.id != id);
        self.entries.push(Entry { id, key, weights, used_at: self.clock });
        while self.entries.len() > capacity.max(1) {
            let oldest = (self.entries.iter().enumerate()).min_by_key(|(_, e)| e.used_at).map(|(i, _)| i);
            if let Some(i) = oldest {
                self.entries.remove(i);
            }
        }
    }

    /// Whether the weights in use are one scene's (else any frame keeps them).
    pub(crate) fn in_use(&self) -> bool {
        self.in_use.is_some()
    }

    /// Weights for any scene are in use (scene memory off): nothing to choose.
    pub(crate) fn forget_all(&mut self) {
        self.entries.clear();
        self.in_use = None;
    }

    /// Takes the trainer's hand-over of the weights inference now runs: scene `scene`'s (stored,
    /// [`SceneWeights::store`]), or weights for any scene (None: scene memory off).
    pub(crate) fn handed_over(&mut self, scene: Option<(u64, SceneDescriptor)>, weights: Model, capacity: usize) {
        match scene {
            Some((id, key)) => self.store(id, key, weights, capacity),
            None => self.forget_all(),
        }
    }

    /// Sets `model` to the weights for a frame of appearance `frame` ([`SceneWeights::choose`]),
    /// `initial` for a scene none of them is for; true when it changed them.
    pub(crate) fn switch(
        &mut self,
        frame: &SceneDescriptor,
        threshold: f64,
        model: &mut Model,
        initial: &Model,
    ) -> sssmnet::Result<bool> {
        match self.choose(frame, threshold) {
            Choice::Keep => Ok(false),
            Choice::Scene(w) => model.copy_weights_from(w).map(|()| true),
            Choice::Initial => model.copy_weights_from(initial).map(|()| true),
        }
    }

    /// The weights for a frame of appearance `frame`, by the learner's rule
    /// ([`recognise_among`]): those in use while the frame is their scene's, else a remembered
    /// scene's, else the initial weights. Only the trainer's handovers decide which scene initial
    /// weights are for.
    fn choose(&mut self, frame: &SceneDescriptor, threshold: f64) -> Choice<'_> {
        let Some(in_use) = self.in_use else { return Choice::Keep };
        let active = self.entries.iter().position(|e| e.id == in_use);
        match recognise_among(self.entries.iter().map(|e| &e.key), active, frame, threshold) {
            Recognition::Same => Choice::Keep,
            Recognition::Seen(i) => {
                self.clock += 1;
                let e = &mut self.entries[i];
                e.used_at = self.clock;
                self.in_use = Some(e.id);
                Choice::Scene(&e.weights)
            }
            Recognition::New => {
                self.in_use = None;
                Choice::Initial
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sssmnet::config::NetConfig;
    use tch::{Device, Kind, Tensor};

    fn grey(v: f64) -> SceneDescriptor {
        SceneDescriptor::of(&Tensor::full([1, 3, 4, 4], v, (Kind::Float, Device::Cpu))).unwrap()
    }

    fn model(seed: i64) -> Model {
        Model::new(&NetConfig::fast(), Device::Cpu, seed).unwrap()
    }

    /// The sum of all weights: which model a choice handed out.
    fn tag(m: &Model) -> f64 {
        m.vs.variables().values().map(|t| t.sum(Kind::Double).double_value(&[])).sum()
    }

    #[test]
    fn a_frame_of_another_scene_gets_that_scene_s_weights_or_the_initial_ones() {
        let (a, b, c) = (grey(0.05), grey(0.5), grey(0.95));
        let (wa, wb) = (model(1), model(2));
        let (ta, tb) = (tag(&wa), tag(&wb));
        assert_ne!(ta, tb);
        let mut w = SceneWeights::default();
        assert!(matches!(w.choose(&a, 0.2), Choice::Keep), "before any handover, any scene");
        w.store(1, a.clone(), wa, 4);
        w.store(2, b.clone(), wb, 4);
        assert!(matches!(w.choose(&b, 0.2), Choice::Keep));
        match w.choose(&a, 0.2) {
            Choice::Scene(m) => assert_eq!(tag(m), ta),
            _ => panic!("scene 1's weights were not chosen"),
        }
        assert!(matches!(w.choose(&c, 0.2), Choice::Initial), "an unknown scene");
        // The initial weights are for any scene, until the next handover.
        assert!(matches!(w.choose(&b, 0.2), Choice::Keep));
        // A memory of one keeps the scene handed over last.
        w.store(3, c.clone(), model(3), 1);
        assert!(matches!(w.choose(&a, 0.2), Choice::Initial));
        w.forget_all();
        assert!(matches!(w.choose(&c, 0.2), Choice::Keep));
    }
}
