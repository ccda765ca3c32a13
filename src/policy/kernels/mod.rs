//! The compute kernels of the policies, behind one seam. [`Kernels`] is chosen once, from the
//! device and dtype a model is built on, and offers the few operations the model files are
//! written in: linear layers ([`Linear`], [`Kernels::linear_rows`]), convolution with a
//! frozen batch norm and activation ([`Kernels::conv_bn_act`], [`FrozenConv`]), the residual
//! add + ReLU and the stem max-pool, attention's core, layer norm, softmax, dropout, the
//! backward pass, and (through [`Kernels::is_fast`]) AdamW's update.
//!
//! - [`Kernels::Cpu`]: the hand-written f32 kernels of this module (im2col / Winograd
//!   convolutions, packed few-row products, fused nodes with hand-written backward passes,
//!   gradients set aside from candle's accumulation). CPU and f32 only; bit-for-bit what the
//!   LeRobot parity tests and the training invariants check.
//! - [`Kernels::Candle`]: candle's and candle-nn's own ops only, autograd giving every
//!   backward ([`candle_ops`]). Any device and dtype: CUDA runs it, and a test runs it on the
//!   CPU against the fast path (`tests/policy_candle_path.rs`).

use std::ops::Range;

use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Result, Tensor};

pub(crate) mod buffers;
pub(crate) mod candle_ops;
pub(crate) mod conv;
pub(crate) mod cpu_f32;
pub(crate) mod dropout_mask;
pub(crate) mod frozen_conv;
pub(crate) mod fused;
pub(crate) mod fused_conv;
pub(crate) mod gemm;
pub(crate) mod grads_aside;
pub(crate) mod linear;
pub(crate) mod pool;
pub(crate) mod simd;
pub(crate) mod softmax;
pub(crate) mod thin_gemm;
pub(crate) mod train_attention;
pub(crate) mod train_linear;
pub(crate) mod transpose;
pub(crate) mod winograd;
pub(crate) mod winograd_train;

pub use conv::ConvGeometry;
pub use frozen_conv::FrozenConv;
pub use linear::Linear;

/// Which implementation of every operation a model uses; see the module documentation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernels {
    /// The hand-written CPU f32 kernels.
    Cpu,
    /// candle's ops, on any device.
    Candle,
}

impl Kernels {
    /// The fast kernels for f32 on the CPU, candle's ops anywhere else.
    pub fn select(device: &Device, dtype: DType) -> Kernels {
        if device.is_cpu() && dtype == DType::F32 {
            Kernels::Cpu
        } else {
            Kernels::Candle
        }
    }

    /// Whether these are the hand-written CPU kernels.
    pub fn is_fast(self) -> bool {
        self == Kernels::Cpu
    }

    /// A trainable linear layer on the last dimension, `relu?(x · W[rows]ᵀ + b[rows])`, for
    /// `w` (R, in) and `b` (R); `rows` ⊂ 0..R picks a block of them (attention's q, k, v
    /// projections in `in_proj_weight`), `None` all.
    pub fn linear_rows(
        self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        rows: Option<Range<usize>>,
        relu: bool,
    ) -> Result<Tensor> {
        match self {
            Kernels::Cpu => train_linear::train_linear(x, w, b, rows, relu),
            Kernels::Candle => candle_ops::linear_rows(x, w, b, rows, relu),
        }
    }

    /// Layer norm over the last dimension; `train`: with a backward pass.
    pub fn layer_norm(
        self,
        x: &Tensor,
        w: &Tensor,
        b: &Tensor,
        eps: f32,
        train: bool,
    ) -> Result<Tensor> {
        match (self, train) {
            (Kernels::Cpu, true) => fused::layer_norm(x, w, b, eps),
            (_, false) => candle_nn::ops::layer_norm(&x.contiguous()?, w, b, eps),
            (Kernels::Candle, true) => candle_nn::ops::layer_norm_slow(x, w, b, eps),
        }
    }

    /// Softmax over the last dimension; `train`: with a backward pass (inference takes the
    /// faster forward-only kernels).
    pub fn softmax_last_dim(self, x: &Tensor, train: bool) -> Result<Tensor> {
        match (self, train) {
            (Kernels::Cpu, false) => softmax::softmax_last_dim(x),
            (Kernels::Cpu, true) => fused::softmax_last_dim(x),
            (Kernels::Candle, false) => candle_nn::ops::softmax_last_dim(x),
            (Kernels::Candle, true) => candle_nn::ops::softmax(x, candle_core::D::Minus1),
        }
    }

    /// Training attention's core from projected `q` (B, Lq, D), `k`, `v` (B, Lk, D), heads
    /// interleaved along D: `softmax(Q·Kᵀ/√hd + mask) ∘ drop · V` → (B, Lq, D). `mask`:
    /// additive, B·Lk values; `drop`: B·H·Lq·Lk dropout factors.
    pub fn attention(
        self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        heads: usize,
        mask: Option<&Tensor>,
        drop: Option<Vec<f32>>,
    ) -> Result<Tensor> {
        match self {
            Kernels::Cpu => train_attention::attention(q, k, v, heads, mask, drop),
            Kernels::Candle => candle_ops::attention(q, k, v, heads, mask, drop),
        }
    }

    /// `x · mask` for a constant dropout mask of `x`'s elements (identity without one).
    pub fn dropout(self, x: &Tensor, mask: Option<Vec<f32>>) -> Result<Tensor> {
        match (mask, self) {
            (None, _) => Ok(x.clone()),
            (Some(m), Kernels::Cpu) => fused::mul_by_constant(x, m),
            (Some(m), Kernels::Candle) => candle_ops::mul_by_constant(x, m),
        }
    }

    /// `x + b` with `b` broadcast (biases, position tables).
    pub fn broadcast_add(self, x: &Tensor, b: &Tensor) -> Result<Tensor> {
        match self {
            Kernels::Cpu => fused::broadcast_add(x, b),
            Kernels::Candle => x.broadcast_add(b),
        }
    }

    /// A trainable convolution with a per-channel affine map and activation,
    /// `relu?(scale · conv2d(x, w) + shift)`: `scale` a frozen batch norm's (a constant; none
    /// = 1), `shift` its shift or a trainable bias. x: (B, C, H, W), w: (O, C, k, k).
    pub fn conv_bn_act(
        self,
        x: &Tensor,
        w: &Tensor,
        scale: Option<&Tensor>,
        shift: &Tensor,
        geometry: ConvGeometry,
        relu: bool,
    ) -> Result<Tensor> {
        match self {
            Kernels::Cpu => fused_conv::conv_affine_act(x, w, scale, shift, geometry, relu),
            Kernels::Candle => candle_ops::conv_affine_act(x, w, scale, shift, geometry, relu),
        }
    }

    /// A convolution with constant weight (O, C, k, k) and bias (O), for inference.
    pub fn frozen_conv(
        self,
        weight: &Tensor,
        bias: &Tensor,
        geometry: ConvGeometry,
    ) -> Result<FrozenConv> {
        FrozenConv::with_packing(weight, bias, geometry, self.is_fast())
    }

    /// A linear layer of `weight` (out, in) and `bias` (out): trainable when either carries a
    /// gradient, otherwise frozen (and on the CPU packed once).
    pub fn linear(self, weight: Tensor, bias: Tensor) -> Result<Linear> {
        Linear::new(self, weight, bias)
    }

    /// `relu(a + b)` (the residual add of a ResNet block).
    pub fn add_relu(self, a: &Tensor, b: &Tensor) -> Result<Tensor> {
        match self {
            Kernels::Cpu => fused_conv::add_relu(a, b),
            Kernels::Candle => candle_ops::relu_of(&(a + b)?),
        }
    }

    /// ResNet18's stem max-pool, 3×3 / stride 2 / padding 1, of a non-negative (post-ReLU)
    /// map; `train`: with a backward pass.
    pub fn max_pool_3x3_s2(self, x: &Tensor, train: bool) -> Result<Tensor> {
        match (self, train) {
            (Kernels::Cpu, false) => pool::max_pool_3x3_s2(x),
            (Kernels::Cpu, true) => pool::max_pool_3x3_s2_train(x),
            (Kernels::Candle, false) => candle_ops::max_pool_3x3_s2(x),
            (Kernels::Candle, true) => pool::max_pool_3x3_s2_differentiable(x),
        }
    }

    /// The gradients of `loss`; on the CPU path the trainable nodes' parameter gradients are
    /// accumulated in place, outside candle's store ([`grads_aside`]).
    pub fn backward(self, loss: &Tensor) -> Result<GradStore> {
        match self {
            Kernels::Cpu => grads_aside::backward_with_grads_aside(loss),
            Kernels::Candle => loss.backward(),
        }
    }
}
