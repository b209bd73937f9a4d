//! A coarse-to-fine residual stage (not in the paper; HITNet, Tankovich et al. 2021; AnyNet, Wang
//! et al. 2019; StereoNet, Khamis et al. 2018). The volume's estimate is coarse; each stage takes
//! the previous estimate up to its own resolution and corrects it from a local cost volume: the
//! correlation of the reference features with the target features warped by the estimate plus a
//! few pixels either way, <f_ref(u), f_tgt(u - d(u) - k)> for k = -r..r. Only 2D convolutions, on
//! 2r + 1 matching channels instead of a full volume, so a stage at 1/2 resolution costs a small
//! fraction of a 3D regulariser there. The output layer starts at zero: a new stage begins as the
//! identity (a bilinear upsampling of the estimate).

use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use crate::config::StageConfig;
use crate::dilated;

/// Disparities enter the convolutions divided by this, to be of the order of the other inputs.
const DISPARITY_SCALE: f64 = 16.0;

#[derive(Debug)]
pub struct ResidualStage {
    downsample: i64,
    radius: i64,
    input: nn::Conv2D,
    /// Each block's weights and dilation.
    blocks: Vec<(nn::Conv2D, i64)>,
    output: nn::Conv2D,
}

impl ResidualStage {
    /// `features`: channels of the reference/target features at this stage's resolution.
    pub fn new(vs: &nn::Path, features: i64, cfg: &StageConfig) -> Self {
        let c = cfg.channels;
        // Inputs: reference features, one correlation per offset, disparity.
        let input = dilated::weights(vs / "input", features + 2 * cfg.radius + 1 + 1, c);
        let blocks =
            cfg.dilations.iter().enumerate().map(|(i, &d)| (dilated::weights(vs / "block" / i, c, c), d)).collect();
        let zero = nn::ConvConfig { padding: 1, ws_init: nn::Init::Const(0.0), ..Default::default() };
        let output = nn::conv2d(vs / "output", c, 1, 3, zero);
        Self { downsample: cfg.downsample, radius: cfg.radius, input, blocks, output }
    }

    pub fn downsample(&self) -> i64 {
        self.downsample
    }

    /// The local cost volume: [B, 2r + 1, H, W] correlations (mean over channels) around `d`
    /// (pixels at the features' resolution, u - d lookup), as `warp` would sample them (bilinear,
    /// border padding). The offsets are whole pixels, so all 2r + 1 lookups share one fractional
    /// part a: with x = u - d = i + a, f(x - k) = (1 - a) f[i - k] + a f[i - k + 1]. The
    /// correlations with the 2r + 2 whole-pixel taps f[i + m] are gathered once and blended,
    /// instead of 2r + 1 bilinear warps of every channel (a third of a 1/2 stage's time).
    pub fn local_volume(reference: &Tensor, target: &Tensor, d: &Tensor, radius: i64) -> Tensor {
        let (b, c, h, w) = reference.size4().expect("local_volume: features must be [B, C, H, W]");
        let u = Tensor::arange(w, (Kind::Float, d.device())).view([1, 1, 1, w]);
        let x = u - d;
        let i = x.floor();
        let a = &x - &i;
        let i = i.clamp(-(radius + 1) as f64, (w + radius) as f64).to_kind(Kind::Int64);
        let taps: Vec<Tensor> = (-radius..=radius + 1)
            .map(|m| {
                let index = (&i + m).clamp(0, w - 1).expand([b, c, h, w], false);
                (reference * target.gather(3, &index, false)).mean_dim([1i64].as_slice(), true, Kind::Float)
            })
            .collect();
        let tap = |m: i64| &taps[(m + radius) as usize];
        let slices: Vec<Tensor> = (-radius..=radius).map(|k| tap(-k) * (1.0 - &a) + tap(1 - k) * &a).collect();
        Tensor::cat(&slices, 1)
    }

    /// Refined disparity [B, 1, H, W] in input pixels at this stage's resolution (the size of
    /// `reference`/`target` [B, C, H, W]) from a coarser estimate `coarse` [B, 1, h, w], also in
    /// input pixels.
    pub fn forward(&self, reference: &Tensor, target: &Tensor, coarse: &Tensor) -> Tensor {
        let (h, w) = (reference.size()[2], reference.size()[3]);
        let s = self.downsample as f64;
        let d = coarse.upsample_bilinear2d([h, w], false, None, None) / s;
        // The matching scores are observations of where to move, not a path for gradients into
        // the estimate they were sampled around; the estimate itself is refined through the sum.
        let volume = Self::local_volume(reference, target, &d.detach(), self.radius);
        let x = Tensor::cat(&[reference.shallow_clone(), volume, &d / DISPARITY_SCALE], 1);
        let mut x = self.input.forward(&x).leaky_relu();
        for (block, d) in &self.blocks {
            x = (dilated::conv3x3(block, &x, *d) + &x).leaky_relu();
        }
        (d + self.output.forward(&x)).relu() * s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::warp::{warp, Lookup};
    use tch::Device;

    /// The definition: one bilinear warp of the target per offset.
    fn by_warping(reference: &Tensor, target: &Tensor, d: &Tensor, radius: i64) -> Tensor {
        let slices: Vec<Tensor> = (-radius..=radius)
            .map(|k| {
                let (warped, _) = warp(target, &(d + k as f64), Lookup::Left);
                (reference * warped).mean_dim([1i64].as_slice(), true, Kind::Float)
            })
            .collect();
        Tensor::cat(&slices, 1)
    }

    #[test]
    fn local_volume_is_the_bilinear_warp_at_each_offset() {
        tch::manual_seed(3);
        let o = (Kind::Float, Device::Cpu);
        let (reference, target) = (Tensor::randn([2, 5, 6, 17], o), Tensor::randn([2, 5, 6, 17], o));
        // Disparities inside and beyond both borders, whole and fractional.
        let d = Tensor::rand([2, 1, 6, 17], o) * 24.0 - 4.0;
        let d = Tensor::cat(&[d.narrow(3, 0, 15), Tensor::full([2, 1, 6, 2], 3.0, o)], 3);
        let fast = ResidualStage::local_volume(&reference, &target, &d, 2);
        let slow = by_warping(&reference, &target, &d, 2);
        assert_eq!(fast.size(), [2, 5, 6, 17]);
        let diff = (&fast - &slow).abs().max().double_value(&[]);
        assert!(diff < 1e-4, "largest difference {diff}");
    }
}
