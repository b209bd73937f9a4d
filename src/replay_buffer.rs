//! The replay buffer of recent frames the online learner trains from: bounded in frames and in
//! bytes, with novelty-gated admission after cou_stereo (a frame is kept when its loss is unusual
//! for the current model: (loss - mean)^2 > var of a running estimate), so that a static scene
//! does not flood the buffer with copies while a new one gets in at once.

use std::collections::VecDeque;

use tch::Tensor;

use crate::proxy::ProxyLabels;
use crate::trainer::Rng;

/// One stored stereo pair, [1, 3, H, W] float tensors on the CPU, with the matcher's labels when
/// the loss has a proxy term (computed once, at admission).
#[derive(Debug)]
pub struct ReplayFrame {
    pub left: Tensor,
    pub right: Tensor,
    pub stamp_ns: i64,
    pub proxy: Option<ProxyLabels>,
    /// The anchor term's labels (`crate::anchor`), when it has a weight.
    pub anchor: Option<ProxyLabels>,
}

impl ReplayFrame {
    pub fn bytes(&self) -> usize {
        let labels =
            [&self.proxy, &self.anchor].iter().map(|l| l.as_ref().map_or(0, ProxyLabels::bytes)).sum::<usize>();
        (self.left.numel() + self.right.numel()) * 4 + labels
    }

    pub fn size(&self) -> (i64, i64) {
        let s = self.left.size();
        (s[2], s[3])
    }
}

/// Running mean and variance of the photometric loss (exponential moving average).
#[derive(Debug, Clone, Copy)]
pub struct RunningStats {
    pub mean: f64,
    pub var: f64,
    pub rate: f64,
    pub count: u64,
}

impl RunningStats {
    pub fn new(rate: f64) -> Self {
        Self { mean: 0.0, var: 0.0, rate, count: 0 }
    }

    pub fn update(&mut self, x: f64) {
        if self.count == 0 {
            self.mean = x;
            self.var = 0.0;
        } else {
            let d = x - self.mean;
            self.mean += self.rate * d;
            self.var = (1.0 - self.rate) * (self.var + self.rate * d * d);
        }
        self.count += 1;
    }
}

/// Admission decision of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    Admitted,
    /// Not novel enough for the current model.
    Rejected,
    /// Larger than the whole byte budget.
    TooLarge,
    /// Holds NaN or infinite pixels: every step drawing it would have a non-finite loss.
    NonFinite,
    /// Smaller than the loss's windows (SSIM, second derivatives) can evaluate.
    TooSmall,
    /// Admitted, then held back from training to validate weights ([`crate::validation`]).
    HeldOut,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BufferCounters {
    pub admitted: u64,
    pub rejected: u64,
    pub evicted: u64,
    pub too_large: u64,
    pub non_finite: u64,
    pub too_small: u64,
}

/// What a replay buffer holds: its frames, their bytes and the gate's statistics on them. A scene
/// left takes them aside while another scene is in view ([`ReplayBuffer::park`]), so that a
/// revisit trains on what the scene showed before instead of on its first few new frames alone.
#[derive(Debug)]
pub struct ReplayFrames {
    frames: VecDeque<ReplayFrame>,
    bytes: usize,
    stats: RunningStats,
}

impl ReplayFrames {
    fn new() -> Self {
        Self { frames: VecDeque::new(), bytes: 0, stats: RunningStats::new(GATE_RATE) }
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    pub fn bytes(&self) -> usize {
        self.bytes
    }

    /// Forgets the oldest frame; its bytes, or None when there is none.
    pub fn drop_oldest(&mut self) -> Option<usize> {
        let f = self.frames.pop_front()?;
        self.bytes -= f.bytes();
        Some(f.bytes())
    }

    fn push(&mut self, frame: ReplayFrame) {
        self.bytes += frame.bytes();
        self.frames.push_back(frame);
    }

    fn pop_newest(&mut self) -> Option<ReplayFrame> {
        let f = self.frames.pop_back()?;
        self.bytes -= f.bytes();
        Some(f)
    }
}

/// Rate of the novelty gate's running statistics of the loss.
const GATE_RATE: f64 = 0.1;

#[derive(Debug)]
pub struct ReplayBuffer {
    capacity_frames: usize,
    capacity_bytes: usize,
    /// Admit everything while the buffer holds fewer frames than this.
    min_fill: usize,
    novelty_gate: bool,
    contents: ReplayFrames,
    pub counters: BufferCounters,
}

impl ReplayBuffer {
    pub fn new(capacity_frames: usize, capacity_bytes: usize, novelty_gate: bool) -> Self {
        Self {
            capacity_frames: capacity_frames.max(1),
            capacity_bytes,
            min_fill: 2,
            novelty_gate,
            contents: ReplayFrames::new(),
            counters: BufferCounters::default(),
        }
    }

    pub fn len(&self) -> usize {
        self.contents.len()
    }

    pub fn is_empty(&self) -> bool {
        self.contents.is_empty()
    }

    pub fn bytes(&self) -> usize {
        self.contents.bytes()
    }

    pub fn capacity_frames(&self) -> usize {
        self.capacity_frames
    }

    /// Changes the bounds at run time, evicting the oldest frames as needed.
    pub fn set_capacity(&mut self, frames: usize, bytes: usize) {
        self.capacity_frames = frames.max(1);
        self.capacity_bytes = bytes;
        self.evict();
    }

    pub fn set_novelty_gate(&mut self, on: bool) {
        self.novelty_gate = on;
    }

    /// Offers a frame with the current model's loss on it (None: admit unconditionally). `label`
    /// runs only for a frame that is admitted, and its labels count against the byte budget.
    pub fn offer(
        &mut self,
        mut frame: ReplayFrame,
        loss: Option<f64>,
        label: impl FnOnce(&mut ReplayFrame),
    ) -> Admission {
        let finite = |t: &Tensor| t.isfinite().all().int64_value(&[]) == 1;
        if !finite(&frame.left) || !finite(&frame.right) {
            self.counters.non_finite += 1;
            return Admission::NonFinite;
        }
        if frame.bytes() > self.capacity_bytes {
            self.counters.too_large += 1;
            return Admission::TooLarge;
        }
        let novel = match loss {
            Some(l) if self.gate_applies() && self.contents.stats.count > 0 => {
                let d = l - self.contents.stats.mean;
                d * d > self.contents.stats.var
            }
            _ => true,
        };
        if let Some(l) = loss.filter(|l| l.is_finite()) {
            self.contents.stats.update(l);
        }
        if !novel {
            self.counters.rejected += 1;
            return Admission::Rejected;
        }
        label(&mut frame);
        if frame.bytes() > self.capacity_bytes {
            self.counters.too_large += 1;
            return Admission::TooLarge;
        }
        self.contents.push(frame);
        self.counters.admitted += 1;
        self.evict();
        Admission::Admitted
    }

    fn evict(&mut self) {
        while self.contents.len() > self.capacity_frames || self.contents.bytes() > self.capacity_bytes {
            if self.contents.drop_oldest().is_none() {
                break;
            }
            self.counters.evicted += 1;
        }
    }

    /// Whether the novelty gate judges the next frame offered (a loss given with it is used); below
    /// its minimum fill every frame is admitted, so the caller need not compute the loss.
    pub fn gate_applies(&self) -> bool {
        self.novelty_gate && !self.filling()
    }

    /// Fewer frames than the gate's minimum fill (after a change to a new scene, or to one that
    /// parked fewer frames): each frame offered is admitted, and cheaply (no gate loss to compute).
    pub fn filling(&self) -> bool {
        self.contents.len() < self.min_fill
    }

    /// Takes the frames and the gate's statistics out, leaving the buffer empty (the counters
    /// stay: they count the buffer's whole life).
    pub fn park(&mut self) -> ReplayFrames {
        std::mem::replace(&mut self.contents, ReplayFrames::new())
    }

    /// Puts parked frames and their statistics in place of the buffer's, within its bounds (the
    /// oldest evicted as [`ReplayBuffer::offer`] would). Parked frames all forgotten (a budget)
    /// leave the buffer empty, statistics included: those were of the frames forgotten.
    pub fn unpark(&mut self, parked: ReplayFrames) {
        self.contents = if parked.is_empty() { ReplayFrames::new() } else { parked };
        self.evict();
    }

    /// Forgets every frame and the loss statistics of the gate (they were another model's).
    pub fn clear(&mut self) {
        self.contents = ReplayFrames::new();
    }

    /// A uniformly drawn frame.
    pub fn sample(&self, rng: &mut Rng) -> Option<&ReplayFrame> {
        if self.contents.is_empty() {
            None
        } else {
            self.contents.frames.get(rng.below(self.contents.len()))
        }
    }

    /// The most recent frame.
    pub fn newest(&self) -> Option<&ReplayFrame> {
        self.contents.frames.back()
    }

    /// Removes the most recent frame (to hold it back from training).
    pub fn take_newest(&mut self) -> Option<ReplayFrame> {
        self.contents.pop_newest()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn frame(h: i64, w: i64, stamp: i64) -> ReplayFrame {
        let t = Tensor::zeros([1, 3, h, w], (Kind::Float, Device::Cpu));
        ReplayFrame { left: t.shallow_clone(), right: t, stamp_ns: stamp, proxy: None, anchor: None }
    }

    #[test]
    fn bounded_in_frames_and_bytes() {
        let one = frame(10, 10, 0).bytes();
        let mut b = ReplayBuffer::new(3, 10 * one, false);
        for i in 0..10 {
            assert_eq!(b.offer(frame(10, 10, i), None, |_| {}), Admission::Admitted);
        }
        assert_eq!(b.len(), 3);
        assert_eq!(b.newest().unwrap().stamp_ns, 9);
        b.set_capacity(10, 2 * one);
        assert_eq!(b.len(), 2);
        assert!(b.bytes() <= 2 * one);
        assert_eq!(b.offer(frame(100, 100, 11), None, |_| {}), Admission::TooLarge);
    }

    #[test]
    fn non_finite_frames_are_refused() {
        let mut b = ReplayBuffer::new(10, usize::MAX, false);
        let f = frame(4, 4, 0);
        let _ = f.left.get(0).get(0).get(0).get(0).fill_(f64::NAN);
        assert_eq!(b.offer(f, None, |_| {}), Admission::NonFinite);
        assert!(b.is_empty());
        assert_eq!(b.counters.non_finite, 1);
    }

    #[test]
    fn the_buffer_fills_to_the_gates_minimum_and_the_gate_applies_from_there_when_on() {
        let mut b = ReplayBuffer::new(8, 1 << 20, true);
        let mut off = ReplayBuffer::new(8, 1 << 20, false);
        for i in 0..3 {
            assert_eq!(b.gate_applies(), i >= 2, "after {i} frames");
            assert_eq!(off.filling(), i < 2, "after {i} frames, gate off");
            b.offer(frame(4, 4, i), None, |_| {});
            off.offer(frame(4, 4, i), None, |_| {});
        }
        assert!(!off.gate_applies());
        b.clear();
        assert!(!b.gate_applies(), "an emptied buffer admits its first frames ungated");
        assert!(b.filling());
    }

    #[test]
    fn a_parked_buffer_comes_back_whole_within_the_bounds_in_force_then() {
        let mut b = ReplayBuffer::new(8, 1 << 20, true);
        // Two frames while filling (their losses enter the gate's statistics), one without a loss.
        for i in 0..3 {
            b.offer(frame(4, 4, i), (i < 2).then_some(0.2 + 0.1 * i as f64), |_| {});
        }
        let (bytes, admitted, stats) = (b.bytes(), b.counters.admitted, b.contents.stats);
        assert_eq!((b.len(), stats.count), (3, 2));
        let mut parked = b.park();
        assert!(b.is_empty() && b.filling() && b.bytes() == 0, "parking leaves the buffer empty");
        assert_eq!(b.contents.stats.count, 0, "parking leaves the gate's statistics behind");
        assert_eq!((parked.len(), parked.bytes()), (3, bytes));
        b.offer(frame(4, 4, 10), None, |_| {});
        b.unpark(parked);
        assert_eq!(
            (b.len(), b.bytes(), b.counters.admitted),
            (3, bytes, admitted + 1),
            "the parked frames replace the buffer's"
        );
        assert!(b.gate_applies(), "the parked frames fill the buffer past the gate's minimum");
        assert_eq!(
            (b.contents.stats.count, b.contents.stats.mean),
            (stats.count, stats.mean),
            "the gate's statistics did not come back"
        );
        assert_eq!(b.newest().map(|f| f.stamp_ns), Some(2));
        // Bounds lowered meanwhile: the oldest parked frames are evicted.
        parked = b.park();
        assert_eq!(parked.drop_oldest(), Some(bytes / 3));
        b.set_capacity(1, 1 << 20);
        b.unpark(parked);
        assert_eq!((b.len(), b.newest().map(|f| f.stamp_ns)), (1, Some(2)));
        let mut empty = b.park();
        empty.drop_oldest();
        assert_eq!((empty.drop_oldest(), empty.is_empty()), (None, true));
        // A park whose frames were all forgotten brings no statistics back either.
        b.offer(frame(4, 4, 20), Some(0.5), |_| {});
        b.unpark(empty);
        assert!(b.is_empty() && b.contents.stats.count == 0);
    }

    #[test]
    fn novelty_gate_rejects_repeats_and_admits_a_new_scene() {
        let mut b = ReplayBuffer::new(1000, usize::MAX, true);
        let mut rng = Rng::new(5);
        for i in 0..200 {
            // A static scene: the loss only jitters (uniform noise, std ~0.0058).
            let jitter = (rng.below(1000) as f64 / 1000.0 - 0.5) * 0.02;
            b.offer(frame(4, 4, i), Some(0.2 + jitter), |_| {});
        }
        // (loss - mean)^2 > var admits about 40 % of uniform noise after warm-up.
        assert!(
            b.counters.rejected > b.counters.admitted,
            "repeats of one scene must mostly be rejected: {:?}",
            b.counters
        );
        assert_eq!(b.offer(frame(4, 4, 99), Some(0.6), |_| {}), Admission::Admitted);
    }
}
