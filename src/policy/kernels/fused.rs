//! Fused layer norm and last-dimension softmax **with a backward pass**, for training on the
//! CPU. candle-nn's fused versions have no backward (gradients through them silently vanish),
//! and the composed versions cost about ten tensor ops, ten allocations and their backward
//! each; these are one op forward and one op backward. CPU f32 only (the seam,
//! [`super::Kernels`], sends other devices to candle's ops); scalars take the composed ops.
//!
//! Layer norm: `y = (x − μ) · r · w + b`, with μ the mean and `r = 1 / √(σ² + ε)` over the
//! last dimension (biased variance, as torch). Backward, with `x̂ = (x − μ) · r` and
//! `ĝ = g · w`: `dx = r · (ĝ − mean(ĝ) − x̂ · mean(ĝ · x̂))`, `dw = Σ g · x̂`, `db = Σ g`.
//!
//! Softmax: `y = exp(x − max) / Σ exp(x − max)`; backward `dx = y · (g − Σ g · y)`.
//!
//! Multiplication by a constant mask (dropout): `y = x · m`, `dx = g · m`.
//!
//! Broadcast add of a parameter (biases, learned position tables): `y = x + b` where `b`'s
//! shape is a run of `x`'s dimensions (`x` viewed as (outer, mid, inner), `b` as (mid)). candle
//! reduces the gradient of a broadcast over leading dimensions with a per-element index
//! computation; here `db` is plain row sums.

use candle_core::{CpuStorage, CustomOp1, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor, D};

use rayon::prelude::*;

use super::cpu_f32::{share_out, storage_slice};

/// Layer norm over the last dimension with weight and bias (both of that dimension's size).
pub fn layer_norm(x: &Tensor, w: &Tensor, b: &Tensor, eps: f32) -> Result<Tensor> {
    if !has_rank(&[x, w, b]) {
        return candle_nn::ops::layer_norm_slow(x, w, b, eps);
    }
    x.contiguous()?
        .apply_op3(&w.contiguous()?, &b.contiguous()?, LayerNormOp { eps })
}

/// Softmax over the last dimension.
pub fn softmax_last_dim(x: &Tensor) -> Result<Tensor> {
    if !has_rank(&[x]) {
        return candle_nn::ops::softmax(x, D::Minus1);
    }
    x.contiguous()?.apply_op1(SoftmaxOp)
}

/// `x + b` with `b` broadcast; `b`'s shape, after dropping leading ones, must equal a run of
/// consecutive dimensions of `x` followed only by ones (a bias `(D)` on `(N, D)`, a channel
/// bias `(1, C, 1)` on `(N, C, HW)`, a position table `(1, T, D)` on `(B, T, D)`); any other
/// broadcast goes to candle's `broadcast_add`.
pub fn broadcast_add(x: &Tensor, b: &Tensor) -> Result<Tensor> {
    match (has_rank(&[x, b]), split_for(x.dims(), b.dims())) {
        (true, Some(split)) => x.contiguous()?.apply_op2(&b.contiguous()?, split),
        _ => x.broadcast_add(b),
    }
}

/// `x · mask` element-wise for a constant `mask` of `x`'s elements (dropout's kept and rescaled
/// entries), as one node whose backward is `g · mask`, for `x` only: candle's `mul` also
/// computes, and accumulates, the gradient of the constant.
pub fn mul_by_constant(x: &Tensor, mask: Vec<f32>) -> Result<Tensor> {
    if mask.len() != x.elem_count() {
        return Err(candle_core::Error::Msg(format!(
            "a mask of {} elements for a tensor of {:?}",
            mask.len(),
            x.dims()
        )));
    }
    if !has_rank(&[x]) {
        return x.mul(&Tensor::from_vec(mask, x.shape(), x.device())?);
    }
    x.contiguous()?
        .apply_op1(ConstantMul(std::sync::Arc::new(mask)))
}

struct ConstantMul(std::sync::Arc<Vec<f32>>);

impl CustomOp1 for ConstantMul {
    fn name(&self) -> &'static str {
        "pact-mul-by-constant"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = storage_slice(s, l, self.name())?;
        let y = if share_out(x.len()) {
            x.par_iter()
                .zip(self.0.par_iter())
                .map(|(x, m)| x * m)
                .collect()
        } else {
            x.iter().zip(self.0.iter()).map(|(x, m)| x * m).collect()
        };
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, _x: &Tensor, _y: &Tensor, g: &Tensor) -> Result<Option<Tensor>> {
        let op = ConstantMul(self.0.clone());
        Ok(Some(g.contiguous()?.apply_op1_no_bwd(&op)?))
    }
}

/// `x` as (outer, mid, inner) with `b` covering `mid`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct BiasSplit {
    outer: usize,
    mid: usize,
    inner: usize,
}

fn split_for(x: &[usize], b: &[usize]) -> Option<BiasSplit> {
    if b.len() > x.len() {
        return None;
    }
    // Align b to x's trailing dimensions, then trim b's ones at both ends.
    let off = x.len() - b.len();
    let first = b.iter().position(|&d| d != 1)?;
    let last = b.iter().rposition(|&d| d != 1)?;
    if (first..=last).any(|i| b[i] != x[off + i]) {
        return None;
    }
    let (lo, hi) = (off + first, off + last + 1);
    Some(BiasSplit {
        outer: x[..lo].iter().product(),
        mid: x[lo..hi].iter().product(),
        inner: x[hi..].iter().product(),
    })
}

impl CustomOp2 for BiasSplit {
    fn name(&self) -> &'static str {
        "pact-broadcast-add"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = storage_slice(s1, l1, self.name())?;
        let b = storage_slice(s2, l2, self.name())?;
        let mut y = x.to_vec();
        for block in y.chunks_exact_mut(self.mid * self.inner) {
            for (run, &bv) in block.chunks_exact_mut(self.inner).zip(b) {
                run.iter_mut().for_each(|v| *v += bv);
            }
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        b: &Tensor,
        _y: &Tensor,
        g: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        // Only for the inputs that need one: a constant position table gets none.
        let db = if b.track_op() {
            Some(
                g.contiguous()?
                    .apply_op1_no_bwd(&SumToMid(*self))?
                    .reshape(b.shape())?,
            )
        } else {
            None
        };
        Ok((x.track_op().then(|| g.clone()), db))
    }
}

/// Σ over outer and inner of an (outer, mid, inner) tensor → (mid).
struct SumToMid(BiasSplit);

impl CustomOp1 for SumToMid {
    fn name(&self) -> &'static str {
        "pact-broadcast-add-grad"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = storage_slice(s, l, self.name())?;
        let BiasSplit { mid, inner, .. } = self.0;
        let mut db = vec![0f32; mid];
        for block in g.chunks_exact(mid * inner) {
            if inner == 1 {
                db.iter_mut().zip(block).for_each(|(d, v)| *d += v);
            } else {
                for (run, d) in block.chunks_exact(inner).zip(db.iter_mut()) {
                    *d += run.iter().sum::<f32>();
                }
            }
        }
        Ok((CpuStorage::F32(db), Shape::from(mid)))
    }
}

/// Whether every tensor has a last dimension (the kernels work row by row).
fn has_rank(ts: &[&Tensor]) -> bool {
    ts.iter().all(|t| t.rank() >= 1)
}

fn last_dim(l: &Layout) -> Result<usize> {
    l.shape()
        .dims()
        .last()
        .copied()
        .filter(|&d| d > 0)
        .ok_or_else(|| candle_core::Error::Msg("fused op on an empty last dimension".into()))
}

/// Mean and reciprocal standard deviation of one row.
fn row_stats(row: &[f32], eps: f32) -> (f32, f32) {
    let n = row.len() as f32;
    let mean = row.iter().sum::<f32>() / n;
    let var = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
    (mean, 1.0 / (var + eps).sqrt())
}

struct LayerNormOp {
    eps: f32,
}

impl CustomOp3 for LayerNormOp {
    fn name(&self) -> &'static str {
        "pact-layer-norm"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = storage_slice(s1, l1, self.name())?;
        let w = storage_slice(s2, l2, self.name())?;
        let b = storage_slice(s3, l3, self.name())?;
        let d = last_dim(l1)?;
        if w.len() != d || b.len() != d {
            return Err(candle_core::Error::Msg(format!(
                "layer norm over {d} features with a weight of {} and a bias of {}",
                w.len(),
                b.len()
            )));
        }
        let mut y = vec![0f32; x.len()];
        let norm = |(row, out): (&[f32], &mut [f32])| {
            let (mean, r) = row_stats(row, self.eps);
            for j in 0..d {
                out[j] = (row[j] - mean) * r * w[j] + b[j];
            }
        };
        if share_out(x.len()) {
            x.par_chunks_exact(d)
                .zip(y.par_chunks_exact_mut(d))
                .for_each(norm);
        } else {
            x.chunks_exact(d).zip(y.chunks_exact_mut(d)).for_each(norm);
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _y: &Tensor,
        g: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let d = x.dim(D::Minus1)?;
        let rows = x.elem_count() / d;
        // One op computes all three gradients into one (rows + 2, d) buffer: dx, then dw, db.
        let packed = x.contiguous()?.apply_op3_no_bwd(
            &w.contiguous()?,
            &g.contiguous()?,
            &LayerNormGradOp { eps: self.eps },
        )?;
        let dx = packed.narrow(0, 0, rows)?.reshape(x.shape())?;
        let dw = packed.narrow(0, rows, 1)?.reshape(d)?;
        let db = packed.narrow(0, rows + 1, 1)?.reshape(d)?;
        Ok((Some(dx), Some(dw), Some(db)))
    }
}

struct LayerNormGradOp {
    eps: f32,
}

/// Rows per block of the layer-norm gradient, each block summing its own share of dw and db.
const LAYER_NORM_GRAD_ROWS: usize = 64;

/// One block of the layer-norm gradient: its rows of x and of the output gradient, then its
/// rows of dx and its share of (dw, db).
type RowsBlock<'a> = ((&'a [f32], &'a [f32]), (&'a mut [f32], &'a mut [f32]));

impl CustomOp3 for LayerNormGradOp {
    fn name(&self) -> &'static str {
        "pact-layer-norm-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let x = storage_slice(s1, l1, self.name())?;
        let w = storage_slice(s2, l2, self.name())?;
        let g = storage_slice(s3, l3, self.name())?;
        let d = last_dim(l1)?;
        let rows = x.len() / d;
        let mut out = vec![0f32; (rows + 2) * d];
        let (dx_all, dwb) = out.split_at_mut(rows * d);
        // Each block of rows sums its share of dw and db apart; the shares are added in block
        // order, so the sums are the same whether the blocks ran on one thread or several.
        let block = LAYER_NORM_GRAD_ROWS * d;
        let mut shares = vec![0f32; rows.div_ceil(LAYER_NORM_GRAD_ROWS) * 2 * d];
        let grad_block = |((xb, gb), (dxb, share)): RowsBlock<'_>| {
            let (dw, db) = share.split_at_mut(d);
            let mut xhat = vec![0f32; d];
            let mut ghat = vec![0f32; d];
            for ((xr, gr), dx) in xb
                .chunks_exact(d)
                .zip(gb.chunks_exact(d))
                .zip(dxb.chunks_exact_mut(d))
            {
                let (mean, r) = row_stats(xr, self.eps);
                let (mut m_g, mut m_gx) = (0f32, 0f32);
                for j in 0..d {
                    xhat[j] = (xr[j] - mean) * r;
                    ghat[j] = gr[j] * w[j];
                    m_g += ghat[j];
                    m_gx += ghat[j] * xhat[j];
                    dw[j] += gr[j] * xhat[j];
                    db[j] += gr[j];
                }
                let (m_g, m_gx) = (m_g / d as f32, m_gx / d as f32);
                for j in 0..d {
                    dx[j] = r * (ghat[j] - m_g - xhat[j] * m_gx);
                }
            }
        };
        if share_out(x.len()) {
            x.par_chunks(block)
                .zip(g.par_chunks(block))
                .zip(
                    dx_all
                        .par_chunks_mut(block)
                        .zip(shares.par_chunks_mut(2 * d)),
                )
                .for_each(grad_block);
        } else {
            x.chunks(block)
                .zip(g.chunks(block))
                .zip(dx_all.chunks_mut(block).zip(shares.chunks_mut(2 * d)))
                .for_each(grad_block);
        }
        for share in shares.chunks_exact(2 * d) {
            dwb.iter_mut().zip(share).for_each(|(t, s)| *t += s);
        }
        Ok((CpuStorage::F32(out), Shape::from((rows + 2, d))))
    }
}

struct SoftmaxOp;

impl CustomOp1 for SoftmaxOp {
    fn name(&self) -> &'static str {
        "pact-softmax"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = storage_slice(s, l, self.name())?;
        let d = last_dim(l)?;
        let mut y = x.to_vec();
        y.chunks_exact_mut(d).for_each(softmax_in_place);
        Ok((CpuStorage::F32(y), l.shape().clone()))
    }

    fn bwd(&self, _x: &Tensor, y: &Tensor, g: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(
            y.contiguous()?
                .apply_op2_no_bwd(&g.contiguous()?, &SoftmaxGradOp)?,
        ))
    }
}

struct SoftmaxGradOp;

impl CustomOp2 for SoftmaxGradOp {
    fn name(&self) -> &'static str {
        "pact-softmax-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let y = storage_slice(s1, l1, self.name())?;
        let g = storage_slice(s2, l2, self.name())?;
        let d = last_dim(l1)?;
        let mut dx = g.to_vec();
        for (yr, gr) in y.chunks_exact(d).zip(dx.chunks_exact_mut(d)) {
            softmax_grad_in_place(yr, gr);
        }
        Ok((CpuStorage::F32(dx), l1.shape().clone()))
    }
}

/// `row ← softmax(row)`: `exp(v − max) / Σ exp(v − max)`.
pub(super) fn softmax_in_place(row: &mut [f32]) {
    let max = row.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0f32;
    for v in row.iter_mut() {
        *v = (*v - max).exp();
        sum += *v;
    }
    let inv = 1.0 / sum;
    row.iter_mut().for_each(|v| *v *= inv);
}

/// `g ← y · (g − Σ g · y)`: the gradient through `y = softmax(x)` of one row.
pub(super) fn softmax_grad_in_place(y: &[f32], g: &mut [f32]) {
    let dot: f32 = y.iter().zip(g.iter()).map(|(a, b)| a * b).sum();
    g.iter_mut().zip(y).for_each(|(g, y)| *g = y * (*g - dot));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::act::test_util::{assert_close_relative, max_abs_diff};
    use candle_core::{Device, Var};

    /// A loss that weights every output differently, so each gradient entry is distinct.
    fn weighted_sum(y: &Tensor, weights: &Tensor) -> Tensor {
        y.mul(weights).unwrap().sum_all().unwrap()
    }

    #[test]
    fn layer_norm_matches_the_composed_ops_forward_and_backward() {
        let dev = Device::Cpu;
        // The last shape is shared out over the threads (when there are several), in 5 blocks
        // of rows for the gradient.
        for shape in [
            vec![3usize, 5, 16],
            vec![7, 1],
            vec![2, 33],
            vec![2, 130, 256],
        ] {
            let d = *shape.last().unwrap();
            let x = Var::from_tensor(
                &(Tensor::randn(0f32, 2.0, shape.as_slice(), &dev).unwrap() + 0.7).unwrap(),
            )
            .unwrap();
            let w = Var::from_tensor(&Tensor::randn(1f32, 0.3, d, &dev).unwrap()).unwrap();
            let b = Var::from_tensor(&Tensor::randn(0f32, 0.3, d, &dev).unwrap()).unwrap();
            let loss_w = Tensor::randn(0f32, 1.0, shape.as_slice(), &dev).unwrap();
            let ours = layer_norm(&x, &w, &b, 1e-5).unwrap();
            let theirs = candle_nn::ops::layer_norm_slow(&x, &w, &b, 1e-5).unwrap();
            assert_close_relative(&ours, &theirs, 5e-6, &format!("{shape:?}"));
            let g1 = weighted_sum(&ours, &loss_w).backward().unwrap();
            let g2 = weighted_sum(&theirs, &loss_w).backward().unwrap();
            for (v, name) in [(&x, "x"), (&w, "w"), (&b, "b")] {
                let a = g1.get(v.as_tensor()).unwrap();
                let e = g2.get(v.as_tensor()).unwrap();
                assert_eq!(a.dims(), e.dims());
                assert_close_relative(a, e, 2e-5, &format!("d{name} {shape:?}"));
            }
        }
    }

    #[test]
    fn softmax_matches_the_composed_ops_forward_and_backward() {
        let dev = Device::Cpu;
        for shape in [vec![2usize, 4, 6, 27], vec![5, 1], vec![3, 50]] {
            let x = Var::from_tensor(&Tensor::randn(0f32, 3.0, shape.as_slice(), &dev).unwrap())
                .unwrap();
            let loss_w = Tensor::randn(0f32, 1.0, shape.as_slice(), &dev).unwrap();
            let ours = softmax_last_dim(&x).unwrap();
            let theirs = candle_nn::ops::softmax(&x, D::Minus1).unwrap();
            assert!(max_abs_diff(&ours, &theirs) < 1e-6, "{shape:?}");
            let g1 = weighted_sum(&ours, &loss_w).backward().unwrap();
            let g2 = weighted_sum(&theirs, &loss_w).backward().unwrap();
            let (a, e) = (
                g1.get(x.as_tensor()).unwrap(),
                g2.get(x.as_tensor()).unwrap(),
            );
            assert!(
                max_abs_diff(a, e) < 1e-5,
                "{shape:?}: {}",
                max_abs_diff(a, e)
            );
        }
    }

    #[test]
    fn non_contiguous_inputs_and_large_logits_are_handled() {
        let dev = Device::Cpu;
        let x = (Tensor::randn(0f32, 1.0, (6, 4), &dev).unwrap() * 200.0)
            .unwrap()
            .t()
            .unwrap();
        let ours = softmax_last_dim(&x).unwrap();
        let theirs = candle_nn::ops::softmax(&x, D::Minus1).unwrap();
        assert!(max_abs_diff(&ours, &theirs) < 1e-6);
        let sums = ours.sum(D::Minus1).unwrap().to_vec1::<f32>().unwrap();
        assert!(sums.iter().all(|s| (s - 1.0).abs() < 1e-5), "{sums:?}");
        let w = Tensor::ones(6, candle_core::DType::F32, &dev).unwrap();
        let b = Tensor::zeros(6, candle_core::DType::F32, &dev).unwrap();
        let ln = layer_norm(&x, &w, &b, 1e-5).unwrap();
        let ln2 = candle_nn::ops::layer_norm_slow(&x, &w, &b, 1e-5).unwrap();
        assert!(max_abs_diff(&ln, &ln2) < 1e-4);
    }

    #[test]
    fn broadcast_add_matches_candle_forward_and_backward() {
        let dev = Device::Cpu;
        let cases: [(&[usize], &[usize]); 5] = [
            (&[6, 5], &[5]),
            (&[2, 3, 4], &[1, 3, 1]),
            (&[2, 3, 4], &[1, 3, 4]),
            (&[4, 3, 2], &[4, 1, 1]),
            (&[2, 7, 3, 5], &[1, 7, 1, 1]),
        ];
        for (xs, bs) in cases {
            assert!(split_for(xs, bs).is_some(), "{xs:?} {bs:?}");
            let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, xs, &dev).unwrap()).unwrap();
            let b = Var::from_tensor(&Tensor::randn(0f32, 1.0, bs, &dev).unwrap()).unwrap();
            let loss_w = Tensor::randn(0f32, 1.0, xs, &dev).unwrap();
            let ours = broadcast_add(&x, &b).unwrap();
            let theirs = x.broadcast_add(&b).unwrap();
            assert_eq!(max_abs_diff(&ours, &theirs), 0.0, "{xs:?} {bs:?}");
            let g1 = weighted_sum(&ours, &loss_w).backward().unwrap();
            let g2 = weighted_sum(&theirs, &loss_w).backward().unwrap();
            for v in [&x, &b] {
                let (a, e) = (
                    g1.get(v.as_tensor()).unwrap(),
                    g2.get(v.as_tensor()).unwrap(),
                );
                assert_eq!(a.dims(), e.dims());
                assert!(max_abs_diff(a, e) < 1e-5, "{xs:?} {bs:?}");
            }
        }
        // Shapes it does not cover still broadcast, through candle.
        assert_eq!(split_for(&[2, 3, 4], &[2, 1, 4]), None);
        let x = Tensor::ones((2, 3, 4), candle_core::DType::F32, &dev).unwrap();
        let b = Tensor::ones((2, 1, 4), candle_core::DType::F32, &dev).unwrap();
        let y = broadcast_add(&x, &b).unwrap();
        assert_eq!(y.sum_all().unwrap().to_scalar::<f32>().unwrap(), 48.0);
    }

    #[test]
    fn a_constant_b_gets_no_gradient_and_x_keeps_its_own() {
        let dev = Device::Cpu;
        let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, 3, 4), &dev).unwrap()).unwrap();
        let pos = Tensor::randn(0f32, 1.0, (1, 3, 4), &dev).unwrap();
        let loss_w = Tensor::randn(0f32, 1.0, (2, 3, 4), &dev).unwrap();
        let grads = weighted_sum(&broadcast_add(&x, &pos).unwrap(), &loss_w)
            .backward()
            .unwrap();
        assert!(grads.get(&pos).is_none());
        assert_eq!(max_abs_diff(grads.get(&x).unwrap(), &loss_w), 0.0);
    }

    #[test]
    fn multiplying_by_a_constant_mask_matches_candle_and_leaves_the_mask_alone() {
        let dev = Device::Cpu;
        let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (3, 7), &dev).unwrap()).unwrap();
        let mask: Vec<f32> = (0..21).map(|i| [0.0, 1.25, 1.25][i % 3]).collect();
        let m = Tensor::from_vec(mask.clone(), (3, 7), &dev).unwrap();
        let loss_w = Tensor::randn(0f32, 1.0, (3, 7), &dev).unwrap();
        let ours = mul_by_constant(&x, mask).unwrap();
        let theirs = x.mul(&m).unwrap();
        assert_eq!(max_abs_diff(&ours, &theirs), 0.0);
        let g1 = weighted_sum(&ours, &loss_w).backward().unwrap();
        let g2 = weighted_sum(&theirs, &loss_w).backward().unwrap();
        assert_eq!(max_abs_diff(g1.get(&x).unwrap(), g2.get(&x).unwrap()), 0.0);
        assert!(g1.get(&m).is_none() && g2.get(&m).is_some());
        assert!(mul_by_constant(&x, vec![1.0; 20]).is_err());
    }

    #[test]
    fn a_weight_of_the_wrong_size_is_an_error() {
        let dev = Device::Cpu;
        let x = Tensor::zeros((2, 8), candle_core::DType::F32, &dev).unwrap();
        let w = Tensor::ones(4, candle_core::DType::F32, &dev).unwrap();
        let err = layer_norm(&x, &w, &w, 1e-5).unwrap_err().to_string();
        assert!(err.contains("8 features"), "{err}");
    }
}
