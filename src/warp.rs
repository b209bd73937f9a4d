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

/// How much of each pixel of a view a warp by `disparity` [B, 1, H, W] can reconstruct, in
/// [0, 1]: 0 where something nearer covers the point in the other view (an occlusion), as the
/// disparity map itself says. A left pixel u is looked up at x(u) = u - d(u); where the view is
/// seen whole, x grows by a pixel a column.
/// - Covered: a pixel to its right lands less than half a pixel right of it, min over u' > u of
///   x(u') < x(u) + 1/2 (a sharp depth edge).
/// - Squeezed: x grows by less than a pixel to the next column, 1 - (d(u+1) - d(u)) < 1, and only
///   that share of the pixel has a place of its own in the other view: a smooth estimate (a coarse
///   stage's, upsampled) spreads an occlusion as wide as the depth step over the pixels of the
///   step.
///
/// The right view is the left one mirrored.
pub fn visible(disparity: &Tensor, lookup: Lookup) -> Tensor {
    let d = disparity.detach();
    if lookup == Lookup::Right {
        return visible(&d.flip([3]), Lookup::Left).flip([3]);
    }
    let w = d.size()[3];
    if w < 2 {
        return d.ones_like();
    }
    let u = Tensor::arange(w, (Kind::Float, d.device())).view([1, 1, 1, w]);
    let x = u - &d;
    // min over u' > u: a cumulative minimum from the right, moved one pixel left.
    let (from_right, _) = x.flip([3]).cummin(3);
    let none = x.narrow(3, 0, 1).full_like(f64::INFINITY);
    let beyond = Tensor::cat(&[from_right.flip([3]).narrow(3, 1, w - 1), none], 3);
    let uncovered = beyond.ge_tensor(&(&x + 0.5)).to_kind(Kind::Float);
    let growth = x.narrow(3, 1, w - 1) - x.narrow(3, 0, w - 1);
    let share = Tensor::cat(&[growth.clamp(0.0, 1.0), x.narrow(3, 0, 1).ones_like()], 3);
    uncovered * share
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    #[test]
    fn the_band_a_nearer_surface_covers_is_occluded_in_both_views() {
        // A fronto-parallel background at disparity 2 and a nearer bar at 6 over columns 10..20 of
        // the left view. In the right view the bar is 6 px left (4..14 there), covering the 4 px of
        // background left of it: left columns 6..10, whose lookups 4..8 fall under the bar.
        let opts = (Kind::Float, Device::Cpu);
        let w = 32;
        let bar = Tensor::arange(w, opts).ge(10.0).logical_and(&Tensor::arange(w, opts).lt(20.0));
        let d_left = (bar.to_kind(Kind::Float) * 4.0 + 2.0).view([1, 1, 1, w]).expand([1, 1, 3, w], false);
        let seen = visible(&d_left, Lookup::Left);
        let row: Vec<f32> = Vec::try_from(seen.get(0).get(0).get(1)).unwrap();
        let occluded: Vec<usize> = (0..w as usize).filter(|&u| row[u] == 0.0).collect();
        assert_eq!(occluded, vec![6, 7, 8, 9]);
        // The same scene from the right view: the bar at right columns 4..14 (d 6) and the
        // background at 2; the background right of the bar, right columns 14..18, is seen by the
        // left view at 16..20, under the bar there.
        let columns = Tensor::arange(w, opts);
        let bar_r = columns.ge(4.0).logical_and(&columns.lt(14.0));
        let d_right = (bar_r.to_kind(Kind::Float) * 4.0 + 2.0).view([1, 1, 1, w]);
        let row: Vec<f32> = Vec::try_from(visible(&d_right, Lookup::Right).view(-1)).unwrap();
        let occluded: Vec<usize> = (0..w as usize).filter(|&u| row[u] == 0.0).collect();
        assert_eq!(occluded, vec![14, 15, 16, 17]);
        // Disparity falling to the right (the far side of a bar, a surface turning away) occludes
        // nothing, and nothing flows into the mask's gradient.
        let falling = (Tensor::arange(w, opts) * -0.3 + 12.0).view([1, 1, 1, w]).set_requires_grad(true);
        let m = visible(&falling, Lookup::Left);
        assert_eq!(m.sum(Kind::Float).double_value(&[]), w as f64);
        assert!(!m.requires_grad());
        // The same depth step of 4 px, smoothed over 8 columns (as a coarse stage upsampled gives
        // it): no pixel is covered, but 4 pixels' worth are squeezed out, over the step's columns.
        let ramp = (Tensor::arange(w, opts) - 8.0).clamp(0.0, 8.0) * 0.5 + 2.0;
        let m = visible(&ramp.view([1, 1, 1, w]), Lookup::Left);
        let lost = w as f64 - m.sum(Kind::Float).double_value(&[]);
        assert!((lost - 4.0).abs() < 1e-5, "{lost} px squeezed out");
        let row: Vec<f32> = Vec::try_from(m.view(-1)).unwrap();
        assert!(
            row[8..16].iter().all(|v| (v - 0.5).abs() < 1e-6) && row[..8].iter().chain(&row[16..]).all(|v| *v == 1.0)
        );
        // A 1-column image has nothing to be covered by.
        assert_eq!(visible(&Tensor::ones([1, 1, 2, 1], opts), Lookup::Right).sum(Kind::Float).double_value(&[]), 2.0);
    }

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
