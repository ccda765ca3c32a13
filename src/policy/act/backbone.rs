//! torchvision ResNet18 trunk (`conv1 … layer4`, no pooling head) with LeRobot's frozen batch
//! norm. For inference every FrozenBatchNorm2d is folded into the preceding convolution at load
//! (`W' = W·scale`, `b' = shift`) and the convolutions run as [`FrozenConv`] (bias, residual
//! add and ReLU fused); for training the conv weights stay trainable and each convolution runs
//! with its frozen norm (a constant per-channel scale and shift) and ReLU as one operation
//! ([`Kernels::conv_bn_act`]), as do the residual add + ReLU and the stem max-pool.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use crate::policy::kernels::{ConvGeometry, FrozenConv, Kernels};

/// A bias-free convolution followed by a frozen batch norm.
#[derive(Debug, Clone)]
enum ConvBn {
    /// Norm folded into the weights (inference).
    Folded(FrozenConv),
    /// Trainable weight (O, C, k, k) and the frozen norm's tensors. The norm's scale and shift
    /// are derived at each forward: the trainer sets (initialises, loads, resumes) the norm's
    /// variables after the model is built, and a copy taken here would miss that.
    Trainable {
        weight: Tensor,
        norm: FrozenNorm,
        geometry: ConvGeometry,
        kernels: Kernels,
    },
}

/// A FrozenBatchNorm2d's four per-channel tensors, (O) each.
#[derive(Debug, Clone)]
struct FrozenNorm {
    weight: Tensor,
    bias: Tensor,
    running_mean: Tensor,
    running_var: Tensor,
}

impl FrozenNorm {
    fn new(vb: VarBuilder, c: usize) -> Result<FrozenNorm> {
        Ok(FrozenNorm {
            weight: vb.get(c, "weight")?,
            bias: vb.get(c, "bias")?,
            running_mean: vb.get(c, "running_mean")?,
            running_var: vb.get(c, "running_var")?,
        })
    }

    /// `(scale, shift)` with `bn(x) = x·scale + shift`, detached (the norm is frozen).
    fn affine(&self) -> Result<(Tensor, Tensor)> {
        let scale = self
            .weight
            .mul(&(&self.running_var + 1e-5)?.sqrt()?.recip()?)?
            .detach();
        let shift = (&self.bias - self.running_mean.mul(&scale)?)?.detach();
        Ok((scale, shift))
    }
}

impl ConvBn {
    fn new(
        vb_conv: VarBuilder,
        vb_bn: VarBuilder,
        shape: (usize, usize, usize, usize),
        geometry: ConvGeometry,
        fold: bool,
        kernels: Kernels,
    ) -> Result<ConvBn> {
        let weight = vb_conv.get(shape, "weight")?;
        let c = shape.0;
        let norm = FrozenNorm::new(vb_bn, c)?;
        if fold {
            let (scale, shift) = norm.affine()?;
            let fw = weight
                .detach()
                .broadcast_mul(&scale.reshape((c, 1, 1, 1))?)?;
            Ok(ConvBn::Folded(kernels.frozen_conv(&fw, &shift, geometry)?))
        } else {
            Ok(ConvBn::Trainable {
                weight,
                norm,
                geometry,
                kernels,
            })
        }
    }

    /// `relu?(bn(conv(x)) + residual?)`.
    fn forward(&self, x: &Tensor, residual: Option<&Tensor>, relu: bool) -> Result<Tensor> {
        match self {
            ConvBn::Folded(conv) => conv.forward(x, residual, relu),
            ConvBn::Trainable {
                weight,
                norm,
                geometry,
                kernels: k,
            } => {
                let (scale, shift) = norm.affine()?;
                let (scale, shift) = (Some(&scale), &shift);
                match residual {
                    None => k.conv_bn_act(x, weight, scale, shift, *geometry, relu),
                    Some(r) => {
                        let y = k.conv_bn_act(x, weight, scale, shift, *geometry, false)?;
                        if relu {
                            k.add_relu(&y, r)
                        } else {
                            y + r
                        }
                    }
                }
            }
        }
    }
}

#[derive(Debug, Clone)]
struct BasicBlock {
    c1: ConvBn,
    c2: ConvBn,
    down: Option<ConvBn>,
}

impl BasicBlock {
    fn new(
        vb: VarBuilder,
        cin: usize,
        cout: usize,
        stride: usize,
        fold: bool,
        k: Kernels,
    ) -> Result<BasicBlock> {
        let c1 = ConvBn::new(
            vb.pp("conv1"),
            vb.pp("bn1"),
            (cout, cin, 3, 3),
            ConvGeometry::new(3, stride, 1),
            fold,
            k,
        )?;
        let c2 = ConvBn::new(
            vb.pp("conv2"),
            vb.pp("bn2"),
            (cout, cout, 3, 3),
            ConvGeometry::new(3, 1, 1),
            fold,
            k,
        )?;
        let down = if stride != 1 || cin != cout {
            Some(ConvBn::new(
                vb.pp("downsample").pp("0"),
                vb.pp("downsample").pp("1"),
                (cout, cin, 1, 1),
                ConvGeometry::new(1, stride, 0),
                fold,
                k,
            )?)
        } else {
            None
        };
        Ok(BasicBlock { c1, c2, down })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let h = self.c1.forward(x, None, true)?;
        let idt = match &self.down {
            Some(d) => d.forward(x, None, false)?,
            None => x.clone(),
        };
        self.c2.forward(&h, Some(&idt), true)
    }
}

/// ResNet18 up to `layer4`: (B, 3, H, W) → (B, 512, ⌈H/32⌉, ⌈W/32⌉).
#[derive(Debug, Clone)]
pub struct Resnet18 {
    stem: ConvBn,
    blocks: Vec<BasicBlock>,
    /// Use the max-pool with a backward pass.
    train: bool,
    kernels: Kernels,
}

impl Resnet18 {
    /// `vb` points at `model.backbone`. `fold`: fold the frozen norms (inference).
    pub fn new(vb: VarBuilder, fold: bool, k: Kernels) -> Result<Resnet18> {
        let stem = ConvBn::new(
            vb.pp("conv1"),
            vb.pp("bn1"),
            (64, 3, 7, 7),
            ConvGeometry::new(7, 2, 3),
            fold,
            k,
        )?;
        let mut blocks = Vec::new();
        let mut cin = 64;
        for (l, cout) in [(1usize, 64usize), (2, 128), (3, 256), (4, 512)] {
            let stride = if l == 1 { 1 } else { 2 };
            let layer = vb.pp(format!("layer{l}"));
            blocks.push(BasicBlock::new(layer.pp("0"), cin, cout, stride, fold, k)?);
            blocks.push(BasicBlock::new(layer.pp("1"), cout, cout, 1, fold, k)?);
            cin = cout;
        }
        Ok(Resnet18 {
            stem,
            blocks,
            train: !fold,
            kernels: k,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let x = self.stem.forward(x, None, true)?;
        // maxpool 3×3 / 2 / pad 1 of the post-ReLU stem output.
        let mut x = self.kernels.max_pool_3x3_s2(&x, self.train)?;
        for b in &self.blocks {
            x = b.forward(&x)?;
        }
        Ok(x)
    }
}

/// Feature-map size of ResNet18 for an input side: five stride-2 stages, each ⌈n/2⌉.
pub fn resnet18_out(n: usize) -> usize {
    let mut n = n;
    for _ in 0..5 {
        n = n.div_ceil(2);
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::act::test_util::{assert_close_relative, sum_of_squares};
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn folded_and_unfolded_agree_and_shapes_follow_ceil() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        // Built before the variables are set, as the trainer does: the training graph must
        // see the values set afterwards.
        let raw = Resnet18::new(vb.clone(), false, Kernels::Cpu).unwrap();
        // Non-trivial frozen statistics.
        for (name, var) in vm.data().lock().unwrap().iter() {
            if name.ends_with("running_var") {
                var.set(&(var.as_tensor().ones_like().unwrap() * 0.5).unwrap())
                    .unwrap();
            } else if name.ends_with("running_mean") {
                var.set(&(var.as_tensor().ones_like().unwrap() * 0.1).unwrap())
                    .unwrap();
            } else if name.contains("bn") || name.contains("downsample.1") {
                let t = var.as_tensor().ones_like().unwrap();
                let v = if name.ends_with("bias") {
                    (t * 0.05).unwrap()
                } else {
                    t
                };
                var.set(&v).unwrap();
            } else if name.contains("conv") {
                let t = var.as_tensor();
                var.set(&Tensor::randn(0f32, 0.05, t.shape(), &dev).unwrap())
                    .unwrap();
            }
        }
        let folded = Resnet18::new(vb, true, Kernels::Cpu).unwrap();
        let x = Tensor::rand(0f32, 1f32, (1, 3, 40, 70), &dev).unwrap();
        let a = raw.forward(&x).unwrap();
        let b = folded.forward(&x).unwrap();
        assert_eq!(a.dims(), &[1, 512, resnet18_out(40), resnet18_out(70)]);
        assert_eq!(
            (resnet18_out(480), resnet18_out(640), resnet18_out(96)),
            (15, 20, 3)
        );
        assert_close_relative(&a, &b, 1e-4, "raw vs folded");
        // Both equal the plain candle conv2d + frozen-norm ResNet18, batch 1 and 2, odd sizes.
        for (bsz, h, w) in [(1, 40, 70), (2, 33, 45)] {
            let x = Tensor::rand(0f32, 1f32, (bsz, 3, h, w), &dev).unwrap();
            let want = reference_forward(&vm, &x);
            for got in [raw.forward(&x).unwrap(), folded.forward(&x).unwrap()] {
                assert_close_relative(&got, &want, 1e-4, &format!("{bsz}×{h}×{w}"));
            }
        }
    }

    #[test]
    fn trainable_backbone_gradients_reach_every_conv_weight_on_odd_maps() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        let net = Resnet18::new(vb, false, Kernels::Cpu).unwrap();
        let x = Tensor::rand(0f32, 1f32, (2, 3, 37, 45), &dev).unwrap();
        let y = net.forward(&x).unwrap();
        assert_eq!(y.dims(), &[2, 512, 2, 2]);
        let grads = sum_of_squares(&y).backward().unwrap();
        let data = vm.data().lock().unwrap();
        for (name, var) in data.iter().filter(|(n, _)| n.ends_with("weight")) {
            if var.as_tensor().rank() == 4 {
                let g = grads.get(var.as_tensor());
                assert!(g.is_some(), "no gradient for {name}");
                assert_eq!(g.unwrap().dims(), var.as_tensor().dims(), "{name}");
            }
        }
    }

    /// ResNet18 as it was computed before the im2col kernels: candle's conv2d, the frozen norm
    /// as a separate affine map, candle's max-pool.
    fn reference_forward(vm: &VarMap, x: &Tensor) -> Tensor {
        let data = vm.data().lock().unwrap();
        let t = |n: &str| data[n].as_tensor().clone();
        let conv_bn = |x: &Tensor, conv: &str, bn: &str, stride: usize, pad: usize| {
            let scale = t(&format!("{bn}.weight"))
                .div(
                    &(t(&format!("{bn}.running_var")) + 1e-5)
                        .unwrap()
                        .sqrt()
                        .unwrap(),
                )
                .unwrap();
            let shift =
                (t(&format!("{bn}.bias")) - t(&format!("{bn}.running_mean")).mul(&scale)).unwrap();
            let c = scale.dim(0).unwrap();
            x.conv2d(&t(&format!("{conv}.weight")), pad, stride, 1, 1)
                .unwrap()
                .broadcast_mul(&scale.reshape((1, c, 1, 1)).unwrap())
                .unwrap()
                .broadcast_add(&shift.reshape((1, c, 1, 1)).unwrap())
                .unwrap()
        };
        let x = conv_bn(x, "conv1", "bn1", 2, 3).relu().unwrap();
        let mut x = x
            .pad_with_zeros(2, 1, 1)
            .unwrap()
            .pad_with_zeros(3, 1, 1)
            .unwrap()
            .max_pool2d_with_stride((3, 3), (2, 2))
            .unwrap();
        for l in 1..=4 {
            for b in 0..2 {
                let p = format!("layer{l}.{b}");
                let stride = if l > 1 && b == 0 { 2 } else { 1 };
                let h = conv_bn(&x, &format!("{p}.conv1"), &format!("{p}.bn1"), stride, 1)
                    .relu()
                    .unwrap();
                let h = conv_bn(&h, &format!("{p}.conv2"), &format!("{p}.bn2"), 1, 1);
                let idt = if l > 1 && b == 0 {
                    conv_bn(
                        &x,
                        &format!("{p}.downsample.0"),
                        &format!("{p}.downsample.1"),
                        2,
                        0,
                    )
                } else {
                    x.clone()
                };
                x = (h + idt).unwrap().relu().unwrap();
            }
        }
        x
    }
}
