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
    Ok(ProxyLabels {
        left: unlabelled(&pl.disparity, proxy.map(|p| &p.left)),
        right: unlabelled(&pr.disparity, proxy.map(|p| &p.right)),
    })
}
