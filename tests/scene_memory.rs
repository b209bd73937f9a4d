//! Scene memory (src/scene_memory.rs) on the dev Middlebury scenes: the views of one scene are one
//! scene and different scenes are not, at the default threshold; and the online learner keeps a
//! set of weights per scene: a new scene starts from the initial weights, a revisited one gets
//! back what it learnt, and the replay buffer holds the scene in view only.

mod common;

use std::path::Path;

use sssmnet::image_io::{load_rgb, RgbImage};
use sssmnet::online::{OnlineConfig, OnlineLearner, StepOutcome};
use sssmnet::replay_buffer::Admission;
use sssmnet::scene_memory::{SceneDescriptor, DEFAULT_THRESHOLD};
use sssmnet::{checkpoint, scene_checkpoint};
use tch::{Device, Tensor};

use common::weights;

const SCENES: [&str; 13] = [
    "Art",
    "Books",
    "Bowling1",
    "Bowling2",
    "Flowerpots",
    "Lampshade1",
    "Lampshade2",
    "Midd1",
    "Midd2",
    "Monopoly",
    "Plastic",
    "Wood1",
    "Wood2",
];

/// Two arrangements of the same objects in the same room: one scene to the memory.
const SAME_ROOM: (&str, &str) = ("Midd1", "Midd2");

fn view(scene: &str, i: usize, scale: f64) -> RgbImage {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let img = load_rgb(&root.join(format!("../shared/data/middlebury/{scene}/view{i}.png"))).unwrap();
    let (w, h) = ((img.width as f64 * scale).round() as usize, (img.height as f64 * scale).round() as usize);
    img.resize_area(w, h).unwrap()
}

#[test]
fn the_views_of_a_scene_are_one_scene_and_other_scenes_are_not() {
    tch::set_num_threads(1);
    // The stream benchmark's size: two thirds of the data's.
    let descriptors: Vec<Vec<SceneDescriptor>> =
        SCENES.iter().map(|s| (0..7).map(|i| SceneDescriptor::of_rgb(&view(s, i, 2.0 / 3.0))).collect()).collect();
    let mut within = (0.0, "");
    for (s, views) in SCENES.iter().zip(&descriptors) {
        for a in views {
            for b in views {
                if a.distance(b) > within.0 {
                    within = (a.distance(b), s);
                }
            }
        }
    }
    let mut between = (1.0, "", "");
    let mut same_room = 1.0;
    for (i, (s, vs)) in SCENES.iter().zip(&descriptors).enumerate() {
        for (t, vt) in SCENES.iter().zip(&descriptors).skip(i + 1) {
            let d = vs.iter().flat_map(|a| vt.iter().map(|b| a.distance(b))).fold(1.0, f64::min);
            if (*s, *t) == SAME_ROOM {
                same_room = d;
            } else if d < between.0 {
                between = (d, s, t);
            }
        }
    }
    eprintln!(
        "views of one scene at most {:.3} apart ({}), scenes at least {:.3} ({}, {}), {} and {} {same_room:.3}",
        within.0, within.1, between.0, between.1, between.2, SAME_ROOM.0, SAME_ROOM.1
    );
    assert!(same_room < DEFAULT_THRESHOLD, "{SAME_ROOM:?} are {same_room:.3} apart: no longer one scene");
    assert!(within.0 < DEFAULT_THRESHOLD, "two views of {} are {:.3} apart", within.1, within.0);
    assert!(between.0 > DEFAULT_THRESHOLD, "{} and {} are {:.3} apart", between.1, between.2, between.0);
}

fn same(a: &[Tensor], b: &[Tensor]) -> bool {
    a.iter().zip(b).all(|(x, y)| x.equal(y))
}

/// The shipped `fast` weights, and a learner's settings for scenes at a quarter of their half
/// size: a memory of 4 scenes, a swap after every step, `validation_frames` held back.
fn shipped_and_config(validation_frames: usize) -> (sssmnet::Model, OnlineConfig) {
    tch::set_num_threads(1);
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let shipped = checkpoint::load(&root.join("weights/fast.safetensors"), Device::Cpu).unwrap();
    let config = OnlineConfig {
        learning_rate: 1e-3,
        novelty_gate: false,
        steps_per_swap: 1,
        validation_frames,
        max_crop: (64, 96),
        scene_memory: 4,
        ..OnlineConfig::default()
    };
    (shipped, config)
}

/// The views `i` and `j` of a scene at a quarter of its half size.
fn pair(scene: &str, i: usize, j: usize) -> (Tensor, Tensor) {
    (view(scene, i, 0.25).to_tensor(), view(scene, j, 0.25).to_tensor())
}

#[test]
fn a_revisited_scene_gets_its_weights_back_and_a_new_one_starts_afresh() {
    let (shipped, config) = shipped_and_config(0);
    let initial = weights(&shipped);
    let mut learner = OnlineLearner::new(&shipped, config.clone()).unwrap();
    let (art, books) = (pair("Art", 1, 5), pair("Books", 1, 5));
    let train = |learner: &mut OnlineLearner| {
        for _ in 0..3 {
            assert!(matches!(learner.step().unwrap(), StepOutcome::Trained { .. }));
        }
    };

    learner.observe(&art.0, &art.1, 0).unwrap();
    assert!(!learner.take_scene_change(), "the first scene is not a change");
    train(&mut learner);
    let art_weights = weights(learner.model());
    assert!(!same(&art_weights, &initial), "the steps did not change the weights");

    learner.observe(&books.0, &books.1, 1).unwrap();
    assert!(learner.take_scene_change());
    assert!(same(&weights(learner.model()), &initial), "a new scene does not start from the initial weights");
    assert!(same(&weights(learner.published()), &initial));
    assert_eq!(learner.buffer.len(), 1, "the buffer holds Art's frame besides Books'");
    train(&mut learner);

    learner.observe(&art.0, &art.1, 2).unwrap();
    assert!(learner.take_scene_change());
    assert!(same(&weights(learner.model()), &art_weights), "Art's weights did not come back");
    assert!(same(&weights(learner.published()), &art_weights), "steps_per_swap 1: Art's last step was published");
    let c = learner.counters;
    assert_eq!((c.scene, c.scenes_remembered, c.scenes.switches, c.scenes.recalls), (1, 2, 2, 1));

    // A memory of one scene: Books is forgotten, and comes back as a new scene.
    learner.reconfigure(OnlineConfig { scene_memory: 1, ..config }).unwrap();
    learner.observe(&books.0, &books.1, 3).unwrap();
    assert!(learner.take_scene_change());
    assert!(same(&weights(learner.model()), &initial), "a forgotten scene does not start afresh");
    assert_eq!((learner.counters.scene, learner.counters.scenes_remembered), (3, 1));
}

/// The share of the way from `before` to `trained` that `after` moved, over all variables (least
/// squares): what one step of the weight average published.
fn moved(before: &[Tensor], trained: &[Tensor], after: &[Tensor]) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for ((b, t), a) in before.iter().zip(trained).zip(after) {
        let (step, pull) = (a - b, t - b);
        num += (&step * &pull).sum(tch::Kind::Double).double_value(&[]);
        den += (&pull * &pull).sum(tch::Kind::Double).double_value(&[]);
    }
    num / den
}

/// With `weight_average_revisit_max` above the scene's ceiling, a scene back in view moves its
/// published weights by less of each step than on its first visit, and a new scene by as much.
#[test]
fn a_revisit_moves_its_published_weights_by_its_own_ceiling() {
    let (shipped, config) = shipped_and_config(0);
    let config =
        OnlineConfig { weight_average: 0.5, weight_average_max: 0.5, weight_average_revisit_max: 0.75, ..config };
    let mut learner = OnlineLearner::new(&shipped, config.clone()).unwrap();
    let (art, books) = (pair("Art", 1, 5), pair("Books", 1, 5));
    let step = |learner: &mut OnlineLearner| {
        let before = weights(learner.published());
        assert!(matches!(learner.step().unwrap(), StepOutcome::Trained { swap_due: true, .. }));
        moved(&before, &weights(learner.model()), &weights(learner.published()))
    };

    learner.observe(&art.0, &art.1, 0).unwrap();
    for _ in 0..3 {
        let m = step(&mut learner);
        assert!((m - 0.5).abs() < 1e-4, "a first visit's step moved the published weights by {m}");
    }
    learner.observe(&books.0, &books.1, 1).unwrap();
    let m = step(&mut learner);
    assert!((m - 0.5).abs() < 1e-4, "a new scene's step moved them by {m}");

    learner.observe(&art.0, &art.1, 2).unwrap();
    assert!(learner.take_scene_change());
    for _ in 0..2 {
        // Art's fourth and fifth steps: the running mean's 4/5 and 5/6, under the ceiling 0.75.
        let m = step(&mut learner);
        assert!((m - 0.25).abs() < 1e-4, "a revisit's step moved them by {m}, not 1 - 0.75");
    }
    // A change of the revisits' ceiling applies to the revisit in view (its sixth step, 6/7).
    learner.reconfigure(OnlineConfig { weight_average_revisit_max: 0.6, ..config }).unwrap();
    let m = step(&mut learner);
    assert!((m - 0.4).abs() < 1e-4, "after the change a revisit's step moved them by {m}, not 1 - 0.6");
}

#[test]
fn a_revisited_scene_is_validated_on_its_own_held_back_frames_from_its_first_step() {
    let (shipped, config) = shipped_and_config(2);
    let mut learner = OnlineLearner::new(&shipped, config).unwrap();
    let (art, art_other, books) = (pair("Art", 1, 5), pair("Art", 2, 6), pair("Books", 1, 5));

    learner.observe(&art.0, &art.1, 0).unwrap();
    learner.step().unwrap();
    assert!(learner.counters.last_validation_ratio.is_nan(), "judged before any frame was held back");
    // The second admission of a scene is held back.
    assert_eq!(learner.observe(&art_other.0, &art_other.1, 1).unwrap(), Admission::HeldOut);
    assert_eq!(learner.validation_frames(), 1);

    learner.observe(&books.0, &books.1, 2).unwrap();
    assert!(learner.take_scene_change());
    assert_eq!(learner.validation_frames(), 0, "a new scene is validated on Art's frame");

    learner.observe(&art.0, &art.1, 3).unwrap();
    assert!(learner.take_scene_change());
    assert_eq!(learner.validation_frames(), 1, "Art's held-back frame did not come back with it");
    learner.counters.last_validation_ratio = f64::NAN;
    learner.step().unwrap();
    assert!(learner.counters.last_validation_ratio.is_finite(), "the revisit's first swap was not judged");
}

/// A learner restored from a checkpoint of another's scene memory (`scene_checkpoint`) brings
/// each scene back with the weights it had published, and starts a new scene from its own
/// initial weights.
#[test]
fn a_restored_learner_recalls_the_scenes_of_the_checkpoint_and_starts_new_ones_afresh() {
    let (shipped, config) = shipped_and_config(0);
    let mut learner = OnlineLearner::new(&shipped, config.clone()).unwrap();
    let (art, books, wood) = (pair("Art", 1, 5), pair("Books", 1, 5), pair("Wood2", 1, 5));
    for (k, (l, r)) in [&art, &books].into_iter().enumerate() {
        learner.observe(l, r, k as i64).unwrap();
        for _ in 0..2 {
            assert!(matches!(learner.step().unwrap(), StepOutcome::Trained { .. }));
        }
    }
    let published: Vec<Vec<Tensor>> = learner.remembered_scenes().iter().map(|s| weights(s.weights)).collect();
    assert_eq!(published.len(), 2);
    assert!(!same(&published[0], &weights(&shipped)), "Art learnt nothing");
    let dir = std::env::temp_dir().join(format!("sssmnet_restore_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("scenes.safetensors");
    scene_checkpoint::save(&learner.remembered_scenes(), learner.published(), &path).unwrap();

    let mut restored = OnlineLearner::new(&shipped, config).unwrap();
    let scenes = scene_checkpoint::load(&path, &shipped).unwrap().expect("no scenes in the checkpoint");
    restored.restore_scenes(&scenes).unwrap();
    assert_eq!(restored.counters.scenes_remembered, 2);
    for ((l, r), (k, name)) in [&art, &books].into_iter().zip([(0, "Art"), (1, "Books")]) {
        restored.observe(l, r, 10 + k as i64).unwrap();
        assert!(restored.take_scene_change(), "{name} was not brought into view");
        assert!(same(&weights(restored.published()), &published[k]), "{name}'s published weights did not come back");
        assert!(same(&weights(restored.model()), &published[k]), "{name} trains on from other weights");
    }
    restored.observe(&wood.0, &wood.1, 20).unwrap();
    assert!(same(&weights(restored.published()), &weights(&shipped)), "a new scene does not start afresh");
    assert_eq!(restored.counters.scenes_remembered, 3);
    let _ = std::fs::remove_dir_all(&dir);
}

/// With `scene_replay_bytes`, a scene left keeps its replay frames and a revisit trains on them
/// from its first step; beyond the budget the scene parking the most frames loses its oldest
/// first, and with none a revisit starts from its new frame alone.
#[test]
fn a_revisited_scene_trains_on_the_frames_it_showed_before_within_the_budget() {
    let (shipped, config) = shipped_and_config(0);
    let config = OnlineConfig { scene_replay_bytes: 1 << 30, ..config };
    let mut learner = OnlineLearner::new(&shipped, config.clone()).unwrap();
    let (art, art_other, books, bowling) =
        (pair("Art", 1, 5), pair("Art", 2, 6), pair("Books", 1, 5), pair("Bowling1", 1, 5));

    learner.observe(&art.0, &art.1, 0).unwrap();
    learner.observe(&art_other.0, &art_other.1, 1).unwrap();
    assert_eq!(learner.buffer.len(), 2);
    let art_bytes = learner.buffer.bytes();
    learner.step().unwrap();

    learner.observe(&books.0, &books.1, 2).unwrap();
    assert!(learner.take_scene_change());
    assert_eq!(learner.buffer.len(), 1, "Books' buffer holds Art's frames");
    assert_eq!(learner.parked_replay(), (2, art_bytes), "Art's frames were not kept");
    let books_bytes = learner.buffer.bytes();

    learner.observe(&art.0, &art.1, 3).unwrap();
    assert!(learner.take_scene_change());
    assert_eq!(learner.buffer.len(), 3, "Art's two frames did not come back beside its new one");
    assert_eq!(learner.parked_replay(), (1, books_bytes));
    assert!(matches!(learner.step().unwrap(), StepOutcome::Trained { .. }));

    // A budget of Art's three frames and Books' one, less a byte: leaving Art for Bowling1, Art
    // (three frames parked) loses its oldest, and Books (one) keeps its frame.
    let art3_bytes = learner.buffer.bytes();
    let budget = art3_bytes + books_bytes - 1;
    learner.reconfigure(OnlineConfig { scene_replay_bytes: budget, ..config.clone() }).unwrap();
    assert_eq!(learner.parked_replay(), (1, books_bytes), "the budget holds Books' frame until Art is parked");
    learner.observe(&bowling.0, &bowling.1, 4).unwrap();
    assert!(learner.take_scene_change());
    let (frames, bytes) = learner.parked_replay();
    assert_eq!(frames, 3, "not one frame alone was forgotten");
    assert!(bytes <= budget);
    assert_eq!(learner.counters.scene_replay_forgotten, 1);
    learner.observe(&books.0, &books.1, 5).unwrap();
    assert_eq!(learner.buffer.len(), 2, "Books lost its one frame to Art's three");
    // Art kept its newer two (stamps 1 and 3) beside the new one.
    learner.observe(&art.0, &art.1, 6).unwrap();
    let stamps: Vec<i64> = std::iter::from_fn(|| learner.buffer.take_newest().map(|f| f.stamp_ns)).collect();
    assert_eq!(stamps, [6, 3, 1], "Art did not lose its oldest frame");

    // Without the budget the parked frames go at once, and a revisit starts from its new frame.
    learner.reconfigure(OnlineConfig { scene_replay_bytes: 0, ..config }).unwrap();
    assert_eq!(learner.parked_replay(), (0, 0));
    learner.observe(&books.0, &books.1, 7).unwrap();
    assert!(learner.take_scene_change());
    assert_eq!(learner.buffer.len(), 1, "Books' frames outlived a budget of 0");
}

/// With the node's novelty gate and held-back frames, a revisit's new frames go through the gate
/// against the statistics of the frames it parked, as frames of a scene in view do, and its
/// held-back frames stay out of the parked ones.
#[test]
fn a_revisit_with_parked_frames_gates_its_new_frames_as_the_scene_in_view_did() {
    let (shipped, config) = shipped_and_config(2);
    let config = OnlineConfig { novelty_gate: true, scene_replay_bytes: 1 << 30, ..config };
    let mut learner = OnlineLearner::new(&shipped, config).unwrap();
    let art_pairs = [(1, 5), (2, 6), (0, 4), (1, 3)].map(|(i, j)| pair("Art", i, j));
    let books = pair("Books", 1, 5);
    let mut stamp = 0;
    let mut offer = |learner: &mut OnlineLearner, p: &(Tensor, Tensor)| {
        stamp += 1;
        learner.observe(&p.0, &p.1, stamp).unwrap()
    };
    let admissions: Vec<Admission> = art_pairs.iter().map(|p| offer(&mut learner, p)).collect();
    assert_eq!(admissions[1], Admission::HeldOut, "the second admission is held back");
    let (kept, held) = (learner.buffer.len(), learner.validation_frames());
    assert!(kept >= 2 && held == 1, "{admissions:?}");
    offer(&mut learner, &books);
    assert_eq!(learner.parked_replay().0, kept, "the held-back frame was parked with the training frames");
    let (left, right) = &art_pairs[0];
    learner.recognise_scene(&SceneDescriptor::of(left).unwrap()).unwrap();
    assert!(learner.take_scene_change());
    assert_eq!((learner.buffer.len(), learner.validation_frames()), (kept, held));
    assert!(learner.buffer.gate_applies(), "the revisit's first new frame skips the gate");
    let admission = learner.admit(left, right, 99).unwrap();
    assert!(matches!(admission, Admission::Admitted | Admission::Rejected), "{admission:?}");
    assert_eq!(learner.buffer.len(), kept + usize::from(admission == Admission::Admitted));
}
