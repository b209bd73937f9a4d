//! Res-TDM, the residually connected top-down module (section 3.1.3): a bottom-up path of 3x3x3
//! stride-2 convolutions C_i, a residual module R_i (two 3x3x3 stride-1 convolutions) at every
//! scale, and a mirrored top-down path of 3x3x3 deconvolutions DC_i whose outputs are summed with
//! R_i of the same scale. The result is one matching cost per (d, v, u).

use tch::nn::{self, Module};
use tch::{Device, Kind, Tensor};

use crate::config::RegularizerConfig;
use crate::features::norm;

/// A 3x3x3 convolution with padding 1. On CPU it calls oneDNN directly: for a batch of one
/// volume PyTorch's size heuristic picks its `slow_conv3d` kernel instead, an order of magnitude
/// slower on the volume's input layer (BENCHMARKS.md, "Speed"), and inference runs a batch of one.
/// For larger batches the heuristic already picks oneDNN, so this changes nothing there.
fn conv3d(conv: &nn::Conv3D, x: &Tensor, stride: i64) -> Tensor {
    let direct = x.device() == Device::Cpu && x.kind() == Kind::Float && tch::utils::has_mkldnn();
    if direct {
        x.mkldnn_convolution(&conv.ws, conv.bs.as_ref(), [1, 1, 1], [stride; 3], [1, 1, 1], 1)
    } else {
        x.conv3d(&conv.ws, conv.bs.as_ref(), [stride; 3], [1, 1, 1], [1, 1, 1], 1)
    }
}

/// 3x3x3 convolution followed by group normalisation (see `features::norm`).
#[derive(Debug)]
struct Conv3 {
    conv: nn::Conv3D,
    stride: i64,
    norm: nn::GroupNorm,
}

impl Conv3 {
    fn new(vs: nn::Path, cin: i64, cout: i64, stride: i64) -> Self {
        let cfg = nn::ConvConfig { stride, padding: 1, bias: false, ..Default::default() };
        Self { conv: nn::conv3d(&vs / "conv", cin, cout, 3, cfg), stride, norm: norm(&vs / "norm", cout) }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        self.norm.forward(&conv3d(&self.conv, x, self.stride))
    }
}

/// Deconvolution DC_i followed by group normalisation.
#[derive(Debug)]
struct Deconv3 {
    conv: nn::ConvTranspose3D,
    norm: nn::GroupNorm,
}

/// R_i: two stride-1 3D convolutions with an identity skip.
#[derive(Debug)]
struct Residual {
    a: Conv3,
    b: Conv3,
}

impl Residual {
    fn new(vs: nn::Path, c: i64) -> Self {
        Self { a: Conv3::new(&vs / "a", c, c, 1), b: Conv3::new(&vs / "b", c, c, 1) }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        (self.b.forward(&self.a.forward(x).leaky_relu()) + x).leaky_relu()
    }
}

#[derive(Debug)]
pub struct ResTdm {
    input: Conv3,
    down: Vec<Conv3>,
    residual: Vec<Residual>,
    up: Vec<Deconv3>,
    output: nn::Conv3D,
}

impl ResTdm {
    /// `in_channels` is 2F, the concatenated feature size of the volume.
    pub fn new(vs: &nn::Path, in_channels: i64, cfg: &RegularizerConfig) -> Self {
        let c = cfg.channels;
        let levels = cfg.down_levels;
        let deconv = nn::ConvTransposeConfigND::<i64> {
            stride: 2,
            padding: 1,
            output_padding: 1,
            bias: false,
            ..Default::default()
        };
        Self {
            input: Conv3::new(vs / "input", in_channels, c, 1),
            down: (0..levels).map(|i| Conv3::new(vs / "down" / i, c, c, 2)).collect(),
            residual: (0..=levels).map(|i| Residual::new(vs / "res" / i, c)).collect(),
            up: (0..levels)
                .map(|i| Deconv3 {
                    conv: nn::conv_transpose3d(vs / "up" / i / "conv", c, c, 3, deconv),
                    norm: norm(vs / "up" / i / "norm", c),
                })
                .collect(),
            // Near-zero initial weights: the first softmax is almost uniform, so soft argmin starts
            // mid-range with gradients reaching every level instead of saturating on one of them
            // (exactly zero would also block every gradient to the layers before it).
            output: nn::conv3d(
                vs / "output",
                c,
                1,
                3,
                nn::ConvConfig {
                    padding: 1,
                    ws_init: nn::Init::Randn { mean: 0.0, stdev: 1e-3 },
                    ..Default::default()
                },
            ),
        }
    }

    /// [B, 2F, D, H, W] -> cost [B, D, H, W]. D, H and W must be divisible by 2^down_levels.
    pub fn forward(&self, volume: &Tensor) -> Tensor {
        let mut x = self.input.forward(volume).leaky_relu();
        let mut skips = Vec::with_capacity(self.down.len() + 1);
        for c in &self.down {
            skips.push(x.shallow_clone());
            x = c.forward(&x).leaky_relu();
        }
        let mut y = self.residual[self.down.len()].forward(&x);
        for (i, dc) in self.up.iter().enumerate().rev() {
            y = dc.norm.forward(&dc.conv.forward(&y)).leaky_relu() + self.residual[i].forward(&skips[i]);
        }
        conv3d(&self.output, &y, 1).squeeze_dim(1)
    }
}
