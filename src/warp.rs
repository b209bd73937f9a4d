//! Differentiable bilinear warping of a view by a disparity map (section 3.1, equation 1;
//! spatial-transformer sampling as in monodepth).
//!
//! Backward warps used by the loss: the left view reconstructed from the right one with the left
//! disparity, I_L'(u,v) = I_R(u - d_L(u,v), v), and the right view from the left one,
//! I_R'(u,v) = I_L(u + d_R(u,v), v).

use tch::{Kind, Tensor};

/// Direction of the horizontal lookup: `Left` samples at u - d, `Right` at u + d.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lookup {
    /// Reconstruct the left view from the right one: sample the source at u - d.
    Left,
    /// Reconstruct the right view from the left one: sample the source at u + d.
    Right,
}

/// Samples `source` [B, C, H, W] at (u -/+ d(u,v), v) for a disparity [B, 1, H, W] in pixels.
/// Returns the warped image and a mask [B, 1, H, W] of pixels whose lookup lies inside the image.
pub fn warp(source: &Tensor, disparity: &Tensor, lookup: Lookup) -> (Tensor, Tensor) {
    let (b, _c, h, w) = source.size4().expect("warp: source must be [B, C, H, W]");
    let opts = (Kind::Float, source.device());
    let u = Tensor::arange(w, opts).view([1, 1, 1, w]).expand([b, 1, h, w], false);
    let v = Tensor::arange(h, opts).view([1, 1, h, 1]).expand([b, 1, h, w], false);
    let x = match lookup {
        Lookup::Left => &u - disparity,
        Lookup::Right => &u + disparity,
    };
    let valid = x.ge(0.0).logical_and(&x.le((w - 1) as f64)).to_kind(Kind::Float);
    // grid_sample wants coordinates in [-1, 1] with align_corners: -1 -> pixel 0, 1 -> pixel W-1.
    let gx = &x * (2.0 / (w - 1).max(1) as f64) - 1.0;
    let gy = v * (2.0 / (h - 1).max(1) as f64) - 1.0;
    let grid = Tensor::cat(&[gx, gy], 1).permute([0, 2, 3, 1]);
    // Border padding keeps the out-of-view samples finite; the mask removes them from the loss.
    let warped = Tensor::grid_sampler_2d(source, &grid, 0, 1, true);
    (warped, valid)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    #[test]
    fn constant_shift_is_recovered_exactly() {
        tch::manual_seed(3);
        let opts = (Kind::Float, Device::Cpu);
        let shift = 3;
        let left = Tensor::rand([1, 3, 6, 20], opts);
        // A right view of a fronto-parallel plane at disparity 3: I_R(u) = I_L(u + 3).
        let right = left.narrow(3, shift, 20 - shift).constant_pad_nd([0, shift]);
        let d = Tensor::full([1, 1, 6, 20], shift as f64, opts);
        let (rec_left, valid) = warp(&right, &d, Lookup::Left);
        let inner = |t: &Tensor| t.narrow(3, shift, 20 - 2 * shift);
        assert!(inner(&rec_left).allclose(&inner(&left), 1e-5, 1e-5, false));
        assert_eq!(valid.narrow(3, 0, shift).sum(Kind::Float).double_value(&[]), 0.0);
        let (rec_right, _) = warp(&left, &d, Lookup::Right);
        assert!(rec_right.narrow(3, 0, 20 - shift).allclose(&right.narrow(3, 0, 20 - shift), 1e-5, 1e-5, false));
    }
}
