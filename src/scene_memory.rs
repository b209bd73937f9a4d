//! Scene memory: the online learner keeps one adapted set of weights per scene it has seen, and
//! picks the one of the scene in view. One set of weights adapted across scenes carries what one
//! scene taught into the next: on the stream benchmark, adaptation at the rate that gains within
//! a scene left each following scene worse than no adaptation at all (BENCHMARKS.md, "Live
//! adaptation", row T). With a set per scene, a new scene starts from the initial weights and a
//! scene seen before from what it taught, so a revisit does not start over.
//!
//! A scene is recognised by its appearance: the per-channel intensity histograms of the left view
//! ([`SceneDescriptor`]), compared by their Hellinger distance. The histograms ignore where things
//! are in the image, so the camera moving within a scene changes them little; lighting and
//! content changing with the place change them much. The memory is generic over what it stores
//! per scene, so that matching and eviction are tested without a network.

use tch::{Kind, Tensor};

use crate::error::{Error, Result};
use crate::image_io::RgbImage;

/// Intensity bins per colour channel.
pub const BINS: usize = 8;

/// Scenes farther apart than this (Hellinger distance of their descriptors) are different. On the
/// dev Middlebury scenes at the stream benchmark's size, the views 0-6 of one scene are at most
/// 0.16 apart and different scenes at least 0.20, but for Midd1 and Midd2 (0.07), two
/// arrangements of the same objects in the same light (`tests/scene_memory.rs` prints and checks
/// it).
pub const DEFAULT_THRESHOLD: f64 = 0.18;

/// Every STRIDE-th pixel of every STRIDE-th row is counted: the histograms hardly change, and
/// inference computes one per frame.
const STRIDE: usize = 2;

/// Rate at which a scene's descriptor follows the frames recognised as that scene, so that a
/// scene that changes slowly (the light of the day, the robot moving along) stays one scene.
const KEY_RATE: f64 = 0.1;

/// The appearance of a frame: per colour channel, the share of pixels in each of [`BINS`]
/// intensity bins, each channel summing to 1/3.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneDescriptor([f64; 3 * BINS]);

impl SceneDescriptor {
    /// The descriptor of a [1, 3, H, W] image in [0, 1]; pixels that are not finite are left out.
    pub fn of(image: &Tensor) -> Result<Self> {
        let size = image.size();
        if size.len() != 4 || size[0] != 1 || size[1] != 3 {
            return Err(Error::Input(format!("scene descriptor of a [1, 3, H, W] image, got {size:?}")));
        }
        let step = STRIDE as i64;
        let sampled = image.slice(2, 0, None, step).slice(3, 0, None, step);
        let planes =
            Vec::<f32>::try_from(sampled.to_device(tch::Device::Cpu).to_kind(Kind::Float).contiguous().view(-1))?;
        let plane = (sampled.size()[2] * sampled.size()[3]) as usize;
        Ok(Self::histograms(planes.iter().enumerate().map(|(i, v)| (i / plane.max(1), *v))))
    }

    /// The descriptor of an interleaved RGB image (the node's frames, before any tensor).
    pub fn of_rgb(image: &RgbImage) -> Self {
        let w = image.width;
        let pixels = (0..image.height).step_by(STRIDE).flat_map(|y| (0..w).step_by(STRIDE).map(move |x| y * w + x));
        Self::histograms(pixels.flat_map(|p| (0..3).map(move |c| (c, image.data[3 * p + c]))))
    }

    /// From (channel, value) samples; values that are not finite are left out.
    fn histograms(samples: impl Iterator<Item = (usize, f32)>) -> Self {
        let mut h = [0f64; 3 * BINS];
        let mut n = [0usize; 3];
        for (c, v) in samples.filter(|(_, v)| v.is_finite()) {
            h[c * BINS + ((v.clamp(0.0, 1.0) * BINS as f32) as usize).min(BINS - 1)] += 1.0;
            n[c] += 1;
        }
        for (c, bins) in h.chunks_mut(BINS).enumerate() {
            // A channel without a finite pixel reads as uniform: it says nothing of the scene.
            let uniform = 1.0 / (3 * BINS) as f64;
            bins.iter_mut().for_each(|b| *b = if n[c] > 0 { *b / (3 * n[c]) as f64 } else { uniform });
        }
        Self(h)
    }

    /// The bins' shares, channel after channel ([`BINS`] each): what a checkpoint stores.
    pub fn shares(&self) -> &[f64] {
        &self.0
    }

    /// A descriptor from [`SceneDescriptor::shares`]: 3 x [`BINS`] finite, non-negative shares,
    /// each channel's summing to 1/3.
    pub fn from_shares(shares: &[f64]) -> Result<Self> {
        let bins: [f64; 3 * BINS] = shares
            .try_into()
            .map_err(|_| Error::Input(format!("a scene descriptor has {} shares, not {}", shares.len(), 3 * BINS)))?;
        if bins.iter().any(|b| !b.is_finite() || *b < 0.0) {
            return Err(Error::Input("a scene descriptor's shares must be finite and non-negative".into()));
        }
        if let Some(c) = bins.chunks(BINS).position(|ch| (ch.iter().sum::<f64>() - 1.0 / 3.0).abs() > 1e-6) {
            return Err(Error::Input(format!("channel {c} of a scene descriptor does not sum to 1/3")));
        }
        Ok(Self(bins))
    }

    /// Hellinger distance, in [0, 1]: 0 for equal histograms, 1 for disjoint ones.
    pub fn distance(&self, other: &Self) -> f64 {
        let s: f64 = self.0.iter().zip(&other.0).map(|(p, q)| (p.sqrt() - q.sqrt()).powi(2)).sum();
        (0.5 * s).sqrt().min(1.0)
    }

    /// Moves towards `other` by `rate` (both stay distributions).
    fn follow(&mut self, other: &Self, rate: f64) {
        self.0.iter_mut().zip(&other.0).for_each(|(p, q)| *p += rate * (q - *p));
    }
}

/// Which of the scenes `keys` a frame of appearance `frame` shows, `active` (an index into `keys`)
/// in view: the active scene while the frame is within `threshold` of it, even if another one is
/// nearer (scenes do not flicker on frames between two), else the nearest other within it. The
/// one rule of the learner's memory and of inference's copy of its weights, so the two agree.
pub fn recognise_among<'a>(
    keys: impl Iterator<Item = &'a SceneDescriptor>,
    active: Option<usize>,
    frame: &SceneDescriptor,
    threshold: f64,
) -> Recognition {
    let distances: Vec<f64> = keys.map(|k| k.distance(frame)).collect();
    if active.and_then(|a| distances.get(a)).is_some_and(|&d| d <= threshold) {
        return Recognition::Same;
    }
    let nearest = (distances.iter().enumerate()).filter(|(i, _)| Some(*i) != active).min_by(|a, b| a.1.total_cmp(b.1));
    match nearest {
        Some((i, &d)) if d <= threshold => Recognition::Seen(i),
        _ => Recognition::New,
    }
}

/// What a frame's descriptor says about the scene in view.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Recognition {
    /// Still the active scene.
    Same,
    /// A remembered scene, by its index.
    Seen(usize),
    /// None of the remembered scenes.
    New,
}

/// The scene in view after [`SceneMemory::enter`], and what it brought back.
pub enum Entered<S> {
    /// A remembered scene: its stored state.
    Recalled(S),
    /// A new scene (the least recently seen one was forgotten if the memory was full): the caller
    /// starts it afresh.
    New,
}

struct Slot<S> {
    key: SceneDescriptor,
    /// The state of a scene not in view; `None` for the active scene, whose state the caller has.
    parked: Option<S>,
    /// [`SceneMemory::clock`] when last in view.
    seen_at: u64,
    /// Scene number, for diagnostics: the n-th new scene.
    id: u64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MemoryCounters {
    /// Changes of the scene in view.
    pub switches: u64,
    /// Of which to a remembered scene.
    pub recalls: u64,
    /// Scenes forgotten to make room.
    pub forgotten: u64,
}

/// Up to `capacity` scenes, the active one's state held by the caller and the others' parked here.
pub struct SceneMemory<S> {
    slots: Vec<Slot<S>>,
    active: Option<usize>,
    capacity: usize,
    threshold: f64,
    clock: u64,
    scenes_created: u64,
    pub counters: MemoryCounters,
}

impl<S> SceneMemory<S> {
    /// Remembers up to `capacity` scenes (at least 1: with 1, a new scene replaces the old one).
    pub fn new(capacity: usize, threshold: f64) -> Self {
        Self {
            slots: Vec::new(),
            active: None,
            capacity: capacity.max(1),
            threshold,
            clock: 0,
            scenes_created: 0,
            counters: MemoryCounters::default(),
        }
    }

    /// Scenes remembered, the active one included.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// The descriptor of the scene in view.
    pub fn active_key(&self) -> Option<&SceneDescriptor> {
        self.active.map(|i| &self.slots[i].key)
    }

    /// The number of the scene in view (1 for the first scene seen), 0 before any frame.
    pub fn active_id(&self) -> u64 {
        self.active.map_or(0, |i| self.slots[i].id)
    }

    /// Changes the bounds; the least recently seen parked scenes beyond `capacity` are forgotten.
    pub fn set_limits(&mut self, capacity: usize, threshold: f64) {
        self.capacity = capacity.max(1);
        self.threshold = threshold;
        while self.slots.len() > self.capacity && self.forget_least_recent() {}
    }

    /// Which scene `frame` shows ([`recognise_among`] the remembered scenes).
    pub fn recognise(&self, frame: &SceneDescriptor) -> Recognition {
        recognise_among(self.slots.iter().map(|s| &s.key), self.active, frame, self.threshold)
    }

    /// Notes a frame of the active scene: its descriptor follows the frame.
    pub fn stay(&mut self, frame: &SceneDescriptor) {
        self.clock += 1;
        if let Some(a) = self.active {
            self.slots[a].key.follow(frame, KEY_RATE);
            self.slots[a].seen_at = self.clock;
        }
    }

    /// Makes the scene of `recognition` the active one, parking `leaving`, the state of the scene
    /// in view until now (None before the first scene).
    pub fn enter(&mut self, recognition: Recognition, frame: &SceneDescriptor, leaving: Option<S>) -> Entered<S> {
        self.clock += 1;
        if let Some(a) = self.active {
            self.slots[a].parked = leaving;
            self.counters.switches += 1;
        }
        match recognition {
            Recognition::Seen(i) if i < self.slots.len() && Some(i) != self.active => {
                self.active = Some(i);
                self.counters.recalls += 1;
                let slot = &mut self.slots[i];
                slot.seen_at = self.clock;
                slot.key.follow(frame, KEY_RATE);
                match slot.parked.take() {
                    Some(s) => Entered::Recalled(s),
                    None => Entered::New,
                }
            }
            _ => {
                self.active = None;
                if self.slots.len() >= self.capacity {
                    self.forget_least_recent();
                }
                self.scenes_created += 1;
                self.slots.push(Slot {
                    key: frame.clone(),
                    parked: None,
                    seen_at: self.clock,
                    id: self.scenes_created,
                });
                self.active = Some(self.slots.len() - 1);
                Entered::New
            }
        }
    }

    /// The remembered scenes, least recently seen first: (number, descriptor, the parked state
    /// (None for the scene in view, whose state the caller has), whether it is in view).
    pub fn scenes(&self) -> Vec<(u64, &SceneDescriptor, Option<&S>, bool)> {
        let mut order: Vec<usize> = (0..self.slots.len()).collect();
        order.sort_by_key(|&i| self.slots[i].seen_at);
        order
            .into_iter()
            .map(|i| (self.slots[i].id, &self.slots[i].key, self.slots[i].parked.as_ref(), Some(i) == self.active))
            .collect()
    }

    /// The parked states, in no particular order.
    pub fn parked(&self) -> impl Iterator<Item = &S> {
        self.slots.iter().filter_map(|s| s.parked.as_ref())
    }

    /// The parked states, least recently seen first (the order in which to trim them when they
    /// outgrow a budget).
    pub fn parked_mut(&mut self) -> Vec<&mut S> {
        let mut parked: Vec<(u64, &mut S)> =
            self.slots.iter_mut().filter_map(|s| Some((s.seen_at, s.parked.as_mut()?))).collect();
        parked.sort_by_key(|(seen_at, _)| *seen_at);
        parked.into_iter().map(|(_, s)| s).collect()
    }

    /// Remembers a scene of an earlier run (a checkpoint), parked, as seen after the ones
    /// remembered so far; its number is kept, and new scenes are numbered after it. A scene of
    /// that number already remembered is replaced; the least recently seen is forgotten when full.
    pub fn restore(&mut self, id: u64, key: SceneDescriptor, state: S) {
        if let Some(i) = self.slots.iter().position(|s| s.id == id) {
            if Some(i) == self.active {
                self.active = None;
            }
            self.slots.remove(i);
            if let Some(a) = self.active.as_mut() {
                if *a > i {
                    *a -= 1;
                }
            }
        }
        if self.slots.len() >= self.capacity {
            self.forget_least_recent();
        }
        self.clock += 1;
        self.scenes_created = self.scenes_created.max(id);
        self.slots.push(Slot { key, parked: Some(state), seen_at: self.clock, id });
    }

    /// Forgets the least recently seen scene that is not in view; false if there is none.
    fn forget_least_recent(&mut self) -> bool {
        let victim = (self.slots.iter().enumerate())
            .filter(|(i, _)| Some(*i) != self.active)
            .min_by_key(|(_, s)| s.seen_at)
            .map(|(i, _)| i);
        let Some(v) = victim else { return false };
        self.slots.remove(v);
        if let Some(a) = self.active.as_mut() {
            if *a > v {
                *a -= 1;
            }
        }
        self.counters.forgotten += 1;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    /// The descriptor of a uniform grey image of intensity `v`.
    fn grey(v: f64) -> SceneDescriptor {
        let t = Tensor::full([1, 3, 8, 8], v, (Kind::Float, Device::Cpu));
        SceneDescriptor::of(&t).unwrap()
    }

    #[test]
    fn descriptors_are_distributions_and_distances_bounded() {
        let a = grey(0.1);
        assert!((a.0.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert_eq!(a.distance(&a), 0.0);
        assert!((a.distance(&grey(0.9)) - 1.0).abs() < 1e-12, "disjoint histograms are 1 apart");
        // NaN and inf pixels are left out; an image with none finite reads as uniform.
        let mut t = Tensor::full([1, 3, 8, 8], 0.1, (Kind::Float, Device::Cpu));
        let _ = t.narrow(3, 0, 4).fill_(f64::NAN);
        assert_eq!(SceneDescriptor::of(&t).unwrap(), a);
        let _ = t.fill_(f64::INFINITY);
        let u = SceneDescriptor::of(&t).unwrap();
        assert!(u.0.iter().all(|p| (p - 1.0 / 24.0).abs() < 1e-12));
        assert!(SceneDescriptor::of(&Tensor::zeros([3, 8, 8], (Kind::Float, Device::Cpu))).is_err());
        // 1x1 images and values outside [0, 1] (clamped into the end bins) are fine.
        let one = Tensor::full([1, 3, 1, 1], 7.0, (Kind::Float, Device::Cpu));
        assert_eq!(SceneDescriptor::of(&one).unwrap(), grey(1.0));
        // The interleaved image gives the planar tensor's descriptor.
        let t = Tensor::rand([1, 3, 5, 7], (Kind::Float, Device::Cpu));
        let rgb = RgbImage::from_tensor(&t).unwrap();
        assert_eq!(SceneDescriptor::of_rgb(&rgb), SceneDescriptor::of(&t).unwrap());
    }

    #[test]
    fn the_parked_states_are_listed_least_recently_seen_first() {
        let mut m: SceneMemory<&'static str> = SceneMemory::new(4, DEFAULT_THRESHOLD);
        let (a, b, c) = (grey(0.05), grey(0.5), grey(0.95));
        m.enter(Recognition::New, &a, None);
        m.enter(Recognition::New, &b, Some("a"));
        m.enter(Recognition::New, &c, Some("b"));
        m.enter(m.recognise(&a), &a, Some("c"));
        assert_eq!(m.parked_mut().into_iter().map(|s| *s).collect::<Vec<_>>(), ["b", "c"], "a is in view");
    }

    #[test]
    fn scenes_are_kept_recalled_and_the_least_recent_forgotten() {
        let mut m: SceneMemory<&'static str> = SceneMemory::new(2, DEFAULT_THRESHOLD);
        let (a, b, c) = (grey(0.05), grey(0.5), grey(0.95));
        assert_eq!(m.recognise(&a), Recognition::New);
        assert!(matches!(m.enter(Recognition::New, &a, None), Entered::New));
        assert_eq!((m.active_id(), m.counters.switches), (1, 0), "the first scene is not a switch");
        assert_eq!(m.recognise(&a), Recognition::Same);
        m.stay(&a);
        assert_eq!(m.recognise(&b), Recognition::New);
        assert!(matches!(m.enter(Recognition::New, &b, Some("state of a")), Entered::New));
        // Back to a: its parked state comes back.
        let r = m.recognise(&a);
        assert_eq!(r, Recognition::Seen(0));
        match m.enter(r, &a, Some("state of b")) {
            Entered::Recalled(s) => assert_eq!(s, "state of a"),
            Entered::New => panic!("scene a was not recalled"),
        }
        assert_eq!(m.active_id(), 1);
        // A third scene in a memory of two forgets b, the least recently seen.
        assert!(matches!(m.enter(m.recognise(&c), &c, Some("state of a, again")), Entered::New));
        assert_eq!((m.len(), m.counters.forgotten, m.active_id()), (2, 1, 3));
        assert_eq!(m.recognise(&b), Recognition::New);
        match m.enter(m.recognise(&a), &a, Some("state of c")) {
            Entered::Recalled(s) => assert_eq!(s, "state of a, again"),
            Entered::New => panic!("scene a was forgotten instead of b"),
        }
        assert_eq!((m.counters.switches, m.counters.recalls), (4, 2));
    }

    #[test]
    fn restored_scenes_keep_their_numbers_and_order_and_are_recalled() {
        let mut m: SceneMemory<&'static str> = SceneMemory::new(2, DEFAULT_THRESHOLD);
        let (a, b, c) = (grey(0.05), grey(0.5), grey(0.95));
        m.restore(4, a.clone(), "a");
        m.restore(7, b.clone(), "b");
        let listed: Vec<_> = m.scenes().into_iter().map(|(id, _, s, in_view)| (id, s.copied(), in_view)).collect();
        assert_eq!(listed, vec![(4, Some("a"), false), (7, Some("b"), false)], "least recently seen first");
        assert_eq!(m.active_id(), 0, "none in view until a frame comes");
        match m.enter(m.recognise(&a), &a, None) {
            Entered::Recalled(s) => assert_eq!(s, "a"),
            Entered::New => panic!("a restored scene was not recalled"),
        }
        assert_eq!(m.active_id(), 4);
        let listed: Vec<_> = m.scenes().into_iter().map(|(id, _, _, in_view)| (id, in_view)).collect();
        assert_eq!(listed, vec![(7, false), (4, true)]);
        // A new scene is numbered after the restored ones, and the memory of two forgets b.
        assert!(matches!(m.enter(m.recognise(&c), &c, Some("a, parked")), Entered::New));
        assert_eq!((m.active_id(), m.len(), m.counters.forgotten), (8, 2, 1));
        // A restored number already remembered replaces that scene.
        m.restore(4, a, "a again");
        assert_eq!(m.len(), 2);
        assert_eq!(m.scenes().into_iter().find(|s| s.0 == 4).and_then(|s| s.2.copied()), Some("a again"));
    }

    #[test]
    fn the_active_scene_holds_while_within_the_threshold() {
        let mut m: SceneMemory<()> = SceneMemory::new(4, 0.6);
        let (a, b) = (grey(0.05), grey(0.5));
        m.enter(Recognition::New, &a, None);
        m.enter(Recognition::New, &b, Some(()));
        // Half of the pixels like a, half like b: 0.54 from both, and b is in view.
        let t = Tensor::full([1, 3, 8, 8], 0.05, (Kind::Float, Device::Cpu));
        let _ = t.narrow(3, 0, 4).fill_(0.5);
        let between = SceneDescriptor::of(&t).unwrap();
        assert!(between.distance(&a) <= 0.6 && between.distance(&b) <= 0.6);
        assert_eq!(m.recognise(&between), Recognition::Same);
        // Shrinking the memory to one forgets the parked scene, never the active one.
        m.set_limits(1, 0.6);
        assert_eq!((m.len(), m.active_id()), (1, 2));
    }
}
