//! [`Kernels::Candle`](super::Kernels::Candle): every operation of the seam composed from
//! candle's and candle-nn's ops, so that candle's autograd gives each backward and any device
//! runs it. The same arithmetic as the CPU kernels up to the order of additions (and the
//! exponential's last ulp), which `tests/policy_candle_path.rs` bounds.

use std::ops::Range;

use candle_core::{Error, Result, Tensor, D};

use super::conv::{check_shapes, conv2d_composed, ConvGeometry};

/// `relu?(x · W[rows]ᵀ + b[rows])` on the last dimension of `x` (…, in).
pub(super) fn linear_rows(
    x: &Tensor,
    w: &Tensor,
    b: &Tensor,
    rows: Option<Range<usize>>,
    relu: bool,
) -> Result<Tensor> {
    let (rows, k) = super::train_linear::linear_rows_of("linear", x, w, b, rows)?;
    let n = rows.len();
    let wb = w.narrow(0, rows.start, n)?;
    let bb = b.narrow(0, rows.start, n)?;
    let mut dims = x.dims().to_vec();
    let flat = x.reshape((x.elem_count() / k.max(1), k))?;
    let y = flat.matmul(&wb.t()?)?.broadcast_add(&bb)?;
    *dims.last_mut().expect("checked rank") = n;
    if relu { relu_of(&y)? } else { y }.reshape(dims)
}

/// `relu?(x · Wᵀ + b)` of a frozen layer, `weight_t` the transposed weight (in, out).
pub(super) fn frozen_linear(
    x: &Tensor,
    weight_t: &Tensor,
    bias: &Tensor,
    relu: bool,
) -> Result<Tensor> {
    let y = x.matmul(weight_t)?.broadcast_add(bias)?;
    if relu {
        relu_of(&y)
    } else {
        Ok(y)
    }
}

/// ReLU with PyTorch's gradient, `g · (x > 0)`, as the CPU kernels have it: candle's `relu`
/// passes the gradient at exactly 0 too (`x ≥ 0`), which a convolution of a zero patch with
/// a zero shift reaches. The constant mask makes the difference; the forward is `relu(x)`.
pub(super) fn relu_of(x: &Tensor) -> Result<Tensor> {
    let positive = x.gt(0f64)?.to_dtype(x.dtype())?;
    x.relu()?.mul(&positive)
}

/// `x · mask` for a constant mask of `x`'s elements.
pub(super) fn mul_by_constant(x: &Tensor, mask: Vec<f32>) -> Result<Tensor> {
    if mask.len() != x.elem_count() {
        return Err(Error::Msg(format!(
            "a mask of {} elements for a tensor of {:?}",
            mask.len(),
            x.dims()
        )));
    }
    let m = Tensor::from_vec(mask, x.shape(), x.device())?.to_dtype(x.dtype())?;
    x.mul(&m)
}

/// Multi-head attention's core (see [`super::Kernels::attention`]).
pub(crate) fn attention(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    heads: usize,
    mask: Option<&Tensor>,
    drop: Option<Vec<f32>>,
) -> Result<Tensor> {
    let (b, lq, d) = q.dims3()?;
    if heads == 0 || !d.is_multiple_of(heads) || k.dims() != v.dims() || k.dim(0)? != b {
        return Err(Error::Msg(format!(
            "attention: queries {:?}, keys {:?}, values {:?}, {heads} heads",
            q.dims(),
            k.dims(),
            v.dims()
        )));
    }
    let hd = d / heads;
    let split = |x: &Tensor| -> Result<Tensor> {
        let l = x.dim(1)?;
        x.reshape((b, l, heads, hd))?.transpose(1, 2)?.contiguous()
    };
    let qh = (split(q)? / (hd as f64).sqrt())?;
    let mut scores = qh.matmul(&split(k)?.t()?)?;
    if let Some(m) = mask {
        scores = scores.broadcast_add(&m.reshape((b, 1, 1, m.elem_count() / b))?)?;
    }
    let mut p = candle_nn::ops::softmax(&scores, D::Minus1)?;
    if let Some(drop) = drop {
        p = mul_by_constant(&p, drop)?;
    }
    p.matmul(&split(v)?)?.transpose(1, 2)?.reshape((b, lq, d))
}

/// `relu?(scale · conv2d(x, w) + shift)` from composed ops: the scale folded into the weight
/// (a constant), im2col from pad / narrow / stack, one matmul. candle's own `conv2d` is not
/// used in training: its backward gives the wrong shape on odd feature maps.
pub(super) fn conv_affine_act(
    x: &Tensor,
    w: &Tensor,
    scale: Option<&Tensor>,
    shift: &Tensor,
    g: ConvGeometry,
    relu: bool,
) -> Result<Tensor> {
    let (o, ..) = check_shapes(x, w, g)?;
    for (t, name) in [(Some(shift), "shift"), (scale, "scale")] {
        if let Some(t) = t.filter(|t| t.elem_count() != o) {
            return Err(Error::Msg(format!(
                "convolution {name} {:?} does not fit {o} output channels",
                t.dims()
            )));
        }
    }
    let w = match scale {
        Some(s) => w.broadcast_mul(&s.detach().reshape((o, 1, 1, 1))?)?,
        None => w.clone(),
    };
    let y = conv2d_composed(x, &w, g)?;
    let y = y.broadcast_add(&shift.reshape((1, o, 1, 1))?)?;
    if relu {
        relu_of(&y)
    } else {
        Ok(y)
    }
}

/// The stem max-pool for inference: candle's `max_pool2d` on the zero-padded map (exact for
/// the non-negative post-ReLU input it gets).
pub(super) fn max_pool_3x3_s2(x: &Tensor) -> Result<Tensor> {
    x.pad_with_zeros(2, 1, 1)?
        .pad_with_zeros(3, 1, 1)?
        .max_pool2d_with_stride((3, 3), (2, 2))
}
