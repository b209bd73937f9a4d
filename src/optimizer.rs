//! The optimisers of training, written out so that their state can be saved with the weights and a
//! run resumed exactly across sessions (LibTorch's optimisers keep their moments out of reach):
//! RMSProp, the paper's (section 5.1), and Adam, both with PyTorch's update rules, and a global
//! gradient-norm clip.

use std::collections::HashMap;

use tch::{nn, Kind, Tensor};

use crate::config::Optimizer;
use crate::error::{Error, Result};

/// RMSProp's smoothing constant and both optimisers' epsilon (as the project has always used).
const RMSPROP_ALPHA: f64 = 0.9;
const RMSPROP_EPS: f64 = 1e-7;
const ADAM_BETAS: (f64, f64) = (0.9, 0.999);
const ADAM_EPS: f64 = 1e-8;

pub struct Optim {
    kind: Optimizer,
    /// The trained variables by name, sorted: the order the state is saved in.
    params: Vec<(String, Tensor)>,
    /// First moments (Adam only).
    m: Vec<Tensor>,
    /// Second moments (squared-gradient averages).
    v: Vec<Tensor>,
    /// Updates applied so far.
    pub updates: u64,
    /// Updates each variable took part in: Adam's bias correction is per variable (as PyTorch's
    /// step count per parameter), so that one frozen for a while (modular steps, the feature
    /// extractor frozen and thawed at run time) starts with a first update's size, not with
    /// moments corrected as if they had averaged many gradients (after thousands of updates,
    /// 3.2x the learning rate).
    counts: Vec<u64>,
    pub learning_rate: f64,
}

impl Optim {
    pub fn new(vs: &nn::VarStore, kind: Optimizer, learning_rate: f64) -> Self {
        let mut params: Vec<(String, Tensor)> = vs.variables().into_iter().filter(|(_, t)| t.requires_grad()).collect();
        params.sort_by(|a, b| a.0.cmp(&b.0));
        let zeros = |p: &[(String, Tensor)]| p.iter().map(|(_, t)| t.zeros_like().detach()).collect::<Vec<_>>();
        let counts = vec![0; params.len()];
        Self { kind, m: zeros(&params), v: zeros(&params), params, updates: 0, counts, learning_rate }
    }

    pub fn zero_grad(&mut self) {
        for (_, p) in &mut self.params {
            p.zero_grad();
        }
    }

    /// Scales all gradients down so that their joint L2 norm is at most `max_norm`.
    pub fn clip_grad_norm(&mut self, max_norm: f64) {
        tch::no_grad(|| {
            let grads: Vec<Tensor> = self
                .params
                .iter()
                .filter(|(_, p)| p.requires_grad())
                .map(|(_, p)| p.grad())
                .filter(|g| g.defined())
                .collect();
            let total: f64 = grads.iter().map(|g| g.pow_tensor_scalar(2).sum(Kind::Float).double_value(&[])).sum();
            let norm = total.sqrt();
            if norm > max_norm && norm.is_finite() {
                for mut g in grads {
                    let _ = g.f_mul_scalar_(max_norm / (norm + 1e-6));
                }
            }
        });
    }

    /// One update from the current gradients.
    pub fn step(&mut self) {
        self.updates += 1;
        let lr = self.learning_rate;
        tch::no_grad(|| {
            for (i, (_, p)) in self.params.iter_mut().enumerate() {
                // A frozen variable (modular adaptation trains one block) keeps its value: its
                // gradient is stale and Adam's momentum alone would still move it.
                let g = p.grad();
                if !g.defined() || !p.requires_grad() {
                    continue;
                }
                self.counts[i] += 1;
                let t = self.counts[i].min(i32::MAX as u64) as i32;
                match self.kind {
                    Optimizer::Rmsprop => {
                        self.v[i] = &self.v[i] * RMSPROP_ALPHA + g.square() * (1.0 - RMSPROP_ALPHA);
                        let _ = p.f_sub_(&(&g * lr / (self.v[i].sqrt() + RMSPROP_EPS)));
                    }
                    Optimizer::Adam => {
                        let (b1, b2) = ADAM_BETAS;
                        self.m[i] = &self.m[i] * b1 + &g * (1.0 - b1);
                        self.v[i] = &self.v[i] * b2 + g.square() * (1.0 - b2);
                        let m_hat = &self.m[i] / (1.0 - b1.powi(t));
                        let v_hat = &self.v[i] / (1.0 - b2.powi(t));
                        let _ = p.f_sub_(&(m_hat * lr / (v_hat.sqrt() + ADAM_EPS)));
                    }
                }
            }
        });
    }

    /// The moments and the update count as named tensors (on the CPU), for a checkpoint.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.params.len() + 1);
        for (i, (name, _)) in self.params.iter().enumerate() {
            out.push((format!("m.{name}"), self.m[i].to_device(tch::Device::Cpu)));
            out.push((format!("v.{name}"), self.v[i].to_device(tch::Device::Cpu)));
            out.push((format!("n.{name}"), Tensor::from_slice(&[self.counts[i] as i64])));
        }
        out.push(("updates".into(), Tensor::from_slice(&[self.updates as i64])));
        out
    }

    /// Restores a [`state`](Self::state); every variable's moments must be there, with its shape.
    /// A state without per-variable counts (saved before them) counts every variable's updates
    /// as the total's.
    pub fn load_state(&mut self, state: &HashMap<String, Tensor>) -> Result<()> {
        let missing = |k: &str| Error::Config(format!("optimiser state has no `{k}`"));
        for (i, (name, p)) in self.params.iter().enumerate() {
            for (prefix, slot) in [("m", &mut self.m[i]), ("v", &mut self.v[i])] {
                let key = format!("{prefix}.{name}");
                let t = state.get(&key).ok_or_else(|| missing(&key))?;
                if t.size() != p.size() {
                    return Err(Error::Config(format!(
                        "optimiser state `{key}` is {:?}, not {:?}",
                        t.size(),
                        p.size()
                    )));
                }
                *slot = t.to_device(p.device()).to_kind(Kind::Float);
            }
        }
        let updates = state.get("updates").ok_or_else(|| missing("updates"))?;
        self.updates = updates.int64_value(&[0]).max(0) as u64;
        for (i, (name, _)) in self.params.iter().enumerate() {
            self.counts[i] =
                state.get(&format!("n.{name}")).map_or(self.updates, |n| n.int64_value(&[0]).max(0) as u64);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    /// Minimises (x - 3)^2 from x = 0.
    fn descend(kind: Optimizer, steps: usize) -> (f64, Optim, nn::VarStore) {
        let vs = nn::VarStore::new(Device::Cpu);
        let x = vs.root().zeros("x", &[1]);
        let mut opt = Optim::new(&vs, kind, 0.1);
        for _ in 0..steps {
            opt.zero_grad();
            (&x - 3.0).square().sum(Kind::Float).backward();
            opt.step();
        }
        (x.double_value(&[0]), opt, vs)
    }

    #[test]
    fn both_optimisers_descend() {
        for kind in [Optimizer::Rmsprop, Optimizer::Adam] {
            let (x, _, _) = descend(kind, 200);
            assert!((x - 3.0).abs() < 0.2, "{kind:?}: x = {x}");
        }
    }

    #[test]
    fn a_variable_frozen_for_a_while_starts_with_a_first_update_s_size() {
        let vs = nn::VarStore::new(Device::Cpu);
        let (x, y) = (vs.root().zeros("x", &[1]), vs.root().zeros("y", &[1]));
        let lr = 0.1;
        let mut opt = Optim::new(&vs, Optimizer::Adam, lr);
        let _ = y.set_requires_grad(false);
        for _ in 0..20 {
            opt.zero_grad();
            ((&x - 3.0).square() + (&y - 3.0).square()).sum(Kind::Float).backward();
            opt.step();
        }
        assert_eq!(y.double_value(&[0]), 0.0, "a frozen variable moved");
        let _ = y.set_requires_grad(true);
        opt.zero_grad();
        ((&x - 3.0).square() + (&y - 3.0).square()).sum(Kind::Float).backward();
        opt.step();
        // Adam's first update is the learning rate times the gradient's sign; corrected with the
        // total's count (21) it would be 0.51 of it (3.2x after thousands of updates).
        let moved = y.double_value(&[0]);
        assert!((moved - lr).abs() < 1e-4, "the first update of a thawed variable moved it by {moved}");
        // The counts are saved and restored.
        let state: HashMap<String, Tensor> = opt.state().into_iter().collect();
        assert_eq!(state["n.y"].int64_value(&[0]), 1);
        assert_eq!(state["n.x"].int64_value(&[0]), 21);
    }

    #[test]
    fn a_restored_state_continues_the_same_trajectory() {
        let (straight, _, _) = descend(Optimizer::Adam, 20);
        // 10 steps, save, restore into a fresh optimiser over the same weights, 10 more.
        let (_, first, vs) = descend(Optimizer::Adam, 10);
        let state: HashMap<String, Tensor> = first.state().into_iter().collect();
        let mut resumed = Optim::new(&vs, Optimizer::Adam, 0.1);
        resumed.load_state(&state).unwrap();
        let x = vs.variables()["x"].shallow_clone();
        for _ in 0..10 {
            resumed.zero_grad();
            (&x - 3.0).square().sum(Kind::Float).backward();
            resumed.step();
        }
        assert!((x.double_value(&[0]) - straight).abs() < 1e-6, "{} vs {straight}", x.double_value(&[0]));
    }
}
