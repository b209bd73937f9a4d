//! Res-TDM, the residually connected top-down module (section 3.1.3): a bottom-up path of 3x3x3
//! stride-2 convolutions C_i, a residual module R_i (two 3x3x3 stride-1 convolutions) at every
//! scale, and a mirrored top-down path of 3x3x3 deconvolutions DC_i whose outputs are summed with
//! R_i of the same scale. The result is one matching cost per (d, v, u).

use tch::nn::{self, Module};
use tch::Tensor;

use crate::config::RegularizerConfig;

fn conv3(vs: nn::Path, cin: i64, cout: i64, stride: i64) -> nn::Conv3D {
    nn::conv3d(vs, cin, cout, 3, nn::ConvConfig { stride, padding: 1, ..Default::default() })
}

/// R_i: two stride-1 3D convolutions with an identity skip.
#[derive(Debug)]
struct Residual {
    a: nn::Conv3D,
    b: nn::Conv3D,
}

impl Residual {
    fn new(vs: nn::Path, c: i64) -> Self {
        Self { a: conv3(&vs / "a", c, c, 1), b: conv3(&vs / "b", c, c, 1) }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        (self.b.forward(&self.a.forward(x).leaky_relu()) + x).leaky_relu()
    }
}

#[derive(Debug)]
pub struct ResTdm {
    input: nn::Conv3D,
    down: Vec<nn::Conv3D>,
    residual: Vec<Residual>,
    up: Vec<nn::ConvTranspose3D>,
    output: nn::Conv3D,
}

impl ResTdm {
    /// `in_channels` is 2F, the concatenated feature size of the volume.
    pub fn new(vs: &nn::Path, in_channels: i64, cfg: &RegularizerConfig) -> Self {
        let c = cfg.channels;
        let levels = cfg.down_levels;
        let deconv = nn::ConvTransposeConfigND::<i64> { stride: 2, padding: 1, output_padding: 1, ..Default::default() };
        Self {
            input: conv3(vs / "input", in_channels, c, 1),
            down: (0..levels).map(|i| conv3(vs / "down" / i, c, c, 2)).collect(),
            residual: (0..=levels).map(|i| Residual::new(vs / "res" / i, c)).collect(),
            up: (0..levels).map(|i| nn::conv_transpose3d(vs / "up" / i, c, c, 3, deconv)).collect(),
            // Near-zero initial weights: the first softmax is almost uniform, so soft argmin starts
            // mid-range with gradients reaching every level instead of saturating on one of them
            // (exactly zero would also block every gradient to the layers before it).
            output: nn::conv3d(
                vs / "output",
                c,
                1,
                3,
                nn::ConvConfig { padding: 1, ws_init: nn::Init::Randn { mean: 0.0, stdev: 1e-3 }, ..Default::default() },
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
            y = dc.forward(&y).leaky_relu() + self.residual[i].forward(&skips[i]);
        }
        self.output.forward(&y).squeeze_dim(1)
    }
}
