//! Disparity refinement at (or near) input resolution. Not in the paper, whose network stops at the
//! soft argmin of the volume; with the `fast` preset's 1/8-resolution volume that estimate cannot
//! place an edge or a slanted surface to the pixel. A small 2D network sees the reference image, the
//! upsampled disparity and the photometric errors around it, |I_ref - I_tgt(u - d - k)| for a few
//! offsets k (a local cost volume at full resolution), and adds a residual to the disparity
//! (StereoNet's edge-aware refinement, with iResNet's error input widened to neighbouring offsets).
//! Dilated 3x3 convolutions give it a receptive field of a few tens of pixels at little cost; the
//! output layer starts at zero so a new refinement begins as the identity.

use tch::nn::{self, Module};
use tch::Tensor;

use crate::config::RefinementConfig;
use crate::dilated;
use crate::losses::downscale;
use crate::warp::{warp, Lookup};

/// Disparities enter the network divided by this, to be of the order of the other inputs.
const DISPARITY_SCALE: f64 = 32.0;

/// Offsets (pixels, at the refinement's resolution) of the local matching errors: the bilinear
/// upsampling of a 1/8 volume leaves errors of a few pixels, which these let the network see.
const OFFSETS: [f64; 7] = [-4.0, -2.0, -1.0, 0.0, 1.0, 2.0, 4.0];

#[derive(Debug)]
pub struct Refinement {
    downsample: i64,
    input: nn::Conv2D,
    /// Each block's weights and dilation.
    blocks: Vec<(nn::Conv2D, i64)>,
    output: nn::Conv2D,
}

impl Refinement {
    /// `None` when the configuration disables refinement (`channels == 0`).
    pub fn new(vs: &nn::Path, cfg: &RefinementConfig) -> Option<Self> {
        if cfg.channels == 0 {
            return None;
        }
        let c = cfg.channels;
        // Inputs: reference image (3), one matching error per offset, disparity (1).
        let input = dilated::weights(vs / "input", 4 + OFFSETS.len() as i64, c);
        let blocks =
            cfg.dilations.iter().enumerate().map(|(i, &d)| (dilated::weights(vs / "block" / i, c, c), d)).collect();
        let zero = nn::ConvConfig { padding: 1, ws_init: nn::Init::Const(0.0), ..Default::default() };
        let output = nn::conv2d(vs / "output", c, 1, 3, zero);
        Some(Self { downsample: cfg.downsample, input, blocks, output })
    }

    /// Refined disparity [B, 1, H, W] (pixels, u - d lookup) of `reference` in `target`, both
    /// standardised images [B, 3, H, W], from `disparity` [B, 1, H, W].
    pub fn forward(&self, reference: &Tensor, target: &Tensor, disparity: &Tensor) -> Tensor {
        let s = self.downsample;
        let (h, w) = (disparity.size()[2], disparity.size()[3]);
        let (reference, target) = (downscale(reference, s), downscale(target, s));
        let d = downscale(disparity, s) / s as f64;
        // The errors are observations, not a path for gradients into the coarse estimate.
        let base = d.detach();
        let mut inputs = vec![reference.shallow_clone()];
        for k in OFFSETS {
            let (warped, _) = warp(&target, &(&base + k), Lookup::Left);
            inputs.push((&reference - warped).abs().mean_dim([1i64].as_slice(), true, tch::Kind::Float));
        }
        inputs.push(&d / DISPARITY_SCALE);
        let x = Tensor::cat(&inputs, 1);
        let mut x = self.input.forward(&x).leaky_relu();
        for (block, d) in &self.blocks {
            x = (dilated::conv3x3(block, &x, *d) + &x).leaky_relu();
        }
        let refined = (d + self.output.forward(&x) * DISPARITY_SCALE).relu();
        if s == 1 {
            refined
        } else {
            refined.upsample_bilinear2d([h, w], false, None, None) * s as f64
        }
    }
}
