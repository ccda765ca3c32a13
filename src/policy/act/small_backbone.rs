//! A small CNN for sim-sized images (`vision_backbone: "pact_small"`): a stack of 3×3 stride-2
//! convolutions with bias and ReLU, channel widths from `small_backbone_channels`. Weights live
//! under `model.backbone.layers.{i}` so they can be initialised from a user safetensors file.
//!
//! Each convolution with its bias and ReLU is one operation ([`Kernels::conv_bn_act`]; on the
//! CPU one graph node, im2col + one gemm forward, a hand-written backward through gemm and
//! col2im), which also handles odd feature-map sizes.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use crate::policy::kernels::{ConvGeometry, Kernels};

#[derive(Debug, Clone)]
pub struct SmallBackbone {
    convs: Vec<(Tensor, Tensor)>,
    kernels: Kernels,
}

impl SmallBackbone {
    /// `vb` points at `model.backbone`.
    pub fn new(vb: VarBuilder, channels: &[usize], kernels: Kernels) -> Result<SmallBackbone> {
        let mut cin = 3;
        let mut convs = Vec::new();
        for (i, &c) in channels.iter().enumerate() {
            let l = vb.pp("layers").pp(i);
            let w = l.get((c, cin, 3, 3), "weight")?;
            let b = l.get(c, "bias")?;
            convs.push((w, b));
            cin = c;
        }
        Ok(SmallBackbone { convs, kernels })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut x = x.clone();
        for (w, b) in &self.convs {
            x = conv3x3_s2(self.kernels, &x, w, b, true)?;
        }
        Ok(x)
    }
}

/// `relu?(conv2d(x, w, stride 2, padding 1) + b)` for a 3×3 kernel
/// ([`Kernels::conv_bn_act`]). x: (B, C, H, W), w: (O, C, 3, 3), b: (O) → (B, O, ⌈H/2⌉, ⌈W/2⌉).
pub fn conv3x3_s2(k: Kernels, x: &Tensor, w: &Tensor, b: &Tensor, relu: bool) -> Result<Tensor> {
    k.conv_bn_act(x, w, None, b, ConvGeometry::new(3, 2, 1), relu)
}

/// Output side after `layers` 3×3/2/pad-1 convolutions: each maps n ↦ ⌈n/2⌉.
pub fn small_out(n: usize, layers: usize) -> usize {
    let mut n = n;
    for _ in 0..layers {
        n = n.div_ceil(2);
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::act::test_util::{
        assert_gradients_match_finite_differences, max_abs_diff, sum_of_squares,
    };
    use candle_core::{Device, Var};

    #[test]
    fn equals_candle_conv2d_on_even_and_odd_sizes() {
        let dev = Device::Cpu;
        for (h, w) in [(8, 12), (7, 9), (1, 1), (24, 32), (5, 6)] {
            let x = Tensor::randn(0f32, 1.0, (2, 3, h, w), &dev).unwrap();
            let k = Tensor::randn(0f32, 1.0, (4, 3, 3, 3), &dev).unwrap();
            let b = Tensor::randn(0f32, 1.0, 4, &dev).unwrap();
            let ours = conv3x3_s2(Kernels::Cpu, &x, &k, &b, false).unwrap();
            let theirs = x
                .conv2d(&k, 1, 2, 1, 1)
                .unwrap()
                .broadcast_add(&b.reshape((1, 4, 1, 1)).unwrap())
                .unwrap();
            assert_eq!(ours.dims(), theirs.dims(), "{h}x{w}");
            assert!(max_abs_diff(&ours, &theirs) < 1e-4, "{h}x{w}");
        }
    }

    #[test]
    fn gradients_match_finite_differences_on_odd_maps() {
        let dev = Device::Cpu;
        let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (1, 2, 5, 7), &dev).unwrap()).unwrap();
        let k = Var::from_tensor(&Tensor::randn(0f32, 1.0, (3, 2, 3, 3), &dev).unwrap()).unwrap();
        let b = Tensor::zeros(3, candle_core::DType::F32, &dev).unwrap();
        assert_gradients_match_finite_differences(
            |x, k| sum_of_squares(&conv3x3_s2(Kernels::Cpu, x, k, &b, false).unwrap()),
            &x,
            &k,
            |n| [0, 5, n / 2, n - 1],
            "3x3/2",
        );
    }
}
