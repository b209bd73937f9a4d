//! Dilated 3x3 convolutions computed as ordinary ones on interleaved sub-grids ("space to batch",
//! as TensorFlow's atrous convolution does). A convolution with dilation d reads only pixels that
//! are d apart, so it is the same as a dilation-1 convolution on each of the d x d sub-images
//! x[:, :, i::d, j::d]: they are stacked into the batch, convolved once and interleaved back. The
//! values are the same (zero padding included, as the image is zero padded to a multiple of d);
//! the speed is not: LibTorch's CPU backward of a dilated convolution is several times slower than
//! that of the same convolution undilated (BENCHMARKS.md, "Speed").

use tch::nn;
use tch::Tensor;

/// A 3x3 convolution, stride 1, "same" padding, with the given dilation; `conv` holds its weights
/// (created with dilation 1 and padding 1: the weights do not depend on the dilation).
pub fn conv3x3(conv: &nn::Conv2D, x: &Tensor, dilation: i64) -> Tensor {
    let d = dilation.max(1);
    if d == 1 {
        return x.conv2d(&conv.ws, conv.bs.as_ref(), [1, 1], [1, 1], [1, 1], 1);
    }
    let (n, c, h, w) = x.size4().expect("conv3x3: input must be [B, C, H, W]");
    let (hp, wp) = ((h + d - 1) / d * d, (w + d - 1) / d * d);
    let (hs, ws) = (hp / d, wp / d);
    // [n, c, hs, d, ws, d] -> [n, d, d, c, hs, ws]: sub-image (i, j) holds x[.., i::d, j::d].
    let sub = x
        .constant_pad_nd([0, wp - w, 0, hp - h])
        .view([n, c, hs, d, ws, d])
        .permute([0, 3, 5, 1, 2, 4])
        .reshape([n * d * d, c, hs, ws]);
    let y = sub.conv2d(&conv.ws, conv.bs.as_ref(), [1, 1], [1, 1], [1, 1], 1);
    let co = y.size()[1];
    y.view([n, d, d, co, hs, ws]).permute([0, 3, 4, 1, 5, 2]).reshape([n, co, hp, wp]).narrow(2, 0, h).narrow(3, 0, w)
}

/// The weights of a 3x3 convolution for [`conv3x3`].
pub fn weights(vs: nn::Path, cin: i64, cout: i64) -> nn::Conv2D {
    nn::conv2d(vs, cin, cout, 3, nn::ConvConfig { padding: 1, ..Default::default() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn equals_the_dilated_convolution_with_its_gradients() {
        tch::manual_seed(5);
        let vs = nn::VarStore::new(Device::Cpu);
        let conv = weights(vs.root() / "c", 3, 4);
        // Sizes that are and are not multiples of the dilation.
        for (h, w, d) in [(16, 24, 2), (13, 29, 4), (9, 7, 8), (5, 6, 1)] {
            let x = Tensor::randn([2, 3, h, w], (Kind::Float, Device::Cpu)).set_requires_grad(true);
            let ours = conv3x3(&conv, &x, d);
            let reference = x.conv2d(&conv.ws, conv.bs.as_ref(), [1, 1], [d, d], [d, d], 1);
            assert_eq!(ours.size(), reference.size());
            assert!(ours.allclose(&reference, 1e-5, 1e-5, false), "{h}x{w} dilation {d}");
            let g = Tensor::randn(ours.size(), (Kind::Float, Device::Cpu));
            let grads = |y: &Tensor| Tensor::run_backward(&[(y * &g).sum(Kind::Float)], &[&x, &conv.ws], false, false);
            for (a, b) in grads(&ours).iter().zip(grads(&reference).iter()) {
                assert!(a.allclose(b, 1e-4, 1e-4, false), "gradients differ at {h}x{w} dilation {d}");
            }
        }
    }
}
