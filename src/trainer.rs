//! Self-supervised training: RMSProp on the loss of equation (6) with the paper's schedules
//! (learning rate 1e-3 then 1e-4 after 5000 iterations; omega_s held small from scratch, then raised).

use tch::{Device, Tensor};

use crate::config::{LossConfig, OptimConfig};
use crate::error::{Error, Result};
use crate::image_io::RgbImage;
use crate::losses::{hypothesis_term, proxy_term, total_loss, LossTerms};
use crate::model::{Model, Views};
use crate::modular::Block;
use crate::optimizer::Optim;
use crate::profile::Laps;
use crate::proxy::ProxyLabels;

pub struct Trainer {
    pub model: Model,
    opt: Optim,
    pub loss: LossConfig,
    pub optim: OptimConfig,
    /// Steps taken (drives the schedules).
    pub step: u64,
    /// Runtime overrides (the node's parameters), in place of the schedules.
    pub learning_rate_override: Option<f64>,
    pub smoothness_override: Option<f64>,
    /// Coarse-to-fine stages the steps run and train (None: all): the stages inference runs.
    pub stages: Option<usize>,
}

/// Outcome of one step.
#[derive(Debug, Clone, Copy)]
pub struct StepReport {
    pub terms: LossTerms,
    pub learning_rate: f64,
    pub smoothness_weight: f64,
}

impl Trainer {
    pub fn new(model: Model, loss: LossConfig, optim: OptimConfig) -> Result<Self> {
        let opt = Optim::new(&model.vs, optim.optimizer, optim.learning_rate);
        Ok(Self {
            model,
            opt,
            loss,
            optim,
            step: 0,
            learning_rate_override: None,
            smoothness_override: None,
            stages: None,
        })
    }

    /// The optimiser's moments, for a checkpoint that a later session resumes from.
    pub fn optimizer_state(&self) -> Vec<(String, Tensor)> {
        self.opt.state()
    }

    pub fn load_optimizer_state(&mut self, state: &std::collections::HashMap<String, Tensor>) -> Result<()> {
        self.opt.load_state(state)
    }

    pub fn learning_rate(&self) -> f64 {
        self.learning_rate_override.unwrap_or_else(|| self.optim.learning_rate_at(self.step))
    }

    pub fn smoothness_weight(&self) -> f64 {
        self.smoothness_override.unwrap_or_else(|| self.loss.smoothness_weight(self.step))
    }

    /// The loss of the current weights on a batch, without a step, through the stages the steps
    /// train (`stages`).
    pub fn evaluate_loss(&self, left: &Tensor, right: &Tensor) -> Result<LossTerms> {
        let device = self.model.device();
        let (left, right) = (left.to_device(device), right.to_device(device));
        let (pl, pr) = self.model.predict_stages(&left, &right, Views::Both, self.stages)?;
        let w_m = self.loss.max_depth_weight(self.step);
        // The predictions carry no gradient: the loss records no graph.
        Ok(total_loss(&left, &right, &pl.disparity, &pr.disparity, &self.loss, self.smoothness_weight(), w_m).1)
    }

    /// One optimisation step on left/right batches [B, 3, H, W] in [0, 1], with the matcher's
    /// labels of the same crops when the loss has a proxy term. A non-finite loss is reported as an
    /// error and no update is applied.
    /// `anchor`: the initial weights' disparities where the labels have none (the anchor term).
    pub fn train_step(
        &mut self,
        left: &Tensor,
        right: &Tensor,
        proxy: Option<&ProxyLabels>,
        anchor: Option<&ProxyLabels>,
    ) -> Result<StepReport> {
        self.step_on(left, right, proxy, anchor, Views::Both, &mut Laps::off())
    }

    /// `train_step`, timed part by part (forward modules, loss terms, backward, update): `sssmnet
    /// bench --profile`.
    pub fn profile_step(&mut self, left: &Tensor, right: &Tensor, proxy: Option<&ProxyLabels>) -> Result<Laps> {
        let mut laps = Laps::on(self.model.device());
        self.step_on(left, right, proxy, None, Views::Both, &mut laps)?;
        Ok(laps)
    }

    /// A step that trains `block` alone on the loss of its own output (modular adaptation): the
    /// other blocks are frozen for the step, so nothing before the block is recorded by autograd
    /// and nothing outside it changes.
    pub fn train_block_step(
        &mut self,
        left: &Tensor,
        right: &Tensor,
        proxy: Option<&ProxyLabels>,
        anchor: Option<&ProxyLabels>,
        block: &Block,
    ) -> Result<StepReport> {
        let _frozen = block.freeze_others(&self.model);
        self.step_on(left, right, proxy, anchor, block.output, &mut Laps::off())
    }

    /// The step on the stereo pass refined as `views` says.
    fn step_on(
        &mut self,
        left: &Tensor,
        right: &Tensor,
        proxy: Option<&ProxyLabels>,
        anchor: Option<&ProxyLabels>,
        views: Views,
        laps: &mut Laps,
    ) -> Result<StepReport> {
        let device = self.model.device();
        let (left, right) = (left.to_device(device), right.to_device(device));
        let (lr, w_s) = (self.learning_rate(), self.smoothness_weight());
        self.opt.learning_rate = lr;
        let stages = self.stages.unwrap_or(usize::MAX);
        let (pl, pr) = self.model.net.forward_stereo_stages(&left, &right, views, stages, laps)?;
        let w_m = self.loss.max_depth_weight(self.step);
        let held = self.step < self.loss.photometric_hold && self.loss.w_volume > 0.0;
        let cfg = if held { LossConfig { w_p: 0.0, w_c: 0.0, ..self.loss.clone() } } else { self.loss.clone() };
        let (w_s, w_m) = if held { (0.0, 0.0) } else { (w_s, w_m) };
        let (mut loss, mut terms) = total_loss(&left, &right, &pl.disparity, &pr.disparity, &cfg, w_s, w_m);
        laps.mark(|| "loss: photometric and smoothness".into());
        // The hypothesis term trains what produces the volume's probabilities; a block after them
        // (refinement, stages) gets nothing from it.
        if self.loss.w_volume > 0.0 && pl.probabilities.requires_grad() {
            // The batched pass's layout: references [left; flipped right], targets [right; flipped left].
            let refs = Tensor::cat(&[left.shallow_clone(), right.flip([3])], 0);
            let targets = Tensor::cat(&[right.shallow_clone(), left.flip([3])], 0);
            let prob = Tensor::cat(&[pl.probabilities, pr.probabilities], 0);
            let h = hypothesis_term(&refs, &targets, &prob, self.model.config().feature.downsample);
            terms.hypothesis = h.double_value(&[]);
            terms.total += self.loss.w_volume * terms.hypothesis;
            loss += h * self.loss.w_volume;
            laps.mark(|| "loss: hypothesis".into());
        }
        if let Some(p) = proxy.filter(|_| self.loss.w_proxy > 0.0) {
            let p = p.to_device(device);
            let mut t = proxy_term(&pl.disparity, &p.left) + proxy_term(&pr.disparity, &p.right);
            // Deep supervision of the coarse-to-fine stages' inputs, halving towards the coarsest
            // (AnyNet's weighting), so that every stage starts from an estimate worth refining.
            for (views, labels) in [(&pl.intermediate, &p.left), (&pr.intermediate, &p.right)] {
                let k = views.len() as i32;
                for (i, d) in views.iter().enumerate() {
                    t += proxy_term(d, labels) * 0.5f64.powi(k - i as i32);
                }
            }
            terms.proxy = t.double_value(&[]);
            terms.total += self.loss.w_proxy * terms.proxy;
            loss += t * self.loss.w_proxy;
            laps.mark(|| "loss: proxy".into());
        }
        if let Some(a) = anchor.filter(|_| self.loss.w_anchor > 0.0) {
            let a = a.to_device(device);
            // The same distance as the proxy term's, to other labels (the outputs inference runs).
            let t = proxy_term(&pl.disparity, &a.left) + proxy_term(&pr.disparity, &a.right);
            terms.anchor = t.double_value(&[]);
            terms.total += self.loss.w_anchor * terms.anchor;
            loss += t * self.loss.w_anchor;
        }
        if !terms.total.is_finite() {
            return Err(Error::Input(format!("non-finite loss at step {}", self.step)));
        }
        if !loss.requires_grad() {
            return Err(Error::Input("the step's loss depends on no trained variable".into()));
        }
        self.opt.zero_grad();
        loss.backward();
        laps.mark(|| "backward".into());
        if self.optim.clip_grad_norm > 0.0 {
            self.opt.clip_grad_norm(self.optim.clip_grad_norm);
        }
        self.opt.step();
        laps.mark(|| "optimiser".into());
        self.step += 1;
        Ok(StepReport { terms, learning_rate: lr, smoothness_weight: w_s })
    }
}

/// A small deterministic generator (SplitMix64) for crops and sampling: reproducible runs without
/// another dependency.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The whole state: `Rng::new(r.state())` continues exactly where `r` is.
    pub fn state(&self) -> u64 {
        self.0
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in 0..n (n > 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }

    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    pub fn coin(&mut self) -> bool {
        self.next_u64() & 1 == 1
    }
}

/// The same random crop of both views as [1, 3, h, w] tensors (the whole image where it is
/// smaller), and of their proxy labels when given.
pub fn random_crop(
    left: &RgbImage,
    right: &RgbImage,
    proxy: Option<&ProxyLabels>,
    h: usize,
    w: usize,
    rng: &mut Rng,
) -> (Tensor, Tensor, Option<ProxyLabels>) {
    let (ch, cw) = (h.min(left.height), w.min(left.width));
    let y = rng.below(left.height - ch + 1) as i64;
    let x = rng.below(left.width - cw + 1) as i64;
    let crop = |img: &RgbImage| img.to_tensor().narrow(2, y, ch as i64).narrow(3, x, cw as i64).contiguous();
    (crop(left), crop(right), proxy.map(|p| p.crop(y, x, ch as i64, cw as i64)))
}

/// The device for `auto`, `cpu`, `cuda` or `cuda:N`.
pub fn parse_device(name: &str) -> Result<Device> {
    match name {
        "auto" => Ok(Device::cuda_if_available()),
        "cpu" => Ok(Device::Cpu),
        "cuda" => {
            if tch::Cuda::is_available() {
                Ok(Device::Cuda(0))
            } else {
                Err(Error::Config("--device cuda: CUDA is not available (no GPU, or a CPU-only LibTorch)".into()))
            }
        }
        other => match other.strip_prefix("cuda:").and_then(|n| n.parse().ok()) {
            Some(n) if tch::Cuda::is_available() => Ok(Device::Cuda(n)),
            _ => Err(Error::Config(format!("unknown or unavailable device `{other}` (auto, cpu, cuda, cuda:N)"))),
        },
    }
}

impl Trainer {
    /// The self-improving protocol of section 4: `steps` iterations on one pair (whole images when
    /// they fit `max_crop`, random crops otherwise). Returns the report of each step.
    pub fn adapt_on(
        &mut self,
        left: &RgbImage,
        right: &RgbImage,
        proxy: Option<&ProxyLabels>,
        steps: usize,
        max_crop: (usize, usize),
        rng: &mut Rng,
    ) -> Result<Vec<StepReport>> {
        let mut reports = Vec::with_capacity(steps);
        for _ in 0..steps {
            let (l, r, p) = random_crop(left, right, proxy, max_crop.0, max_crop.1, rng);
            reports.push(self.train_step(&l, &r, p.as_ref(), None)?);
        }
        Ok(reports)
    }
}
