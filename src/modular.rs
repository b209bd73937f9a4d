//! Modular adaptation after MADNet (Tonioni et al., "Real-time self-adaptive deep stereo", CVPR
//! 2019): a step trains one block of the network on the loss of that block's own output, with
//! gradients stopped at the block's inputs, and the block is drawn from a softmax over scores that
//! a reward from the loss trend keeps up to date (their Algorithm 1).
//!
//! Blocks are the network's parts as the variable store names them: `features`, `regularizer`,
//! `stages` (the coarse-to-fine stages, one block) and `refinement`. The output of the first two is
//! the volume's estimate (the pass without stages and refinement), of the others the final one.
//! The earlier blocks are frozen during a step, so autograd records nothing before the trained
//! block; the later ones are frozen and only pass gradients through.

use tch::Tensor;

use crate::model::{Model, Views};
use crate::trainer::Rng;

/// The feature extractor's block (`OnlineConfig::freeze_features`).
pub const FEATURES: &str = "features";

/// The variable-store prefixes of the blocks, in forward order, and the output each trains on.
const BLOCKS: [(&str, Views); 4] =
    [(FEATURES, Views::None), ("regularizer", Views::None), ("stages", Views::Both), ("refinement", Views::Both)];

/// One trainable block.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Block {
    /// The prefix of its variables' names (`features`, ...).
    pub name: &'static str,
    /// Which views of the stereo pass are refined for its loss (`Views::None`: the volume's
    /// estimate).
    pub output: Views,
}

impl Block {
    /// Whether variable `name` (e.g. `features.conv0.weight`) belongs to this block.
    pub fn owns(&self, name: &str) -> bool {
        owns(self.name, name)
    }

    /// Trains this block only: its variables require gradients, all others do not, until the
    /// returned guard is dropped (a panicking step included).
    pub fn freeze_others(&self, model: &Model) -> Frozen {
        freeze_where(model, |name| !self.owns(name))
    }
}

/// The blocks left as they are when the feature extractor is frozen (`freeze_features`), or none.
pub fn frozen_blocks(freeze_features: bool) -> &'static [&'static str] {
    if freeze_features {
        &[FEATURES]
    } else {
        &[]
    }
}

/// Freezes the variables of the blocks named in `names` (prefixes as [`Block::name`]) until the
/// returned guard is dropped: they neither change nor, when they come first, cost a backward pass.
pub fn freeze_blocks(model: &Model, names: &[&str]) -> Frozen {
    if names.is_empty() {
        return Frozen(Vec::new());
    }
    freeze_where(model, |name| names.iter().any(|&b| owns(b, name)))
}

/// Freezes the variables whose names `frozen` admits, until the returned guard is dropped.
fn freeze_where(model: &Model, frozen: impl Fn(&str) -> bool) -> Frozen {
    let vars = model.vs.variables().into_iter().filter(|(name, _)| frozen(name));
    Frozen(vars.map(|(_, t)| t.set_requires_grad(false)).collect())
}

/// Whether variable `name` belongs to the block of prefix `block`.
fn owns(block: &str, name: &str) -> bool {
    name.strip_prefix(block).is_some_and(|rest| rest.is_empty() || rest.starts_with('.'))
}

/// Variables frozen for a modular step (shallow copies: the store's own tensors); they require
/// gradients again when this is dropped.
pub struct Frozen(Vec<Tensor>);

impl Drop for Frozen {
    fn drop(&mut self) {
        for t in &mut self.0 {
            let _ = t.set_requires_grad(true);
        }
    }
}

/// The blocks `model` has, in forward order.
pub fn blocks_of(model: &Model) -> Vec<Block> {
    let names: Vec<String> = model.vs.variables().into_keys().collect();
    BLOCKS.iter().map(|&(name, output)| Block { name, output }).filter(|b| names.iter().any(|n| b.owns(n))).collect()
}

/// MADNet's reward-driven block sampler. After each step, the loss is compared with what the
/// trend of the two before predicted (2 L(t-1) - L(t-2)); the block trained at the previous step
/// is credited with the difference. Scores decay by 0.99 per step, so old rewards fade.
///
/// MADNet takes the full network's loss on each new frame. A modular step sees only its block's
/// loss, whose scale differs from block to block (the volume's estimate is coarser than the
/// refined one), so each loss enters the trend divided by its block's running mean: the trend is
/// of relative losses, 1 on average for every block. Rewards of relative losses are a few
/// hundredths, so the softmax has a temperature ([`TEMPERATURE`]) that lets them matter.
#[derive(Debug, Clone)]
pub struct BlockSampler {
    scores: Vec<f64>,
    means: Vec<Option<f64>>,
    /// Relative losses of the last two steps, older first, and the block of the last one.
    history: [Option<f64>; 2],
    previous: Option<usize>,
}

/// MADNet's decay of the scores and weight of a new reward.
const DECAY: f64 = 0.99;
const REWARD_RATE: f64 = 0.01;
/// Rate of each block's running mean of its loss.
const MEAN_RATE: f64 = 0.01;
/// Softmax temperature over the scores: a steady relative gain of 2 % for one block makes it
/// e^2 = 7 times as likely as a block that gains nothing (chosen, not measured).
pub const TEMPERATURE: f64 = 0.02;

impl BlockSampler {
    pub fn new(blocks: usize) -> Self {
        Self { scores: vec![0.0; blocks], means: vec![None; blocks], history: [None; 2], previous: None }
    }

    /// The scores (a softmax over them is the sampling distribution).
    pub fn scores(&self) -> &[f64] {
        &self.scores
    }

    /// Draws a block index from softmax(scores / TEMPERATURE) over the blocks `allowed` admits
    /// (None: it admits none).
    pub fn sample(&self, rng: &mut Rng, allowed: impl Fn(usize) -> bool) -> Option<usize> {
        let max = self.scores.iter().copied().fold(f64::MIN, f64::max);
        let weights: Vec<f64> = (self.scores.iter().enumerate())
            .map(|(i, s)| if allowed(i) { ((s - max) / TEMPERATURE).exp() } else { 0.0 })
            .collect();
        let total: f64 = weights.iter().sum();
        let mut u = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * total;
        let mut last = None;
        for (i, w) in weights.iter().enumerate().filter(|(_, w)| **w > 0.0) {
            if u < *w {
                return Some(i);
            }
            u -= w;
            last = Some(i);
        }
        last
    }

    /// Records the loss of a step that trained `block`; a non-finite loss (rolled back) breaks the
    /// trend and is not credited.
    pub fn update(&mut self, block: usize, loss: f64) {
        if block >= self.scores.len() || !loss.is_finite() {
            self.history = [None; 2];
            self.previous = None;
            return;
        }
        let mean = self.means[block].unwrap_or(loss);
        let relative = loss / mean.abs().max(1e-12);
        self.means[block] = Some(mean + MEAN_RATE * (loss - mean));
        if let ([Some(older), Some(last)], Some(prev)) = (self.history, self.previous) {
            let reward = (2.0 * last - older) - relative;
            self.scores.iter_mut().for_each(|s| *s *= DECAY);
            self.scores[prev] += REWARD_RATE * reward;
        }
        self.history = [self.history[1], Some(relative)];
        self.previous = Some(block);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::NetConfig;

    #[test]
    fn blocks_follow_the_preset() {
        let names = |preset: &str| {
            let m = Model::new(&NetConfig::preset(preset).unwrap(), tch::Device::Cpu, 0).unwrap();
            blocks_of(&m).iter().map(|b| b.name).collect::<Vec<_>>()
        };
        assert_eq!(names("fast"), ["features", "regularizer", "refinement"]);
        assert_eq!(names("realtime"), ["features", "regularizer", "stages"]);
        let b = Block { name: "stages", output: Views::Both };
        assert!(b.owns("stages.0.conv.weight") && !b.owns("stagesx.w") && !b.owns("features.w"));
    }

    #[test]
    fn a_block_whose_steps_lower_the_loss_scores_highest_and_is_drawn_most() {
        let mut s = BlockSampler::new(3);
        let mut loss = 1.0f64;
        let mut draw = Rng::new(7);
        for _ in 0..1500 {
            // Blocks drawn uniformly: training block 1 lowers the loss seen at the next step, the
            // others raise it a little (no drift on average).
            let b = draw.below(3);
            s.update(b, loss);
            loss *= if b == 1 { 0.98 } else { 1.01 };
        }
        let sc = s.scores().to_vec();
        assert!(sc[1] > sc[0] && sc[1] > sc[2], "{sc:?}");
        let mut rng = Rng::new(1);
        let mut draws = [0usize; 3];
        (0..3000).for_each(|_| draws[s.sample(&mut rng, |_| true).unwrap()] += 1);
        assert!(draws[1] > draws[0] && draws[1] > draws[2], "{draws:?} from scores {sc:?}");
        // A rolled-back step (non-finite loss) breaks the trend instead of crediting anyone.
        s.update(0, f64::NAN);
        assert_eq!(s.scores(), sc.as_slice());
    }
}
