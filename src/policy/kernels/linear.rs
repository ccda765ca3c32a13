//! The linear layer of the models, `relu?(x Wᵀ + b)` on the last dimension, in the form its
//! [`Kernels`] and its weights call for: trainable weights go through
//! [`Kernels::linear_rows`]; frozen ones (a loaded checkpoint) are transposed once into a
//! contiguous (in, out) matrix, which the matmul reads row by row (about twice as fast on CPU
//! for the few-token shapes of inference), and on the CPU also packed for the few-row kernel
//! ([`super::thin_gemm`]).

use std::sync::Arc;

use candle_core::{Result, Tensor};

use super::thin_gemm::{FrozenLinear, PackedLinear};
use super::{candle_ops, Kernels};

/// `y = x Wᵀ + b` on the last dimension, for inputs of any rank.
#[derive(Debug, Clone)]
pub struct Linear {
    pub weight: Tensor,
    pub bias: Tensor,
    kernels: Kernels,
    /// Frozen weights: the weight transposed, `(in, out)` contiguous. None when trainable.
    weight_t: Option<Tensor>,
    /// Frozen weights on a CPU with AVX-512 or AVX2 + FMA (CPU kernels): the weight and bias
    /// packed for the few-row kernel, used up to [`super::thin_gemm::MAX_ROWS`] rows.
    packed: Option<Arc<PackedLinear>>,
}

impl Linear {
    /// A linear layer of `weight` `(out, in)` and `bias` `(out)`. Tensors that carry a
    /// gradient (training variables or ops on them) are used as they are; constant ones are
    /// transposed and packed once here.
    pub fn new(kernels: Kernels, weight: Tensor, bias: Tensor) -> Result<Linear> {
        if weight.track_op() || bias.track_op() {
            return Ok(Linear {
                weight,
                bias,
                kernels,
                weight_t: None,
                packed: None,
            });
        }
        let weight_t = weight.t()?.contiguous()?;
        let packed = if kernels.is_fast() {
            let (k, n) = weight_t.dims2()?;
            let w: Vec<f32> = weight_t.flatten_all()?.to_vec1()?;
            PackedLinear::new(&w, k, n, &bias.to_vec1()?).map(Arc::new)
        } else {
            None
        };
        Ok(Linear {
            weight,
            bias,
            kernels,
            weight_t: Some(weight_t),
            packed,
        })
    }

    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_act(x, false)
    }

    /// `relu?(x Wᵀ + b)`; the CPU kernels apply the ReLU in their store.
    pub fn forward_act(&self, x: &Tensor, relu: bool) -> Result<Tensor> {
        let Some(wt) = &self.weight_t else {
            return self
                .kernels
                .linear_rows(x, &self.weight, &self.bias, None, relu);
        };
        let dims = x.dims().to_vec();
        let last = dims[dims.len() - 1];
        let rows = x.elem_count() / last.max(1);
        let mut out = dims;
        let n = out.len();
        out[n - 1] = self.bias.dim(0)?;
        let flat = x.reshape((rows, last))?;
        let y = match self.kernels {
            Kernels::Cpu => {
                let op = FrozenLinear {
                    packed: self.packed.clone(),
                    weight_t: wt.clone(),
                    bias: self.bias.clone(),
                    relu,
                };
                flat.contiguous()?.apply_op1(op)?
            }
            Kernels::Candle => candle_ops::frozen_linear(&flat, wt, &self.bias, relu)?,
        };
        y.reshape(out)
    }
}
