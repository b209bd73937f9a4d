//! Feature extraction (section 3.1.1): 3x3 convolutions with a residual (skip) connection every 3
//! layers, weights shared by both views. The first layers downsample by stride 2 (GC-Net works at
//! 1/2); the last layer has no activation so the features are free to take any sign.

use tch::nn::{self, Module};
use tch::Tensor;

use crate::config::FeatureConfig;

fn conv(vs: nn::Path, cin: i64, cout: i64, stride: i64) -> nn::Conv2D {
    nn::conv2d(vs, cin, cout, 3, nn::ConvConfig { stride, padding: 1, ..Default::default() })
}

/// Three 3x3 convolutions with a skip connection around them.
#[derive(Debug)]
struct ResidualGroup {
    convs: [nn::Conv2D; 3],
}

impl ResidualGroup {
    fn new(vs: nn::Path, c: i64) -> Self {
        Self { convs: [conv(&vs / "0", c, c, 1), conv(&vs / "1", c, c, 1), conv(&vs / "2", c, c, 1)] }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let y = self.convs[0].forward(x).leaky_relu();
        let y = self.convs[1].forward(&y).leaky_relu();
        (self.convs[2].forward(&y) + x).leaky_relu()
    }
}

/// The shared 2D feature extractor f(I) -> [B, channels, H / downsample, W / downsample].
#[derive(Debug)]
pub struct FeatureExtractor {
    stem: Vec<nn::Conv2D>,
    groups: Vec<ResidualGroup>,
    plain: Vec<nn::Conv2D>,
    last: nn::Conv2D,
}

impl FeatureExtractor {
    /// Layer budget: `log2(downsample)` stride-2 convolutions (at least one stem convolution), then
    /// as many residual groups of 3 as fit, plain convolutions for the remainder, and a final one.
    pub fn new(vs: &nn::Path, cfg: &FeatureConfig) -> Self {
        let c = cfg.channels;
        let n_down = (cfg.downsample.trailing_zeros() as usize).max(1);
        let stride = |i: usize| if i < cfg.downsample.trailing_zeros() as usize { 2 } else { 1 };
        let stem = (0..n_down)
            .map(|i| conv(vs / "stem" / i, if i == 0 { 3 } else { c }, c, stride(i)))
            .collect();
        let rest = cfg.conv_layers.saturating_sub(n_down + 1);
        let groups = (0..rest / 3).map(|i| ResidualGroup::new(vs / "res" / i, c)).collect();
        let plain = (0..rest % 3).map(|i| conv(vs / "plain" / i, c, c, 1)).collect();
        let last = conv(vs / "last", c, c, 1);
        Self { stem, groups, plain, last }
    }

    pub fn forward(&self, image: &Tensor) -> Tensor {
        let mut x = image.shallow_clone();
        for c in &self.stem {
            x = c.forward(&x).leaky_relu();
        }
        for g in &self.groups {
            x = g.forward(&x);
        }
        for c in &self.plain {
            x = c.forward(&x).leaky_relu();
        }
        self.last.forward(&x)
    }
}
