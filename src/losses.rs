//! The self-supervised loss of section 3.1.5, equation (6):
//!
//! L = w_p (L_u^l + L_u^r) + w_s (L_s^l + L_s^r) + w_c (L_c^l + L_c^r) + w_m (L_m^l + L_m^r)
//!
//! Images are in [0, 1]; disparities in pixels. Every term is a mean over pixels (1/N sum).

use tch::{Kind, Tensor};

use crate::config::LossConfig;
use crate::unary_kernel;
use crate::warp::{warp, Lookup};

/// SSIM's stabilising constants (0.01 and 0.03 of the dynamic range 1), squared.
pub(crate) const SSIM_C1: f64 = 0.01 * 0.01;
pub(crate) const SSIM_C2: f64 = 0.03 * 0.03;

/// Mean over 3x3 windows, reflection padded (monodepth's pooling), as two separable sums of
/// shifted views: on the CPU, 2.5x faster than `avg_pool2d` with stride 1, forward and backward.
fn box_mean_3x3(t: &Tensor) -> Tensor {
    let p = t.reflection_pad2d([1, 1, 1, 1]);
    let (h, w) = (p.size()[2], p.size()[3]);
    let rows = p.narrow(2, 0, h - 2) + p.narrow(2, 1, h - 2) + p.narrow(2, 2, h - 2);
    (rows.narrow(3, 0, w - 2) + rows.narrow(3, 1, w - 2) + rows.narrow(3, 2, w - 2)) / 9.0
}

/// SSIM map of two images over 3x3 windows (monodepth's form, reflection padded). The five
/// window means are taken in one pass over the stacked maps.
pub fn ssim(x: &Tensor, y: &Tensor) -> Tensor {
    let (c1, c2) = (SSIM_C1, SSIM_C2);
    let c = x.size()[1];
    let means = box_mean_3x3(&Tensor::cat(&[x, y, &(x * x), &(y * y), &(x * y)], 1));
    let m = means.split(c, 1);
    let (mu_x, mu_y, e_xx, e_yy, e_xy) = (&m[0], &m[1], &m[2], &m[3], &m[4]);
    let mu_xy = mu_x * mu_y;
    let mu_sq = mu_x.square() + mu_y.square();
    // sigma_x^2 + sigma_y^2 = E[x^2] + E[y^2] - (mu_x^2 + mu_y^2); sigma_xy = E[xy] - mu_x mu_y.
    let num = (&mu_xy * 2.0 + c1) * ((e_xy - &mu_xy) * 2.0 + c2);
    let den = (&mu_sq + c1) * (e_xx + e_yy - &mu_sq + c2);
    num / den
}

/// First differences along u (width) and v (height), zero padded back to the input size.
fn gradient(t: &Tensor) -> (Tensor, Tensor) {
    let (h, w) = (t.size()[2], t.size()[3]);
    let du = (t.narrow(3, 1, w - 1) - t.narrow(3, 0, w - 1)).constant_pad_nd([0, 1]);
    let dv = (t.narrow(2, 1, h - 1) - t.narrow(2, 0, h - 1)).constant_pad_nd([0, 0, 0, 1]);
    (du, dv)
}

/// Second differences along u and v: d(u+1) - 2 d(u) + d(u-1), zero at the border.
fn second_derivative(t: &Tensor) -> (Tensor, Tensor) {
    let (h, w) = (t.size()[2], t.size()[3]);
    let duu = (t.narrow(3, 2, w - 2) - t.narrow(3, 1, w - 2) * 2.0 + t.narrow(3, 0, w - 2)).constant_pad_nd([1, 1]);
    let dvv =
        (t.narrow(2, 2, h - 2) - t.narrow(2, 1, h - 2) * 2.0 + t.narrow(2, 0, h - 2)).constant_pad_nd([0, 0, 1, 1]);
    (duu, dvv)
}

/// Mean of a per-pixel map [B, 1|C, H, W] over the pixels where `mask` [B, 1, H, W] is 1.
fn masked_mean(map: &Tensor, mask: &Tensor) -> Tensor {
    let per_pixel = map.mean_dim([1i64].as_slice(), true, Kind::Float);
    (per_pixel * mask).sum(Kind::Float) / (mask.sum(Kind::Float) + 1.0)
}

/// Unary term, equation (7): lambda_1 (1 - SSIM)/2 + lambda_2 |I - I'| + lambda_3 |grad I - grad I'|,
/// averaged over the pixels where `mask` is 1. On the CPU it is computed fused
/// (`unary_kernel`), its value and gradient those of `unary_term_tensors`.
pub fn unary_term(image: &Tensor, reconstructed: &Tensor, mask: &Tensor, cfg: &LossConfig) -> Tensor {
    if unary_kernel::applies(image, reconstructed, mask) {
        unary_kernel::unary_term(image, reconstructed, mask, cfg)
    } else {
        unary_term_tensors(image, reconstructed, mask, cfg)
    }
}

/// `unary_term` written in tensor operations (any device, and a gradient for the image too).
pub fn unary_term_tensors(image: &Tensor, reconstructed: &Tensor, mask: &Tensor, cfg: &LossConfig) -> Tensor {
    let dssim = (ssim(image, reconstructed) * -0.5 + 0.5).clamp(0.0, 1.0);
    let l1 = (image - reconstructed).abs();
    let (gu, gv) = gradient(image);
    let (ru, rv) = gradient(reconstructed);
    let grad = (gu - ru).abs() + (gv - rv).abs();
    let map = dssim * cfg.lambda_ssim + l1 * cfg.lambda_l1 + grad * cfg.lambda_grad;
    masked_mean(&map, mask)
}

/// Regularisation term, equation (8): second-order (TGV-like) smoothness of the disparity,
/// weighted by exp(-|second derivative of the image|) so that it relaxes at image edges.
pub fn smoothness_term(disparity: &Tensor, image: &Tensor) -> Tensor {
    let (duu, dvv) = second_derivative(disparity);
    let (iuu, ivv) = second_derivative(image);
    let wu = (-iuu.abs().mean_dim([1i64].as_slice(), true, Kind::Float)).exp();
    let wv = (-ivv.abs().mean_dim([1i64].as_slice(), true, Kind::Float)).exp();
    (duu.abs() * wu + dvv.abs() * wv).mean(Kind::Float)
}

/// Loop consistency, equation (9): |I_L - I_L''| where I_L'' is the left view warped to the right
/// view with d_R and back with d_L.
pub fn loop_consistency_term(image: &Tensor, looped: &Tensor, mask: &Tensor) -> Tensor {
    masked_mean(&(image - looped).abs(), mask)
}

/// Maximum-depth heuristic, equation (10): mean |d|, a weak pull towards far (small disparity).
pub fn max_depth_term(disparity: &Tensor) -> Tensor {
    disparity.abs().mean(Kind::Float)
}

/// Proxy term (MAD++, Poggi et al., TPAMI 2021; not in the paper): mean |d - d_proxy| over the
/// pixels where the classical matcher gave a confident disparity `proxy` [B, 1, H, W] (NaN
/// elsewhere). The photometric terms carry the pixels it leaves empty (occlusions, no texture).
pub fn proxy_term(disparity: &Tensor, proxy: &Tensor) -> Tensor {
    let mask = proxy.isfinite().to_kind(Kind::Float);
    let target = proxy.nan_to_num(0.0, 0.0, 0.0);
    masked_mean(&(disparity - target).abs(), &mask)
}

/// The loss terms of one evaluation, summed over both views, as scalars for logging.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LossTerms {
    pub total: f64,
    pub unary: f64,
    pub smoothness: f64,
    pub consistency: f64,
    pub max_depth: f64,
    /// The hypothesis-level term (0 when its weight is 0).
    pub hypothesis: f64,
    /// The proxy term (0 without labels or when its weight is 0).
    pub proxy: f64,
    /// The anchor term (0 without anchor labels or when its weight is 0).
    pub anchor: f64,
}

/// Area downscale by `s` of an image, or of a disparity map (whose values shrink with it).
pub(crate) fn downscale(t: &Tensor, s: i64) -> Tensor {
    if s == 1 {
        t.shallow_clone()
    } else {
        t.avg_pool2d([s, s], [s, s], [0, 0], true, true, None)
    }
}

/// Equation (6) for a batch of left/right images [B, 3, H, W] and their predicted disparities
/// d_L, d_R [B, 1, H, W]. `w_s` and `w_m` are the current (scheduled) weights. The unary and loop
/// terms are averaged over `cfg.scales`.
pub fn total_loss(
    left: &Tensor,
    right: &Tensor,
    d_left: &Tensor,
    d_right: &Tensor,
    cfg: &LossConfig,
    w_s: f64,
    w_m: f64,
) -> (Tensor, LossTerms) {
    let scales: Vec<i64> = if cfg.scales.is_empty() { vec![1] } else { cfg.scales.clone() };
    let mut unary = Tensor::zeros([], (Kind::Float, left.device()));
    let mut consistency = unary.zeros_like();
    for &s in &scales {
        let (l, r) = (downscale(left, s), downscale(right, s));
        let (dl, dr) = (downscale(d_left, s) / s as f64, downscale(d_right, s) / s as f64);
        let (u, c) = photometric_terms(&l, &r, &dl, &dr, cfg);
        unary += u;
        consistency += c;
    }
    let n = scales.len() as f64;
    let (unary, consistency) = (unary / n, consistency / n);
    let smooth = smoothness_term(d_left, left) + smoothness_term(d_right, right);
    let max_depth = max_depth_term(d_left) + max_depth_term(d_right);

    let total = &unary * cfg.w_p + &smooth * w_s + &consistency * cfg.w_c + &max_depth * w_m;
    let terms = LossTerms {
        total: total.double_value(&[]),
        unary: unary.double_value(&[]),
        smoothness: smooth.double_value(&[]),
        consistency: consistency.double_value(&[]),
        max_depth: max_depth.double_value(&[]),
        hypothesis: 0.0,
        proxy: 0.0,
        anchor: 0.0,
    };
    (total, terms)
}

/// (L_u^l + L_u^r, L_c^l + L_c^r) at one scale.
fn photometric_terms(
    left: &Tensor,
    right: &Tensor,
    d_left: &Tensor,
    d_right: &Tensor,
    cfg: &LossConfig,
) -> (Tensor, Tensor) {
    let (left_rec, left_valid) = warp(right, d_left, Lookup::Left);
    let (right_rec, right_valid) = warp(left, d_right, Lookup::Right);
    let (left_mask, right_mask) = if cfg.mask_out_of_view {
        (left_valid, right_valid)
    } else {
        (left_valid.ones_like(), right_valid.ones_like())
    };
    // I_L'' = (I_L warped to the right view with d_R) warped back with d_L, and its twin.
    let (left_loop, _) = warp(&right_rec, d_left, Lookup::Left);
    let (right_loop, _) = warp(&left_rec, d_right, Lookup::Right);
    let unary = unary_term(left, &left_rec, &left_mask, cfg) + unary_term(right, &right_rec, &right_mask, cfg);
    let consistency =
        loop_consistency_term(left, &left_loop, &left_mask) + loop_consistency_term(right, &right_loop, &right_mask);
    (unary, consistency)
}

/// Hypothesis-level unary term (our addition to equation 6; weight `w_volume`): the expected
/// photometric error under the network's disparity distribution, sum_k p_k e_k, where e_k is the
/// SSIM + L1 error of matching at level k of the volume. The paper's unary term only sees the
/// error near the current soft-argmin estimate, so from scratch it is easily trapped; this term
/// tells every level how well it matches and pulls probability mass to the best one.
///
/// `reference`/`target` [B, 3, H, W]: the views of the batched pass (reference looks up the target
/// at u - d); `prob` [B, D, H', W'] at 1/`downsample` of the padded input.
pub fn hypothesis_term(reference: &Tensor, target: &Tensor, prob: &Tensor, downsample: i64) -> Tensor {
    let (_, d, hp, wp) = prob.size4().expect("probabilities must be [B, D, H, W]");
    let (h, w) = (reference.size()[2], reference.size()[3]);
    // Matching at 1/(downsample/2) resolution, two shifts per level: finer matching costs
    // quadratically more and did not learn faster.
    let half = downsample.min(2);
    let pad = |t: &Tensor| t.replication_pad2d([0, wp * downsample - w, 0, hp * downsample - h]);
    let r = downscale(&pad(reference), downsample / half);
    let t = downscale(&pad(target), downsample / half);
    let width = r.size()[3];
    let shifts = d * half;
    // A shift past the whole (small) crop has nothing to match: padded below as the worst error.
    let matched = shifts.min(width);
    let mut errors = Vec::with_capacity(matched as usize);
    for s in 0..matched {
        let shifted =
            if s == 0 { t.shallow_clone() } else { t.narrow(3, 0, width - s).replication_pad2d([s, 0, 0, 0]) };
        let dssim = (ssim(&r, &shifted) * -0.5 + 0.5).clamp(0.0, 1.0);
        let e = (dssim * 0.85 + (&r - &shifted).abs() * 0.15).mean_dim([1i64].as_slice(), true, Kind::Float);
        errors.push(e);
    }
    // [B, shifts, H2, W2] -> best sub-level shift of each level -> pooled to the volume resolution.
    let e = Tensor::cat(&errors, 1);
    let (b, _, h2, w2) = e.size4().expect("4-d");
    // Shifts outside the searched range (or the crop) count as the worst match.
    let centred = e.pad([0, 0, 0, 0, half / 2, half - half / 2 + shifts - matched], "constant", Some(1.0));
    let per_level = centred.narrow(1, 0, d * half).view([b, d, half, h2, w2]).amin([2i64].as_slice(), false);
    let per_level = per_level.avg_pool2d([half, half], [half, half], [0, 0], false, true, None);
    let expected = (prob * per_level.detach()).sum_dim_intlist([1i64].as_slice(), false, Kind::Float);
    expected.mean(Kind::Float)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    /// monodepth's SSIM, written with `avg_pool2d`, as `ssim` was before its separable sums.
    fn ssim_by_avg_pool(x: &Tensor, y: &Tensor) -> Tensor {
        let pool = |t: &Tensor| t.reflection_pad2d([1, 1, 1, 1]).avg_pool2d([3, 3], [1, 1], [0, 0], false, true, None);
        let (mu_x, mu_y) = (pool(x), pool(y));
        let sigma_x = pool(&(x * x)) - &mu_x * &mu_x;
        let sigma_y = pool(&(y * y)) - &mu_y * &mu_y;
        let sigma_xy = pool(&(x * y)) - &mu_x * &mu_y;
        let num = (&mu_x * &mu_y * 2.0 + 0.01f64.powi(2)) * (sigma_xy * 2.0 + 0.03f64.powi(2));
        num / ((&mu_x * &mu_x + &mu_y * &mu_y + 0.01f64.powi(2)) * (sigma_x + sigma_y + 0.03f64.powi(2)))
    }

    #[test]
    fn ssim_is_monodepths_and_one_for_identical_images() {
        tch::manual_seed(7);
        let opts = (Kind::Float, Device::Cpu);
        let (x, y) = (Tensor::rand([2, 3, 17, 23], opts), Tensor::rand([2, 3, 17, 23], opts));
        let max_diff = (ssim(&x, &y) - ssim_by_avg_pool(&x, &y)).abs().max().double_value(&[]);
        assert!(max_diff < 1e-4, "{max_diff}");
        let same = ssim(&x, &x);
        assert!(same.allclose(&same.ones_like(), 1e-4, 1e-4, false));
        // The gradient is the reference's too.
        let (a, b) = (x.set_requires_grad(true), x.detach().set_requires_grad(true));
        ssim(&a, &y).sum(Kind::Float).backward();
        ssim_by_avg_pool(&b, &y).sum(Kind::Float).backward();
        assert!(a.grad().allclose(&b.grad(), 1e-3, 1e-3, false));
    }

    #[test]
    fn hypothesis_term_handles_crops_narrower_than_the_disparity_range() {
        // 16 levels at 1/8 searched with 32 shifts at 1/4, on a crop only 24 columns wide there.
        let opts = (Kind::Float, Device::Cpu);
        let (reference, target) = (Tensor::rand([2, 3, 48, 96], opts), Tensor::rand([2, 3, 48, 96], opts));
        let prob = Tensor::rand([2, 16, 6, 12], opts).softmax(1, Kind::Float);
        let h = hypothesis_term(&reference, &target, &prob, 8).double_value(&[]);
        assert!(h.is_finite() && h > 0.0, "{h}");
    }
}
