//! The unary term of equation (7) fused for the CPU: its value and its gradient with respect to
//! the reconstructed view plane by plane, in loops over its rows (AVX2 code where the CPU has
//! it), instead of the forty-odd tensor operations (and their autograd records) of
//! `losses::unary_term`'s tensor form. The gradient reaches the graph through a surrogate,
//! `sum(reconstructed * gradient)`, whose value is replaced by the term's. The image and the mask
//! are constants (the loss's inputs); the tensor form remains for other devices and is what the
//! tests hold this one to.

use tch::{Kind, Tensor};

use crate::config::LossConfig;
use crate::losses::{SSIM_C1, SSIM_C2};

const C1: f32 = SSIM_C1 as f32;
const C2: f32 = SSIM_C2 as f32;

/// The index reflection padding by one pixel reads (as `reflection_pad2d`) on a line of `n`.
#[inline]
fn reflect(i: isize, n: usize) -> usize {
    let n = n as isize;
    let r = if i < 0 {
        -i
    } else if i >= n {
        2 * n - 2 - i
    } else {
        i
    };
    r.clamp(0, n - 1) as usize
}

/// 3x3 window sums of a plane [h, w], reflection padded.
#[inline(always)]
fn box_sum(src: &[f32], h: usize, w: usize, tmp: &mut [f32], out: &mut [f32]) {
    for (row, t) in src.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
        if w == 1 {
            t[0] = 3.0 * row[0];
            continue;
        }
        for ((o, a), (b, c)) in t[1..w - 1].iter_mut().zip(&row[..w - 2]).zip(row[1..w - 1].iter().zip(&row[2..])) {
            *o = a + b + c;
        }
        t[0] = 2.0 * row[1] + row[0];
        t[w - 1] = 2.0 * row[w - 2] + row[w - 1];
    }
    for (y, out_row) in out.chunks_exact_mut(w).enumerate() {
        let (a, c) = (reflect(y as isize - 1, h), reflect(y as isize + 1, h));
        let (ra, rb, rc) = (&tmp[a * w..(a + 1) * w], &tmp[y * w..(y + 1) * w], &tmp[c * w..(c + 1) * w]);
        for (o, (a, (b, c))) in out_row.iter_mut().zip(ra.iter().zip(rb.iter().zip(rc))) {
            *o = a + b + c;
        }
    }
}

/// The adjoint of `box_sum`: every window sends its gradient back to the pixels it read,
/// reflected ones included.
#[inline(always)]
fn box_sum_adjoint(g: &[f32], h: usize, w: usize, tmp: &mut [f32], out: &mut [f32]) {
    tmp.fill(0.0);
    for y in 0..h {
        for r in [reflect(y as isize - 1, h), y, reflect(y as isize + 1, h)] {
            for (d, s) in tmp[r * w..(r + 1) * w].iter_mut().zip(&g[y * w..(y + 1) * w]) {
                *d += s;
            }
        }
    }
    for (t, o) in tmp.chunks_exact(w).zip(out.chunks_exact_mut(w)) {
        if w == 1 {
            o[0] = 3.0 * t[0];
            continue;
        }
        // Zero-padded 3-tap sums, then what the reflected reads of the end pixels sent back.
        for ((o, a), (b, c)) in o[1..w - 1].iter_mut().zip(&t[..w - 2]).zip(t[1..w - 1].iter().zip(&t[2..])) {
            *o = a + b + c;
        }
        o[0] = t[0] + t[1];
        o[w - 1] = t[w - 2] + t[w - 1];
        o[1] += t[0];
        o[w - 2] += t[w - 1];
    }
}

#[inline(always)]
fn sign(v: f32) -> f32 {
    if v > 0.0 {
        1.0
    } else if v < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Whether `unary_term` can take this path: CPU float tensors [B, C, H, W] and a mask [B, 1, H,
/// W], neither image nor mask needing a gradient.
pub fn applies(image: &Tensor, reconstructed: &Tensor, mask: &Tensor) -> bool {
    let shape = image.size();
    shape.len() == 4
        && shape.iter().all(|&d| d > 0)
        && reconstructed.size() == shape
        && mask.size() == [shape[0], 1, shape[2], shape[3]]
        && [image, reconstructed, mask].iter().all(|t| t.device() == tch::Device::Cpu && t.kind() == Kind::Float)
        && !image.requires_grad()
        && !mask.requires_grad()
}

/// Buffers of one call, kept per thread across calls: fresh ones of this size come from mmap and
/// cost a page fault per 4 KiB on first touch, about as much as the arithmetic.
#[derive(Default)]
struct Scratch {
    plane: PlaneScratch,
    image: Vec<f32>,
    reconstructed: Vec<f32>,
    mask: Vec<f32>,
    grad: Vec<f32>,
}

/// A plane's working buffers ([`plane`]).
#[derive(Default)]
struct PlaneScratch {
    /// Window sums of x, y, x^2, y^2, xy; then the adjoint's outputs.
    sums: [Vec<f32>; 5],
    /// The three window gradients (d mu_y, d E[y^2], d E[xy]).
    window_grad: [Vec<f32>; 3],
    tmp: Vec<f32>,
    prod: Vec<f32>,
    /// One row's gradient terms.
    term: Vec<f32>,
}

impl PlaneScratch {
    /// Sized for planes of `n` pixels and rows of `w`.
    fn sized(&mut self, n: usize, w: usize) -> &mut Self {
        for v in self.sums.iter_mut().chain(self.window_grad.iter_mut()).chain([&mut self.tmp, &mut self.prod]) {
            sized(v, n);
        }
        sized(&mut self.term, w);
        self
    }
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

/// `buf` resized to `n` (its contents are overwritten by the caller).
fn sized(buf: &mut Vec<f32>, n: usize) -> &mut [f32] {
    buf.resize(n, 0.0);
    &mut buf[..n]
}

/// The tensor's values, copied into `buf`.
fn read_into<'a>(t: &Tensor, buf: &'a mut Vec<f32>) -> &'a [f32] {
    let t = t.detach().contiguous();
    let n = t.numel();
    let dst = sized(buf, n);
    t.copy_data(dst, n);
    dst
}

/// Sum of a row's per-pixel values in f32 (short rows), added up in f64 by the caller.
#[inline(always)]
fn row_sum(it: impl Iterator<Item = f32>) -> f64 {
    it.fold(0.0f32, |a, v| a + v) as f64
}

/// Equation (7) averaged over the channels and the pixels where `mask` is 1, as
/// `losses::unary_term` defines it (see `applies` for what it takes).
pub fn unary_term(image: &Tensor, reconstructed: &Tensor, mask: &Tensor, cfg: &LossConfig) -> Tensor {
    SCRATCH.with(|sc| unary_term_with(image, reconstructed, mask, cfg, &mut sc.borrow_mut()))
}

/// The term's weights and normalisation.
#[derive(Clone, Copy)]
struct Weights {
    ssim: f32,
    l1: f32,
    grad: f32,
    /// 1 / (channels x (masked pixels + 1)), the mean's factor (in f32 for the gradient).
    norm: f64,
}

/// One image plane [h, w]: the sum of its per-pixel terms (before the mean's normalisation), and
/// with `GRAD` its gradient with respect to `y` in `g`. Written as loops over whole rows without a
/// dependence from one pixel to the next, so that they vectorise; each pixel's arithmetic is done
/// in the order of the pixel-by-pixel form before it, so the values are the same to the bit.
#[inline(always)]
fn plane<const GRAD: bool>(
    x: &[f32],
    y: &[f32],
    m: &[f32],
    (h, w): (usize, usize),
    k: Weights,
    sc: &mut PlaneScratch,
    g: &mut [f32],
) -> f64 {
    let PlaneScratch { sums, window_grad, tmp, prod, term } = sc;
    let norm = k.norm as f32;
    let n = h * w;
    let (x, y, m) = (&x[..n], &y[..n], &m[..n]);
    let [s_x, s_y, s_xx, s_yy, s_xy] = sums;
    box_sum(x, h, w, tmp, s_x);
    box_sum(y, h, w, tmp, s_y);
    for (p, a) in prod.iter_mut().zip(x) {
        *p = a * a;
    }
    box_sum(prod, h, w, tmp, s_xx);
    for (p, b) in prod.iter_mut().zip(y) {
        *p = b * b;
    }
    box_sum(prod, h, w, tmp, s_yy);
    for (p, (a, b)) in prod.iter_mut().zip(x.iter().zip(y)) {
        *p = a * b;
    }
    box_sum(prod, h, w, tmp, s_xy);
    let [g_mu, g_yy, g_xy] = window_grad;
    // SSIM and L1, pixel by pixel (written to `prod`, then summed row by row).
    for p in 0..n {
        let (mx, my) = (s_x[p] * (1.0 / 9.0), s_y[p] * (1.0 / 9.0));
        let (exx, eyy, exy) = (s_xx[p] * (1.0 / 9.0), s_yy[p] * (1.0 / 9.0), s_xy[p] * (1.0 / 9.0));
        let a1 = 2.0 * mx * my + C1;
        let a2 = 2.0 * (exy - mx * my) + C2;
        let b1 = mx * mx + my * my + C1;
        let b2 = exx + eyy - mx * mx - my * my + C2;
        let (inv_b1, inv_b2) = (1.0 / b1, 1.0 / b2);
        let s = a1 * a2 * inv_b1 * inv_b2;
        let d = (1.0 - s) * 0.5;
        let diff = x[p] - y[p];
        prod[p] = m[p] * (k.ssim * d.clamp(0.0, 1.0) + k.l1 * diff.abs());
        if GRAD {
            let km = norm * m[p];
            // The clamp passes the gradient on [0, 1], ends included (as LibTorch's does).
            let g_s = if (0.0..=1.0).contains(&d) { -0.5 * k.ssim * km } else { 0.0 };
            g_mu[p] = g_s * (2.0 * mx * (a2 - a1) * inv_b1 * inv_b2 - 2.0 * my * s * (inv_b1 - inv_b2));
            g_yy[p] = g_s * (-s * inv_b2);
            g_xy[p] = g_s * (2.0 * a1 * inv_b1 * inv_b2);
            g[p] = -k.l1 * km * sign(diff);
        }
    }
    let mut value = prod.chunks_exact(w).map(|r| row_sum(r.iter().copied())).sum::<f64>();
    // |grad I - grad I'| along u, with grad I' = I'(u + 1) - I'(u) (0 in the last column). Pixel
    // p's gradient term t_p reaches g[p + 1] (+) and g[p] (-): the row's terms first, then g[q] =
    // (g[q] + t_(q-1)) - t_q, the order in which the pixel-by-pixel form added them.
    for r in (0..h).map(|row| row * w) {
        let last = w - 1;
        let (xr, yr, mr) = (&x[r..r + w], &y[r..r + w], &m[r..r + w]);
        for p in 0..last {
            let e = (xr[p + 1] - xr[p]) - (yr[p + 1] - yr[p]);
            prod[r + p] = mr[p] * k.grad * e.abs();
            if GRAD {
                term[p] = -k.grad * norm * mr[p] * sign(e);
            }
        }
        value += row_sum(prod[r..r + last].iter().copied());
        if GRAD && last > 0 {
            let gr = &mut g[r..r + w];
            gr[0] -= term[0];
            for q in 1..last {
                gr[q] = (gr[q] + term[q - 1]) - term[q];
            }
            gr[last] += term[last - 1];
        }
    }
    // ... and along v (0 in the last row): row `row`'s terms reach that row (-) and the next (+),
    // which is added before the next row's own terms are taken off it.
    for row in 0..h.saturating_sub(1) {
        let r = row * w;
        for p in r..r + w {
            let e = (x[p + w] - x[p]) - (y[p + w] - y[p]);
            prod[p] = m[p] * k.grad * e.abs();
            if GRAD {
                term[p - r] = -k.grad * norm * m[p] * sign(e);
            }
        }
        value += row_sum(prod[r..r + w].iter().copied());
        if GRAD {
            let (above, below) = g[r..r + 2 * w].split_at_mut(w);
            for (a, t) in above.iter_mut().zip(&term[..w]) {
                *a -= t;
            }
            for (b, t) in below.iter_mut().zip(&term[..w]) {
                *b += t;
            }
        }
    }
    if GRAD {
        // d mu_y, d E[y^2], d E[xy] back through the windows (a mean is a sum / 9).
        box_sum_adjoint(g_mu, h, w, tmp, s_x);
        box_sum_adjoint(g_yy, h, w, tmp, s_y);
        box_sum_adjoint(g_xy, h, w, tmp, s_xx);
        for p in 0..n {
            g[p] += (s_x[p] + 2.0 * y[p] * s_y[p] + x[p] * s_xx[p]) * (1.0 / 9.0);
        }
    }
    value
}

/// The batch as the kernel reads it: the image `x` and its reconstruction `y` ([B, C, H, W]) and
/// the mask `m` ([B, 1, H, W]), flattened, their `dims` (C, H, W), and the term's weights.
#[derive(Clone, Copy)]
struct Batch<'a> {
    x: &'a [f32],
    y: &'a [f32],
    m: &'a [f32],
    dims: (usize, usize, usize),
    k: Weights,
}

/// [`plane`] for every plane of the batch, in AVX2 code where the CPU has it (the same
/// arithmetic, so the same values: it only widens the loops).
fn planes<const GRAD: bool>(batch: Batch, sc: &mut PlaneScratch, grad: &mut [f32]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above); the body is safe Rust.
        return unsafe { planes_avx2::<GRAD>(batch, sc, grad) };
    }
    planes_portable::<GRAD>(batch, sc, grad)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn planes_avx2<const GRAD: bool>(batch: Batch, sc: &mut PlaneScratch, grad: &mut [f32]) -> f64 {
    planes_portable::<GRAD>(batch, sc, grad)
}

#[inline(always)]
fn planes_portable<const GRAD: bool>(batch: Batch, sc: &mut PlaneScratch, grad: &mut [f32]) -> f64 {
    let Batch { x: xs, y: ys, m: ms, dims: (c, h, w), k } = batch;
    let n = h * w;
    let mut value = 0.0f64;
    for (index, (x, y)) in xs.chunks_exact(n).zip(ys.chunks_exact(n)).enumerate() {
        let m = &ms[(index / c) * n..][..n];
        let g = if GRAD { &mut grad[index * n..][..n] } else { &mut [][..] };
        value += plane::<GRAD>(x, y, m, (h, w), k, sc, g) * k.norm;
    }
    value
}

fn unary_term_with(
    image: &Tensor,
    reconstructed: &Tensor,
    mask: &Tensor,
    cfg: &LossConfig,
    sc: &mut Scratch,
) -> Tensor {
    let (b, c, h, w) = image.size4().expect("checked by applies");
    let (b, c, h, w) = (b as usize, c as usize, h as usize, w as usize);
    let Scratch { plane: plane_scratch, image: xs, reconstructed: ys, mask: ms, grad } = sc;
    let (xs, ys, ms) = (read_into(image, xs), read_into(reconstructed, ys), read_into(mask, ms));
    let want_grad = reconstructed.requires_grad();
    let norm = 1.0 / (c as f64 * (ms.iter().map(|&m| m as f64).sum::<f64>() + 1.0));
    let k = Weights { ssim: cfg.lambda_ssim as f32, l1: cfg.lambda_l1 as f32, grad: cfg.lambda_grad as f32, norm };
    let plane_scratch = plane_scratch.sized(h * w, w);
    let batch = Batch { x: xs, y: ys, m: ms, dims: (c, h, w), k };
    let value = if want_grad {
        planes::<true>(batch, plane_scratch, sized(grad, xs.len()))
    } else {
        planes::<false>(batch, plane_scratch, &mut [])
    };
    let value = Tensor::from(value as f32);
    if !want_grad {
        return value;
    }
    let gradient = Tensor::from_slice(&grad[..xs.len()]).view([b as i64, c as i64, h as i64, w as i64]);
    let surrogate = (reconstructed * gradient).sum(Kind::Float);
    &surrogate - surrogate.detach() + value
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::losses::unary_term_tensors;
    use tch::Device;

    fn both(image: &Tensor, rec: &Tensor, mask: &Tensor) -> ((f64, Tensor), (f64, Tensor)) {
        let cfg = LossConfig::default();
        let run = |f: &dyn Fn(&Tensor) -> Tensor| {
            let r = rec.detach().set_requires_grad(true);
            let v = f(&r);
            v.backward();
            (v.double_value(&[]), r.grad())
        };
        (run(&|r| unary_term(image, r, mask, &cfg)), run(&|r| unary_term_tensors(image, r, mask, &cfg)))
    }

    #[test]
    fn value_and_gradient_are_the_tensor_forms() {
        tch::manual_seed(11);
        let opts = (Kind::Float, Device::Cpu);
        for (h, w) in [(17, 23), (2, 5), (40, 3)] {
            let image = Tensor::rand([2, 3, h, w], opts);
            // A reconstruction near the image (where SSIM is high) and a far one (clamp ends).
            for rec in [&image + Tensor::randn([2, 3, h, w], opts) * 0.05, Tensor::rand([2, 3, h, w], opts)] {
                let mask = Tensor::rand([2, 1, h, w], opts).gt(0.3).to_kind(Kind::Float);
                let ((v, g), (v_ref, g_ref)) = both(&image, &rec, &mask);
                assert!((v - v_ref).abs() < 1e-5 * v_ref.abs().max(1.0), "{h}x{w}: {v} vs {v_ref}");
                let err = (&g - &g_ref).abs().max().double_value(&[]);
                let scale = g_ref.abs().max().double_value(&[]);
                assert!(err < 1e-3 * scale, "{h}x{w}: gradient off by {err} (largest {scale})");
            }
        }
    }

    #[test]
    fn without_a_gradient_only_the_value_is_computed() {
        let opts = (Kind::Float, Device::Cpu);
        let (image, rec) = (Tensor::rand([1, 3, 8, 9], opts), Tensor::rand([1, 3, 8, 9], opts));
        let mask = Tensor::ones([1, 1, 8, 9], opts);
        let v = unary_term(&image, &rec, &mask, &LossConfig::default());
        assert!(!v.requires_grad());
        let v_ref = unary_term_tensors(&image, &rec, &mask, &LossConfig::default()).double_value(&[]);
        assert!((v.double_value(&[]) - v_ref).abs() < 1e-5);
    }
}
