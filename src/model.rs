//! SsSMnet (section 3.1): shared feature extraction, cross feature volume, Res-TDM regularisation,
//! soft argmin, upsampling to the input size, then (our addition, `refinement`) a residual
//! refinement at input resolution.
//!
//! Both directions come out of one batched pass: the right-view problem is the left-view problem on
//! mirrored images (flip both views horizontally and swap them), so
//! d_R = flip(f(flip(I_R), flip(I_L))). Batching the two also keeps PyTorch's CPU conv3d on its fast
//! oneDNN path, which a batch of one small volume falls off.

use tch::nn;
use tch::{Device, Kind, Tensor};

use crate::config::{NetConfig, VolumeMode};
use crate::cost_volume;
use crate::error::{Error, Result};
use crate::features::FeatureExtractor;
use crate::image_io::{DisparityMap, RgbImage};
use crate::refinement::Refinement;
use crate::regularizer::ResTdm;
use crate::soft_argmin;
use crate::stage::ResidualStage;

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
        let std = image.std_dim(dims.as_slice(), false, true);
        (image - mean) / (std + 1e-3)
    }

    /// Left-view disparity for left/right images [B, 3, H, W] in [0, 1].
    pub fn forward(&self, left: &Tensor, right: &Tensor) -> Result<Prediction> {
        self.forward_refining(left, right, left.size()[0])
    }

    /// `forward`, with the refinement applied to the first `refine` items of the batch only (the
    /// others keep the volume's estimate): inference needs the left view refined, not the right.
    fn forward_refining(&self, left: &Tensor, right: &Tensor, refine: i64) -> Result<Prediction> {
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
        let both = Tensor::cat(&[pad(&Self::normalize(left)), pad(&Self::normalize(right))], 0);
        let pyramid = self.features.forward_pyramid(&both);
        let feats = pyramid.last().expect("final features");
        let (f_left, f_right) = (feats.narrow(0, 0, b), feats.narrow(0, b, b));
        let levels = self.config.volume_disparities();
        let volume = if self.config.volume.mode == VolumeMode::ConcatCorr {
            cost_volume::left_right_with_correlation(&f_left, &f_right, levels)
        } else {
            cost_volume::left_right(&f_left, &f_right, levels)
        };
        let cost = self.regularizer.forward(&volume);
        let prob = soft_argmin::probabilities(&cost);
        let disp_levels = soft_argmin::expectation(&prob);
        let conf = soft_argmin::confidence(&prob, &disp_levels);
        let factor = self.config.feature.downsample as f64;
        let crop = |t: Tensor| t.narrow(2, 0, h).narrow(3, 0, w);
        let coarse = disp_levels * factor;
        let n = refine.clamp(0, b);
        let mut intermediate = Vec::new();
        let mut disparity = upsample_to(&coarse, hp, wp);
        if !self.stages.is_empty() && n > 0 {
            // Stage features: the stem's output at the stage's resolution (1/2 is level 0).
            let mut estimate = coarse.narrow(0, 0, n);
            for stage in &self.stages {
                intermediate.push(crop(upsample_to(&estimate, hp, wp)));
                let level = &pyramid[stage.downsample().trailing_zeros() as usize - 1];
                estimate = stage.forward(&level.narrow(0, 0, n), &level.narrow(0, b, n), &estimate);
            }
            let refined = upsample_to(&estimate, hp, wp);
            disparity = if n == b { refined } else { Tensor::cat(&[refined, disparity.narrow(0, n, b - n)], 0) };
        }
        if let Some(r) = self.refinement.as_ref().filter(|_| n > 0) {
            let refined = r.forward(&both.narrow(0, 0, n), &both.narrow(0, b, n), &disparity.narrow(0, 0, n));
            disparity = if n == b { refined } else { Tensor::cat(&[refined, disparity.narrow(0, n, b - n)], 0) };
        }
        Ok(Prediction {
            disparity: crop(disparity),
            confidence: crop(upsample_to(&conf, hp, wp)),
            probabilities: prob,
            intermediate,
        })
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
        let b = left.size()[0];
        let refs = Tensor::cat(&[left.shallow_clone(), right.flip([3])], 0);
        let targets = Tensor::cat(&[right.shallow_clone(), left.flip([3])], 0);
        let n = match refine {
            Views::Both => 2 * b,
            Views::Left => b,
            Views::None => 0,
        };
        let p = self.forward_refining(&refs, &targets, n)?;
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
}

impl Model {
    /// Freshly initialised weights (seeded for reproducibility).
    pub fn new(config: &NetConfig, device: Device, seed: i64) -> Result<Self> {
        tch::manual_seed(seed);
        let vs = nn::VarStore::new(device);
        let net = SsSMnet::new(&vs.root(), config)?;
        Ok(Self { vs, net, refine_inference: true })
    }

    /// Inference with or without the refinement: without it, the volume's estimate upsampled, at
    /// a fraction of the CPU time (the latency/accuracy trade of `model.refinement`).
    pub fn set_inference_refinement(&mut self, on: bool) {
        self.refine_inference = on;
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

    /// Left-view inference without autograd. It runs the batched two-view pass: on CPU that is
    /// faster than the left view alone (a batch of one small volume leaves oneDNN's conv3d path).
    pub fn predict(&self, left: &Tensor, right: &Tensor) -> Result<Prediction> {
        let d = self.device();
        let views = if self.refine_inference { Views::Left } else { Views::None };
        tch::no_grad(|| self.net.forward_stereo_refining(&left.to_device(d), &right.to_device(d), views)).map(|p| p.0)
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
}

impl Model {
    /// Left-view disparity (pixels) and confidence maps of an image pair.
    pub fn predict_images(&self, left: &RgbImage, right: &RgbImage) -> Result<(DisparityMap, DisparityMap)> {
        if (left.width, left.height) != (right.width, right.height) {
            return Err(Error::Input(format!(
                "left is {}x{} but right is {}x{}",
                left.width, left.height, right.width, right.height
            )));
        }
        let p = self.predict(&left.to_tensor(), &right.to_tensor())?;
        Ok((DisparityMap::from_tensor(&p.disparity)?, DisparityMap::from_tensor(&p.confidence)?))
    }
}
