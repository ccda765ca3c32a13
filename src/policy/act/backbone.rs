//! torchvision ResNet18 trunk (`conv1 … layer4`, no pooling head) with LeRobot's frozen batch
//! norm. For inference every FrozenBatchNorm2d is folded into the preceding convolution at load
//! (`W' = W·scale`, `b' = shift`); for training the conv weights stay trainable and the frozen
//! norm is applied as a fixed affine map.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

/// A bias-free convolution followed by a frozen batch norm.
#[derive(Debug, Clone)]
struct ConvBn {
    weight: Tensor,
    /// Per-channel (scale, shift) of the frozen norm, shaped (1, C, 1, 1).
    scale: Tensor,
    shift: Tensor,
    /// Folded weights and bias (inference).
    folded: Option<(Tensor, Tensor)>,
    stride: usize,
    padding: usize,
}

impl ConvBn {
    fn new(
        vb_conv: VarBuilder,
        vb_bn: VarBuilder,
        shape: (usize, usize, usize, usize),
        stride: usize,
        padding: usize,
        fold: bool,
    ) -> Result<ConvBn> {
        let weight = vb_conv.get(shape, "weight")?;
        let c = shape.0;
        let w = vb_bn.get(c, "weight")?;
        let b = vb_bn.get(c, "bias")?;
        let rm = vb_bn.get(c, "running_mean")?;
        let rv = vb_bn.get(c, "running_var")?;
        let scale = w.mul(&(rv + 1e-5)?.sqrt()?.recip()?)?;
        let shift = (b - rm.mul(&scale)?)?;
        let folded = if fold {
            let fw = weight
                .broadcast_mul(&scale.reshape((c, 1, 1, 1))?)?
                .contiguous()?;
            Some((fw.detach(), shift.detach().reshape((1, c, 1, 1))?))
        } else {
            None
        };
        Ok(ConvBn {
            weight,
            scale: scale.detach().reshape((1, c, 1, 1))?,
            shift: shift.detach().reshape((1, c, 1, 1))?,
            folded,
            stride,
            padding,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        match &self.folded {
            Some((w, b)) => x
                .conv2d(w, self.padding, self.stride, 1, 1)?
                .broadcast_add(b),
            None => x
                .conv2d(&self.weight, self.padding, self.stride, 1, 1)?
                .broadcast_mul(&self.scale)?
                .broadcast_add(&self.shift),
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
    ) -> Result<BasicBlock> {
        let c1 = ConvBn::new(
            vb.pp("conv1"),
            vb.pp("bn1"),
            (cout, cin, 3, 3),
            stride,
            1,
            fold,
        )?;
        let c2 = ConvBn::new(vb.pp("conv2"), vb.pp("bn2"), (cout, cout, 3, 3), 1, 1, fold)?;
        let down = if stride != 1 || cin != cout {
            Some(ConvBn::new(
                vb.pp("downsample").pp("0"),
                vb.pp("downsample").pp("1"),
                (cout, cin, 1, 1),
                stride,
                0,
                fold,
            )?)
        } else {
            None
        };
        Ok(BasicBlock { c1, c2, down })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let out = self.c2.forward(&self.c1.forward(x)?.relu()?)?;
        let idt = match &self.down {
            Some(d) => d.forward(x)?,
            None => x.clone(),
        };
        (out + idt)?.relu()
    }
}

/// ResNet18 up to `layer4`: (B, 3, H, W) → (B, 512, ⌈H/32⌉, ⌈W/32⌉).
#[derive(Debug, Clone)]
pub struct Resnet18 {
    stem: ConvBn,
    blocks: Vec<BasicBlock>,
}

impl Resnet18 {
    /// `vb` points at `model.backbone`. `fold`: fold the frozen norms (inference).
    pub fn new(vb: VarBuilder, fold: bool) -> Result<Resnet18> {
        let stem = ConvBn::new(vb.pp("conv1"), vb.pp("bn1"), (64, 3, 7, 7), 2, 3, fold)?;
        let mut blocks = Vec::new();
        let mut cin = 64;
        for (l, cout) in [(1usize, 64usize), (2, 128), (3, 256), (4, 512)] {
            let stride = if l == 1 { 1 } else { 2 };
            let layer = vb.pp(format!("layer{l}"));
            blocks.push(BasicBlock::new(layer.pp("0"), cin, cout, stride, fold)?);
            blocks.push(BasicBlock::new(layer.pp("1"), cout, cout, 1, fold)?);
            cin = cout;
        }
        Ok(Resnet18 { stem, blocks })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let x = self.stem.forward(x)?.relu()?;
        // maxpool 3×3 / 2 / pad 1: zero padding is exact because the input is post-ReLU.
        let x = x.pad_with_zeros(2, 1, 1)?.pad_with_zeros(3, 1, 1)?;
        let mut x = x.max_pool2d_with_stride((3, 3), (2, 2))?;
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
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    #[test]
    fn folded_and_unfolded_agree_and_shapes_follow_ceil() {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        Resnet18::new(vb.clone(), false).unwrap(); // creates the variables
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
        let raw = Resnet18::new(vb.clone(), false).unwrap();
        let folded = Resnet18::new(vb, true).unwrap();
        let x = Tensor::rand(0f32, 1f32, (1, 3, 40, 70), &dev).unwrap();
        let a = raw.forward(&x).unwrap();
        let b = folded.forward(&x).unwrap();
        assert_eq!(a.dims(), &[1, 512, resnet18_out(40), resnet18_out(70)]);
        assert_eq!(
            (resnet18_out(480), resnet18_out(640), resnet18_out(96)),
            (15, 20, 3)
        );
        let diff = (a - &b)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        let scale = b
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert!(
            scale > 0.0 && diff <= 1e-4 * scale.max(1.0),
            "diff {diff} scale {scale}"
        );
    }
}
