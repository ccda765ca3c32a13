//! A small CNN for sim-sized images (`vision_backbone: "pact_small"`): a stack of 3×3 stride-2
//! convolutions with bias and ReLU, channel widths from `small_backbone_channels`. Weights live
//! under `model.backbone.layers.{i}` so they can be initialised from a user safetensors file.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

#[derive(Debug, Clone)]
pub struct SmallBackbone {
    convs: Vec<(Tensor, Tensor)>,
}

impl SmallBackbone {
    /// `vb` points at `model.backbone`.
    pub fn new(vb: VarBuilder, channels: &[usize]) -> Result<SmallBackbone> {
        let mut cin = 3;
        let mut convs = Vec::new();
        for (i, &c) in channels.iter().enumerate() {
            let l = vb.pp("layers").pp(i);
            let w = l.get((c, cin, 3, 3), "weight")?;
            let b = l.get(c, "bias")?;
            convs.push((w, b));
            cin = c;
        }
        Ok(SmallBackbone { convs })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut x = x.clone();
        for (w, b) in &self.convs {
            let c = b.dim(0)?;
            x = x
                .conv2d(w, 1, 2, 1, 1)?
                .broadcast_add(&b.reshape((1, c, 1, 1))?)?
                .relu()?;
        }
        Ok(x)
    }

    pub fn out_size(&self, n: usize) -> usize {
        small_out(n, self.convs.len())
    }
}

/// Output side after `layers` 3×3/2/pad-1 convolutions: each maps n ↦ ⌈n/2⌉.
pub fn small_out(n: usize, layers: usize) -> usize {
    let mut n = n;
    for _ in 0..layers {
        n = n.div_ceil(2);
    }
    n
}
