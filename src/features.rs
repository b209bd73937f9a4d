//! Feature extraction (section 3.1.1): 3x3 convolutions with a residual (skip) connection every 3
//! layers, weights shared by both views. The first layers downsample by stride 2 (GC-Net works at
//! 1/2); the last layer has no activation so the features are free to take any sign.

use tch::nn::{self, Module};
use tch::Tensor;

use crate::config::FeatureConfig;

fn conv(vs: nn::Path, cin: i64, cout: i64, stride: i64) -> nn::Conv2D {
    nn::conv2d(vs, cin, cout, 3, nn::ConvConfig { stride, padding: 1, bias: false, ..Default::default() })
}

/// Group normalisation after each convolution: independent of the batch size (online learning
/// trains on batches of one or two), and it keeps activations in range, without which training
/// from scratch settles on one constant disparity before it learns to match.
pub(crate) fn norm(vs: nn::Path, c: i64) -> nn::GroupNorm {
    let groups = if c % 4 == 0 { 4 } else { 1 };
    nn::group_norm(vs, groups, c, Default::default())
}

/// conv -> group norm -> leaky ReLU.
#[derive(Debug)]
struct Unit {
    conv: nn::Conv2D,
    norm: nn::GroupNorm,
}

impl Unit {
    fn new(vs: nn::Path, cin: i64, cout: i64, stride: i64) -> Self {
        Self { conv: conv(&vs / "conv", cin, cout, stride), norm: norm(&vs / "norm", cout) }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        self.norm.forward(&self.conv.forward(x)).leaky_relu()
    }

    /// Without the activation (before a residual sum).
    fn forward_linear(&self, x: &Tensor) -> Tensor {
        self.norm.forward(&self.conv.forward(x))
    }
}

/// Three 3x3 convolutions with a skip connection around them.
#[derive(Debug)]
struct ResidualGroup {
    units: [Unit; 3],
}

impl ResidualGroup {
    fn new(vs: nn::Path, c: i64) -> Self {
        Self { units: [Unit::new(&vs / "0", c, c, 1), Unit::new(&vs / "1", c, c, 1), Unit::new(&vs / "2", c, c, 1)] }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let y = self.units[0].forward(x);
        let y = self.units[1].forward(&y);
        (self.units[2].forward_linear(&y) + x).leaky_relu()
    }
}

/// The shared 2D feature extractor f(I) -> [B, channels, H / downsample, W / downsample].
#[derive(Debug)]
pub struct FeatureExtractor {
    stem: Vec<Unit>,
    groups: Vec<ResidualGroup>,
    plain: Vec<Unit>,
    last: nn::Conv2D,
}

impl FeatureExtractor {
    /// Layer budget: `log2(downsample)` stride-2 convolutions (at least one stem convolution), then
    /// as many residual groups of 3 as fit, plain convolutions for the remainder, and a final one.
    pub fn new(vs: &nn::Path, cfg: &FeatureConfig) -> Self {
        let c = cfg.channels;
        let n_down = (cfg.downsample.trailing_zeros() as usize).max(1);
        let stride = |i: usize| if i < cfg.downsample.trailing_zeros() as usize { 2 } else { 1 };
        let stem = (0..n_down).map(|i| Unit::new(vs / "stem" / i, if i == 0 { 3 } else { c }, c, stride(i))).collect();
        let rest = cfg.conv_layers.saturating_sub(n_down + 1);
        let groups = (0..rest / 3).map(|i| ResidualGroup::new(vs / "res" / i, c)).collect();
        let plain = (0..rest % 3).map(|i| Unit::new(vs / "plain" / i, c, c, 1)).collect();
        let last = nn::conv2d(vs / "last", c, c, 3, nn::ConvConfig { padding: 1, ..Default::default() });
        Self { stem, groups, plain, last }
    }

    pub fn forward(&self, image: &Tensor) -> Tensor {
        self.forward_pyramid(image).pop().expect("at least the final features")
    }

    /// The outputs of the stride-2 stem, finest first (1/2, 1/4, ...: the features of the
    /// coarse-to-fine stages), then the final features at 1/downsample.
    pub fn forward_pyramid(&self, image: &Tensor) -> Vec<Tensor> {
        let mut levels = Vec::with_capacity(self.stem.len() + 1);
        let mut x = image.shallow_clone();
        for u in &self.stem {
            x = u.forward(&x);
            levels.push(x.shallow_clone());
        }
        for g in &self.groups {
            x = g.forward(&x);
        }
        for u in &self.plain {
            x = u.forward(&x);
        }
        levels.push(self.last.forward(&x));
        levels
    }
}
