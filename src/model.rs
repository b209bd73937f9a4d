//! SsSMnet (section 3.1): shared feature extraction, cross feature volume, Res-TDM regularisation,
//! soft argmin, upsampling to the input size, then (our addition, `refinement`) a residual
//! refinement at input resolution.
//!
//! Both directions come out of one batched pass: the right-view problem is the left-view problem on
//! mirrored images (flip both views horizontally and swap them), so
//! d_R = flip(f(flip(I_R), flip(I_L))). Training needs both; inference runs the left view alone.

use tch::nn;
use tch::{Device, Kind, Tensor};

use crate::config::{NetConfig, VolumeMode};
use crate::cost_volume;
use crate::error::{Error, Result};
use crate::features::FeatureExtractor;
use crate::guidance::{self, Guidance, GuidanceConfig};
use crate::image_io::{DisparityMap, RgbImage};
use crate::matcher::census;
use crate::matcher::local::{self, LocalMatchConfig};
use crate::profile::Laps;
use crate::proxy::{labeller_for, ProxyLabels};
use crate::refinement::Refinement;
use crate::regularizer::ResTdm;
use crate::soft_argmin;
use crate::stage::ResidualStage;
use crate::visibility;

/// Disparity in pixels and confidence in [0, 1], both [B, 1, H, W] at the input size.
#[derive(Debug)]
pub struct Prediction {
    pub disparity: Tensor,
    pub confidence: Tensor,
    /// softmax(-c) over the volume's disparity levels, [B, D, H', W'] at feature resolution
    /// (padded size); used by the hypothesis-level loss.
    pub probabilities: Tensor,
    /// The coarser estimates before the last coarse-to-fine stage, coarsest first, upsampled to
    /// the input size [B, 1, H, W] (pixels): deep supervision for the proxy term. Empty without
    /// stages, and for views the stages did not run on.
    pub intermediate: Vec<Tensor>,
}

#[derive(Debug)]
pub struct SsSMnet {
    config: NetConfig,
    features: FeatureExtractor,
    regularizer: ResTdm,
    stages: Vec<ResidualStage>,
    refinement: Option<Refinement>,
}

/// Bilinear resize of a disparity map [B, 1, h, w] to (height, width); values are in input pixels
/// and stay so.
fn upsample_to(t: &Tensor, height: i64, width: i64) -> Tensor {
    if t.size()[2] == height && t.size()[3] == width {
        t.shallow_clone()
    } else {
        t.upsample_bilinear2d([height, width], false, None, None)
    }
}

impl SsSMnet {
    pub fn new(vs: &nn::Path, config: &NetConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            config: config.clone(),
            features: FeatureExtractor::new(&(vs / "features"), &config.feature),
            regularizer: ResTdm::new(&(vs / "regularizer"), config.volume_channels(), &config.regularizer),
            stages: config
                .stages
                .iter()
                .enumerate()
                .map(|(i, st)| ResidualStage::new(&(vs / "stages" / i), config.feature.channels, st))
                .collect(),
            refinement: Refinement::new(&(vs / "refinement"), &config.refinement),
        })
    }

    pub fn config(&self) -> &NetConfig {
        &self.config
    }

    /// Per-image standardisation: the network sees zero-mean, unit-variance inputs whatever the
    /// exposure, while the loss keeps working on the [0, 1] images.
    pub fn normalize(image: &Tensor) -> Tensor {
        let dims = [1i64, 2, 3];
        let mean = image.mean_dim(dims.as_slice(), true, Kind::Float);
        let centred = image - mean;
        // Two passes of means instead of `std_dim`, whose CPU kernel (Welford, one thread) takes
        // ten times as long on a full-size batch; the result is the same population deviation.
        let std = centred.square().mean_dim(dims.as_slice(), true, Kind::Float).sqrt();
        centred / (std + 1e-3)
    }

    /// Left-view disparity for left/right images [B, 3, H, W] in [0, 1].
    pub fn forward(&self, left: &Tensor, right: &Tensor) -> Result<Prediction> {
        self.forward_refining(left, right, left.size()[0], None, usize::MAX, &mut Laps::off())
    }

    /// `forward`, with the refinement applied to the first `refine` items of the batch only (the
    /// others keep the volume's estimate): inference needs the left view refined, not the right.
    /// `guide`: hints [B, 1, H, W] (pixels, NaN without one) that steer the answer (`guidance`).
    /// Only the first `stages` coarse-to-fine stages run.
    #[allow(clippy::too_many_arguments)]
    fn forward_refining(
        &self,
        left: &Tensor,
        right: &Tensor,
        refine: i64,
        guide: Option<(&Tensor, &GuidanceConfig)>,
        stages: usize,
        laps: &mut Laps,
    ) -> Result<Prediction> {
        let (b, c, h, w) = left.size4().map_err(|e| Error::Input(format!("left image: {e}")))?;
        if c != 3 || right.size() != left.size() {
            return Err(Error::Input(format!(
                "left and right must both be [B, 3, H, W]; got {:?} and {:?}",
                left.size(),
                right.size()
            )));
        }
        let m = self.config.size_multiple();
        let round_up = |x: i64| (x + m - 1) / m * m;
        let (hp, wp) = (round_up(h), round_up(w));
        let pad = |t: &Tensor| {
            if (hp, wp) == (h, w) {
                t.shallow_clone()
            } else {
                t.replication_pad2d([0, wp - w, 0, hp - h])
            }
        };
        let factor = self.config.feature.downsample;
        let both = Tensor::cat(&[pad(&Self::normalize(left)), pad(&Self::normalize(right))], 0);
        laps.mark(|| "normalise and pad".into());
        let pyramid = self.features.forward_pyramid(&both);
        laps.mark(|| "features".into());
        let feats = pyramid.last().expect("final features");
        let (f_left, f_right) = (feats.narrow(0, 0, b), feats.narrow(0, b, b));
        let levels = self.config.volume_disparities();
        let volume = if self.config.volume.mode == VolumeMode::ConcatCorr {
            cost_volume::left_right_with_correlation(&f_left, &f_right, levels)
        } else {
            cost_volume::left_right(&f_left, &f_right, levels)
        };
        // Guidance (see `guidance`): the hints padded like the images, and at the volume's size.
        let guide = guide.map(|(labels, cfg)| {
            let labels = labels.pad([0, wp - w, 0, hp - h], "constant", f64::NAN);
            let (hints, has) = guidance::hints_at(&labels, factor, cfg);
            (labels, hints, has, cfg)
        });
        laps.mark(|| "cost volume".into());
        let cost = self.regularizer.forward(&volume);
        laps.mark(|| "regulariser".into());
        let prob = soft_argmin::probabilities(&cost);
        let prob = match &guide {
            Some((_, hints, has, cfg)) => guidance::reweigh(&prob, hints, has, cfg),
            None => prob,
        };
        let disp_levels = soft_argmin::expectation(&prob);
        let conf = soft_argmin::confidence(&prob, &disp_levels);
        laps.mark(|| "soft argmin".into());
        let factor = factor as f64;
        let crop = |t: Tensor| t.narrow(2, 0, h).narrow(3, 0, w);
        let coarse = disp_levels * factor;
        let n = refine.clamp(0, b);
        let mut intermediate = Vec::new();
        let mut disparity = upsample_to(&coarse, hp, wp);
        if !self.stages.is_empty() && n > 0 {
            // Stage features: the stem's output at the stage's resolution (1/2 is level 0).
            let mut estimate = coarse.narrow(0, 0, n);
            for stage in self.stages.iter().take(stages) {
                intermediate.push(crop(upsample_to(&estimate, hp, wp)));
                let level = &pyramid[stage.downsample().trailing_zeros() as usize - 1];
                estimate = stage.forward(&level.narrow(0, 0, n), &level.narrow(0, b, n), &estimate);
                laps.mark(|| format!("stage 1/{}", stage.downsample()));
            }
            let refined = upsample_to(&estimate, hp, wp);
            disparity = if n == b { refined } else { Tensor::cat(&[refined, disparity.narrow(0, n, b - n)], 0) };
        }
        if let Some((labels, ..)) = &guide {
            disparity = guidance::take_hints(&disparity, labels);
        }
        if let Some(r) = self.refinement.as_ref().filter(|_| n > 0) {
            let refined = r.forward(&both.narrow(0, 0, n), &both.narrow(0, b, n), &disparity.narrow(0, 0, n));
            disparity = if n == b { refined } else { Tensor::cat(&[refined, disparity.narrow(0, n, b - n)], 0) };
            laps.mark(|| "refinement".into());
            if let Some((labels, ..)) = &guide {
                disparity = guidance::take_hints(&disparity, labels);
            }
        }
        let prediction = Prediction {
            disparity: crop(disparity),
            confidence: crop(upsample_to(&conf, hp, wp)),
            probabilities: prob,
            intermediate,
        };
        laps.mark(|| "upsample and crop".into());
        Ok(prediction)
    }

    /// (left-view, right-view) predictions from one batched pass over the mirrored problem.
    pub fn forward_stereo(&self, left: &Tensor, right: &Tensor) -> Result<(Prediction, Prediction)> {
        self.forward_stereo_refining(left, right, Views::Both)
    }

    /// `forward_stereo` with the refinement applied to the left view only (`Views::Left`) or to
    /// none (`Views::None`; then the coarse-to-fine stages do not run either): modular adaptation
    /// trains the earlier blocks on that output (`crate::modular`).
    pub fn forward_stereo_refining(
        &self,
        left: &Tensor,
        right: &Tensor,
        refine: Views,
    ) -> Result<(Prediction, Prediction)> {
        self.forward_stereo_stages(left, right, refine, usize::MAX, &mut Laps::off())
    }

    /// `forward_stereo_refining` through the first `stages` coarse-to-fine stages only (training
    /// what inference runs, `model.inference_stages`), timed module by module by `laps` (a
    /// profiled training step).
    pub fn forward_stereo_stages(
        &self,
        left: &Tensor,
        right: &Tensor,
        refine: Views,
        stages: usize,
        laps: &mut Laps,
    ) -> Result<(Prediction, Prediction)> {
        let b = left.size()[0];
        let refs = Tensor::cat(&[left.shallow_clone(), right.flip([3])], 0);
        let targets = Tensor::cat(&[right.shallow_clone(), left.flip([3])], 0);
        let n = match refine {
            Views::Both => 2 * b,
            Views::Left => b,
            Views::None => 0,
        };
        laps.mark(|| "mirror".into());
        let p = self.forward_refining(&refs, &targets, n, None, stages, laps)?;
        let split = |t: &Tensor| (t.narrow(0, 0, b), t.narrow(0, b, b).flip([3]));
        let (dl, dr) = split(&p.disparity);
        let (cl, cr) = split(&p.confidence);
        // Probabilities stay in the mirrored layout of the batched pass: [left; flipped right].
        let (pl, pr) = (p.probabilities.narrow(0, 0, b), p.probabilities.narrow(0, b, b));
        // The stages ran on the first `n` items: both views, or the left one only.
        let (il, ir) = if n == 2 * b {
            p.intermediate.iter().map(split).unzip()
        } else {
            (p.intermediate.iter().map(|t| t.narrow(0, 0, b.min(t.size()[0]))).collect(), Vec::new())
        };
        Ok((
            Prediction { disparity: dl, confidence: cl, probabilities: pl, intermediate: il },
            Prediction { disparity: dr, confidence: cr, probabilities: pr, intermediate: ir },
        ))
    }
}

/// Which views of a stereo pass get the refinement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Views {
    Both,
    Left,
    None,
}

/// A network with its variables, on one device.
#[derive(Debug)]
pub struct Model {
    pub vs: nn::VarStore,
    pub net: SsSMnet,
    /// Whether `predict` runs the refinement (when the network has one); training always does.
    refine_inference: bool,
    /// `predict_images` guided by the matcher's labels of each pair (`guidance`).
    guidance: Option<Guidance>,
    /// Local matching of `predict_images`'s estimate (`matcher::local`).
    local_match: Option<LocalMatchConfig>,
    /// Coarse-to-fine stages that `predict` runs (None: all); training always runs all.
    inference_stages: Option<usize>,
    /// `predict_images` fills the runs that lose their right-view match (`visibility`).
    visibility_fill: bool,
}

impl Model {
    /// Freshly initialised weights (seeded for reproducibility).
    pub fn new(config: &NetConfig, device: Device, seed: i64) -> Result<Self> {
        tch::manual_seed(seed);
        let vs = nn::VarStore::new(device);
        let net = SsSMnet::new(&vs.root(), config)?;
        Ok(Self {
            vs,
            net,
            refine_inference: true,
            guidance: None,
            local_match: None,
            inference_stages: None,
            visibility_fill: false,
        })
    }

    /// Inference with or without the refinement: without it, the volume's estimate upsampled, at
    /// a fraction of the CPU time (the latency/accuracy trade of `model.refinement`).
    pub fn set_inference_refinement(&mut self, on: bool) {
        self.refine_inference = on;
    }

    /// Guided inference in `predict_images` (None: the network alone). It adds the semi-global
    /// matcher's time to each frame's (BENCHMARKS.md).
    pub fn set_guidance(&mut self, guidance: Option<Guidance>) {
        self.guidance = guidance;
    }

    /// Local matching around `predict_images`'s estimate (None: the network's estimate as it is),
    /// on the calling thread's intra-op thread count whatever `threads` says.
    pub fn set_local_match(&mut self, local_match: Option<LocalMatchConfig>) {
        self.local_match = local_match;
    }

    /// Whether `predict_images` fills the runs of its estimate that lose their right-view match
    /// (`visibility::fill_conflicts`, by the census cost) with the background beside them, after
    /// local matching, at confidence 0.
    pub fn set_visibility_fill(&mut self, on: bool) {
        self.visibility_fill = on;
    }

    /// Inference stops after the first `stages` coarse-to-fine stages (None: all of them): the
    /// finest is the costliest, and local matching does its sub-pixel work (BENCHMARKS.md).
    pub fn set_inference_stages(&mut self, stages: Option<usize>) {
        self.inference_stages = stages;
    }

    pub fn config(&self) -> &NetConfig {
        self.net.config()
    }

    pub fn device(&self) -> Device {
        self.vs.device()
    }

    /// Number of trainable values.
    pub fn parameter_count(&self) -> i64 {
        self.vs.trainable_variables().iter().map(|t| t.numel() as i64).sum()
    }

    /// Left-view inference without autograd: the left view's problem alone, half the work of the
    /// two-view pass that training runs.
    pub fn predict(&self, left: &Tensor, right: &Tensor) -> Result<Prediction> {
        self.infer(left, right, None, &mut Laps::off())
    }

    /// `predict` guided by sparse hints (`guidance`): the semi-global matcher's labels of the pair.
    pub fn predict_guided(
        &self,
        left: &Tensor,
        right: &Tensor,
        hints: &ProxyLabels,
        cfg: &GuidanceConfig,
    ) -> Result<Prediction> {
        let hints = hints.to_device(self.device());
        self.infer(left, right, Some((&hints, cfg)), &mut Laps::off())
    }

    /// `predict`, timed module by module (see `profile`).
    pub fn profile(&self, left: &Tensor, right: &Tensor) -> Result<Laps> {
        let mut laps = Laps::on(self.device());
        self.infer(left, right, None, &mut laps)?;
        Ok(laps)
    }

    fn infer(
        &self,
        left: &Tensor,
        right: &Tensor,
        guide: Option<(&ProxyLabels, &GuidanceConfig)>,
        laps: &mut Laps,
    ) -> Result<Prediction> {
        let d = self.device();
        let (left, right) = (left.to_device(d), right.to_device(d));
        let refine = if self.refine_inference { left.size()[0] } else { 0 };
        let stages = self.inference_stages.unwrap_or(usize::MAX);
        let guide = guide.map(|(labels, cfg)| (&labels.left, cfg));
        tch::no_grad(|| self.net.forward_refining(&left, &right, refine, guide, stages, laps))
    }

    /// Both views' predictions without autograd.
    pub fn predict_stereo(&self, left: &Tensor, right: &Tensor) -> Result<(Prediction, Prediction)> {
        let d = self.device();
        tch::no_grad(|| self.net.forward_stereo(&left.to_device(d), &right.to_device(d)))
    }

    /// Copies all weights from a model of the same configuration (the trainer -> inference swap).
    pub fn copy_weights_from(&mut self, other: &Model) -> Result<()> {
        if self.config() != other.config() {
            return Err(Error::Config("cannot copy weights between different configurations".into()));
        }
        self.vs.copy(&other.vs)?;
        Ok(())
    }

    /// A new model of the same configuration, on the same device, with a copy of these weights
    /// (inference settings such as guidance start at their defaults).
    pub fn duplicate(&self) -> Result<Model> {
        let mut copy = Model::new(self.config(), self.device(), 0)?;
        copy.copy_weights_from(self)?;
        Ok(copy)
    }

    /// Both views' predictions without gradient, through the first `stages` coarse-to-fine
    /// stages (None: all) and refined as `refine` says, the views moved to the model's device:
    /// the passes that score weights rather than train them (drift guard, anchor labels, the
    /// novelty gate's loss).
    pub fn predict_stages(
        &self,
        left: &Tensor,
        right: &Tensor,
        refine: Views,
        stages: Option<usize>,
    ) -> Result<(Prediction, Prediction)> {
        let device = self.device();
        let (l, r) = (left.to_device(device), right.to_device(device));
        tch::no_grad(|| self.net.forward_stereo_stages(&l, &r, refine, stages.unwrap_or(usize::MAX), &mut Laps::off()))
    }
}

impl Model {
    /// Left-view disparity (pixels) and confidence maps of an image pair, guided when the model
    /// is (`set_guidance`).
    pub fn predict_images(&self, left: &RgbImage, right: &RgbImage) -> Result<(DisparityMap, DisparityMap)> {
        if (left.width, left.height) != (right.width, right.height) {
            return Err(Error::Input(format!(
                "left is {}x{} but right is {}x{}",
                left.width, left.height, right.width, right.height
            )));
        }
        let (l, r) = (left.to_tensor(), right.to_tensor());
        let p = match &self.guidance {
            Some(g) => {
                let labels = ProxyLabels::from_images(left, right, &labeller_for(&g.matcher, self.config()))?;
                self.predict_guided(&l, &r, &labels, &g.modulation)?
            }
            None => self.predict(&l, &r)?,
        };
        let mut disparity = DisparityMap::from_tensor(&p.disparity)?;
        // As many threads as the network's pass had (the node's `inference_threads`).
        let threads = tch::get_num_threads().max(1) as usize;
        // The pair's census strings, once for local matching and the visibility fill's costs.
        let census = (self.local_match.is_some() || self.visibility_fill)
            .then(|| census::Pair::of(left, right, threads))
            .transpose()?;
        if let (Some(cfg), Some(census)) = (&self.local_match, &census) {
            local::refine_with(census, &mut disparity, &LocalMatchConfig { threads, ..*cfg })?;
        }
        let mut confidence = DisparityMap::from_tensor(&p.confidence)?;
        if let (true, Some(census)) = (self.visibility_fill, &census) {
            let cost = census.cost_at(&disparity.data, visibility::COST_WINDOW_HALF)?;
            // A filled pixel's disparity is its background's, not a match: nothing to be sure of.
            let filled = visibility::fill_conflicts(&mut disparity, &cost)?;
            for (c, _) in confidence.data.iter_mut().zip(filled).filter(|(_, f)| *f) {
                *c = 0.0;
            }
        }
        Ok((disparity, confidence))
    }
}
