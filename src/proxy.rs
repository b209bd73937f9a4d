//! Proxy labels for the loss (MAD++, Poggi et al., TPAMI 2021): the semi-global matcher's confident
//! disparities of a training pair, for both views, as tensors the trainer crops and batches with
//! the images. NaN marks a pixel without a label.

use tch::{Kind, Tensor};

use crate::config::NetConfig;
use crate::error::Result;
use crate::image_io::{DisparityMap, RgbImage};
use crate::matcher::{self, SgmConfig};

/// Left- and right-view labels, each [B, 1, H, W] (pixels; NaN where the matcher is not confident).
#[derive(Debug)]
pub struct ProxyLabels {
    pub left: Tensor,
    pub right: Tensor,
}

/// `matcher` with its disparity range capped at what `net` can output: labels beyond it could
/// never be matched by the network, only pull it to its limit.
pub fn labeller_for(matcher: &SgmConfig, net: &NetConfig) -> SgmConfig {
    SgmConfig { levels: matcher.levels.min(net.output_max_disparity() as usize + 1), ..matcher.clone() }
}

fn to_tensor(map: &DisparityMap) -> Tensor {
    Tensor::from_slice(&map.data).view([1, 1, map.height as i64, map.width as i64])
}

impl ProxyLabels {
    /// Labels a pair of [1, 3, H, W] images in [0, 1].
    pub fn compute(left: &Tensor, right: &Tensor, cfg: &SgmConfig) -> Result<Self> {
        let cpu = tch::Device::Cpu;
        let (l, r) = (RgbImage::from_tensor(&left.to_device(cpu))?, RgbImage::from_tensor(&right.to_device(cpu))?);
        Self::from_images(&l, &r, cfg)
    }

    pub fn from_images(left: &RgbImage, right: &RgbImage, cfg: &SgmConfig) -> Result<Self> {
        let p = matcher::match_pair(left, right, cfg)?;
        Ok(Self { left: to_tensor(&p.left), right: to_tensor(&p.right) })
    }

    /// No label anywhere: the proxy term is zero for such a frame.
    pub fn none(batch: i64, height: i64, width: i64) -> Self {
        let t = Tensor::full([batch, 1, height, width], f64::NAN, (Kind::Float, tch::Device::Cpu));
        Self { left: t.copy(), right: t }
    }

    /// The same window of both views' labels.
    pub fn crop(&self, y: i64, x: i64, height: i64, width: i64) -> Self {
        let c = |t: &Tensor| t.narrow(2, y, height).narrow(3, x, width);
        Self { left: c(&self.left), right: c(&self.right) }
    }

    pub fn cat(items: &[Self]) -> Self {
        let (l, r): (Vec<_>, Vec<_>) = items.iter().map(|p| (p.left.shallow_clone(), p.right.shallow_clone())).unzip();
        Self { left: Tensor::cat(&l, 0), right: Tensor::cat(&r, 0) }
    }

    pub fn to_device(&self, device: tch::Device) -> Self {
        Self { left: self.left.to_device(device), right: self.right.to_device(device) }
    }

    pub fn bytes(&self) -> usize {
        (self.left.numel() + self.right.numel()) * 4
    }

    /// Fraction of left-view pixels with a label.
    pub fn density(&self) -> f64 {
        self.left.isfinite().to_kind(Kind::Float).mean(Kind::Float).double_value(&[])
    }
}
