//! Anchor labels (not in the paper): the initial weights' own disparities at the pixels that the
//! matcher leaves unlabelled. Adaptation fits the labelled pixels; measured on the dev scenes
//! (`sssmnet eval --adapt-steps`, its `guard.ground_truth_split`), it improves them on every scene
//! and, through what the network shares between neighbouring pixels, can lose more than that on
//! the unlabelled ones (occlusions, no texture), where no signal says what is right. The anchor
//! term holds those pixels near where the weights adaptation started from.

use tch::Tensor;

use crate::error::Result;
use crate::model::{Model, Views};
use crate::proxy::ProxyLabels;

/// The disparities of `initial` through its first `stages` stages (None: all) for both views of a
/// batch [B, 3, H, W], NaN wherever `proxy` has a label (there the proxy term holds the pixel).
pub fn anchor_labels(
    initial: &Model,
    left: &Tensor,
    right: &Tensor,
    proxy: Option<&ProxyLabels>,
    stages: Option<usize>,
) -> Result<ProxyLabels> {
    let device = initial.device();
    let (pl, pr) = initial.predict_stages(left, right, Views::Both, stages)?;
    let unlabelled = |d: &Tensor, labels: Option<&Tensor>| match labels {
        Some(p) => d.where_self(&p.to_device(device).isnan(), &d.full_like(f64::NAN)),
        None => d.shallow_clone(),
    };
    let (mut l, mut r) = (unlabelled(&pl.disparity, proxy.map(|p| &p.left)), unlabelled(&pr.disparity, proxy.map(|p| &p.right)));
    // Experiment: anchored only where the mean |horizontal gradient| over 9x9 is below SSSMNET_ANCHOR_FLAT.
    if let Ok(t) = std::env::var("SSSMNET_ANCHOR_FLAT") {
        let t: f64 = t.parse().unwrap();
        let flat = |img: &Tensor| {
            let g = img.to_device(device).mean_dim(&[1i64][..], true, tch::Kind::Float);
            let dx = (g.narrow(3, 1, g.size()[3] - 1) - g.narrow(3, 0, g.size()[3] - 1)).abs();
            let dx = Tensor::cat(&[dx.shallow_clone(), dx.narrow(3, dx.size()[3] - 1, 1)], 3);
            dx.avg_pool2d([9, 9], [1, 1], [4, 4], false, false, None::<i64>).lt(t)
        };
        l = l.where_self(&flat(left), &l.full_like(f64::NAN));
        r = r.where_self(&flat(right), &r.full_like(f64::NAN));
    }
    Ok(ProxyLabels { left: l, right: r })
}
