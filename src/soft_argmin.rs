//! Soft argmin over the disparity dimension (section 3.1.4, equation 4):
//! d_hat = sum_d d * softmax(-c)_d, which is differentiable, unlike a hard argmin.

use tch::{Kind, Tensor};

/// Probabilities softmax(-c) over dimension 1 of a cost [B, D, H, W].
pub fn probabilities(cost: &Tensor) -> Tensor {
    (-cost).softmax(1, Kind::Float)
}

/// Expected disparity [B, 1, H, W] under `probabilities(cost)`, in volume units (levels).
pub fn soft_argmin(cost: &Tensor) -> Tensor {
    expectation(&probabilities(cost))
}

pub fn expectation(prob: &Tensor) -> Tensor {
    let d = prob.size()[1];
    let levels = Tensor::arange(d, (Kind::Float, prob.device())).view([1, d, 1, 1]);
    (prob * levels).sum_dim_intlist([1i64].as_slice(), true, Kind::Float)
}

/// Confidence in [0, 1]: the probability mass within one level of the expected disparity. A sharp,
/// unimodal distribution gives ~1; a flat or multi-modal one (textureless, occluded) gives a low value.
pub fn confidence(prob: &Tensor, disparity_levels: &Tensor) -> Tensor {
    let d = prob.size()[1];
    let levels = Tensor::arange(d, (Kind::Float, prob.device())).view([1, d, 1, 1]);
    let near = (levels - disparity_levels).abs().le(1.0).to_kind(Kind::Float);
    (prob * near).sum_dim_intlist([1i64].as_slice(), true, Kind::Float).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    #[test]
    fn sharp_minimum_gives_its_disparity() {
        let d = 32;
        let cost = Tensor::full([1, d, 2, 3], 50.0, (Kind::Float, Device::Cpu));
        let _ = cost.narrow(1, 17, 1).fill_(0.0);
        let disp = soft_argmin(&cost);
        assert_eq!(disp.size(), [1, 1, 2, 3]);
        let err = (disp - 17.0).abs().max().double_value(&[]);
        assert!(err < 1e-4, "soft argmin off by {err}");
        let conf = confidence(&probabilities(&cost), &Tensor::full([1, 1, 2, 3], 17.0, (Kind::Float, Device::Cpu)));
        assert!(conf.min().double_value(&[]) > 0.999);
    }

    #[test]
    fn flat_cost_gives_the_mean_and_low_confidence() {
        let cost = Tensor::zeros([1, 11, 1, 1], (Kind::Float, Device::Cpu));
        let prob = probabilities(&cost);
        let disp = expectation(&prob);
        assert!((disp.double_value(&[0, 0, 0, 0]) - 5.0).abs() < 1e-5);
        assert!(confidence(&prob, &disp).double_value(&[0, 0, 0, 0]) < 0.3);
    }
}
