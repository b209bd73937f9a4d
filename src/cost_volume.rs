//! Cross feature volumes by concatenation (section 3.1.2, equations 2 and 3):
//!
//! F_LR(u,v,d) = f_L(u,v) || f_R(u-d,v)      F_RL(u,v,d) = f_R(u,v) || f_L(u+d,v)
//!
//! Where the partner pixel falls outside the image its half of the vector is zero. The network only
//! ever builds F_LR: F_RL is F_LR of the mirrored views (see `model`), which lets both directions
//! share one batched pass.

use tch::Tensor;

/// `other` shifted along the width by `shift` pixels (positive: content moves right), zero filled.
fn shift_width(other: &Tensor, shift: i64) -> Tensor {
    let w = other.size()[3];
    if shift == 0 {
        return other.shallow_clone();
    }
    if shift.abs() >= w {
        return other.zeros_like();
    }
    if shift > 0 {
        other.narrow(3, 0, w - shift).constant_pad_nd([shift, 0])
    } else {
        other.narrow(3, -shift, w + shift).constant_pad_nd([0, -shift])
    }
}

/// F_LR for `disparities` levels: [B, 2C, D, H, W] from reference f_L and target f_R [B, C, H, W].
pub fn left_right(f_left: &Tensor, f_right: &Tensor, disparities: i64) -> Tensor {
    build(f_left, f_right, disparities, 1)
}

/// F_RL for `disparities` levels: [B, 2C, D, H, W] from reference f_R and target f_L.
pub fn right_left(f_right: &Tensor, f_left: &Tensor, disparities: i64) -> Tensor {
    build(f_right, f_left, disparities, -1)
}

fn build(reference: &Tensor, target: &Tensor, disparities: i64, sign: i64) -> Tensor {
    let slices: Vec<Tensor> =
        (0..disparities).map(|d| Tensor::cat(&[reference.shallow_clone(), shift_width(target, sign * d)], 1)).collect();
    Tensor::stack(&slices, 2)
}

/// F_LR with one more channel, the normalised correlation <f_L(u,v), f_R(u-d,v)> / C (our option
/// `concat_corr`): a ready-made matching score, so that a small 3D regulariser does not have to
/// learn to compare two feature vectors from scratch before it can match at all.
pub fn left_right_with_correlation(f_left: &Tensor, f_right: &Tensor, disparities: i64) -> Tensor {
    let c = f_left.size()[1] as f64;
    let slices: Vec<Tensor> = (0..disparities)
        .map(|d| {
            let shifted = shift_width(f_right, d);
            let corr = (f_left * &shifted).sum_dim_intlist([1i64].as_slice(), true, tch::Kind::Float) / c;
            Tensor::cat(&[f_left.shallow_clone(), shifted, corr], 1)
        })
        .collect();
    Tensor::stack(&slices, 2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    /// The naive definition, one pixel at a time.
    fn naive(reference: &Tensor, target: &Tensor, disparities: i64, sign: i64) -> Tensor {
        let (b, c, h, w) = reference.size4().unwrap();
        let out = Tensor::zeros([b, 2 * c, disparities, h, w], (Kind::Float, Device::Cpu));
        for d in 0..disparities {
            for v in 0..h {
                for u in 0..w {
                    out.narrow(2, d, 1)
                        .narrow(3, v, 1)
                        .narrow(4, u, 1)
                        .narrow(1, 0, c)
                        .copy_(&reference.narrow(2, v, 1).narrow(3, u, 1).unsqueeze(2));
                    let src = u - sign * d;
                    if (0..w).contains(&src) {
                        out.narrow(2, d, 1)
                            .narrow(3, v, 1)
                            .narrow(4, u, 1)
                            .narrow(1, c, c)
                            .copy_(&target.narrow(2, v, 1).narrow(3, src, 1).unsqueeze(2));
                    }
                }
            }
        }
        out
    }

    #[test]
    fn matches_naive_loop_both_directions() {
        tch::manual_seed(1);
        let fl = Tensor::randn([2, 3, 4, 9], (Kind::Float, Device::Cpu));
        let fr = Tensor::randn([2, 3, 4, 9], (Kind::Float, Device::Cpu));
        let lr = left_right(&fl, &fr, 5);
        assert_eq!(lr.size(), [2, 6, 5, 4, 9]);
        assert!(lr.allclose(&naive(&fl, &fr, 5, 1), 0.0, 0.0, false));
        let rl = right_left(&fr, &fl, 5);
        assert!(rl.allclose(&naive(&fr, &fl, 5, -1), 0.0, 0.0, false));
    }

    #[test]
    fn right_left_is_left_right_of_mirrored_views() {
        tch::manual_seed(2);
        let fl = Tensor::randn([1, 2, 3, 8], (Kind::Float, Device::Cpu));
        let fr = Tensor::randn([1, 2, 3, 8], (Kind::Float, Device::Cpu));
        let direct = right_left(&fr, &fl, 4);
        let mirrored = left_right(&fr.flip([3]), &fl.flip([3]), 4).flip([4]);
        assert!(direct.allclose(&mirrored, 0.0, 0.0, false));
    }
}
