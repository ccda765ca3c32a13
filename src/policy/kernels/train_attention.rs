//! Multi-head attention's core as one graph node with a hand-written backward, for training
//! on the CPU: from the projected queries, keys and values (B, L, D), heads interleaved along
//! D as torch lays them out,
//!
//! `S = Q·Kᵀ / √hd + mask`, `P = softmax(S)`, `P' = P ∘ drop`, `O = P'·V`, per batch and head,
//!
//! written straight into (B, Lq, D). `mask` is the additive key-padding mask, `drop` the
//! dropout mask of the attention weights (0 or 1/keep), both constants. Backward, with `P`
//! kept from the forward pass: `dV = P'ᵀ·dO`, `dP = (dO·Vᵀ) ∘ drop`,
//! `dS = P ∘ (dP − rowsum(dP ∘ P)) / √hd`, `dQ = dS·K`, `dK = dSᵀ·Q`.
//!
//! Composed from candle's ops the same core is about fifteen nodes (head splits, transposes,
//! copies, the scaling, the mask's broadcast, softmax, dropout, two matmuls, the merge), and
//! candle's backward adds each node's gradient onto fresh zeros, the constant masks'
//! included. CPU f32 only; [`super::candle_ops::attention`] is those composed ops, for
//! other devices.

use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp3, Error, Layout, Result, Shape, Tensor};

use super::cpu_f32::{storage_slice, with_tensor};
use super::fused::{softmax_grad_in_place, softmax_in_place};
use super::gemm::gemm_strided;

/// Attention of `q` (B, Lq, D) over `k`, `v` (B, Lk, D) with `heads` heads → (B, Lq, D).
/// `mask`: additive, B·Lk values ((B, 1, 1, Lk) as the model's `additive_mask` builds
/// it); `drop`: B·H·Lq·Lk dropout factors, row-major.
pub fn attention(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    heads: usize,
    mask: Option<&Tensor>,
    drop: Option<Vec<f32>>,
) -> Result<Tensor> {
    let (b, lq, d) = q.dims3()?;
    let (lk, kd) = (k.dim(1)?, k.dim(2)?);
    let shapes_fit = k.dims() == v.dims()
        && k.dim(0)? == b
        && kd == d
        && heads > 0
        && d.is_multiple_of(heads)
        && mask.is_none_or(|m| m.elem_count() == b * lk)
        && drop.as_ref().is_none_or(|m| m.len() == b * heads * lq * lk);
    if !shapes_fit {
        return Err(Error::Msg(format!(
            "attention: queries {:?}, keys {:?}, values {:?}, {heads} heads, mask {:?}, \
             dropout mask of {:?}",
            q.dims(),
            k.dims(),
            v.dims(),
            mask.map(|m| m.dims().to_vec()),
            drop.as_ref().map(Vec::len)
        )));
    }
    let mask = mask
        .map(|m| m.flatten_all()?.to_vec1::<f32>())
        .transpose()?;
    let op = Attention {
        dims: Dims {
            b,
            h: heads,
            lq,
            lk,
            d,
        },
        mask,
        drop: drop.map(Arc::new),
        probs: Mutex::new(None),
    };
    q.contiguous()?
        .apply_op3(&k.contiguous()?, &v.contiguous()?, op)
}

#[derive(Debug, Clone, Copy)]
struct Dims {
    b: usize,
    h: usize,
    lq: usize,
    lk: usize,
    d: usize,
}

impl Dims {
    fn hd(&self) -> usize {
        self.d / self.h
    }

    fn scale(&self) -> f32 {
        1.0 / (self.hd() as f32).sqrt()
    }
}

struct Attention {
    dims: Dims,
    /// B·Lk additive values.
    mask: Option<Vec<f32>>,
    /// B·H·Lq·Lk factors.
    drop: Option<Arc<Vec<f32>>>,
    /// The attention weights `P` (B, H, Lq, Lk), from the forward pass to the backward.
    probs: Mutex<Option<Vec<f32>>>,
}

impl Attention {
    /// `P'` of head (bi, hi): `P ∘ drop` into `out`, or `P` itself without dropout.
    fn dropped<'a>(&self, p: &'a [f32], at: usize, out: &'a mut Vec<f32>) -> &'a [f32] {
        match &self.drop {
            Some(drop) => {
                out.clear();
                out.extend(p.iter().zip(&drop[at..]).map(|(p, m)| p * m));
                out
            }
            None => p,
        }
    }

    /// The forward pass: (O (B, Lq, D), P (B, H, Lq, Lk)).
    fn run(&self, q: &[f32], k: &[f32], v: &[f32]) -> (Vec<f32>, Vec<f32>) {
        let Dims { b, h, lq, lk, d } = self.dims;
        let (hd, scale) = (self.dims.hd(), self.dims.scale());
        let mut probs = vec![0f32; b * h * lq * lk];
        let mut out = vec![0f32; b * lq * d];
        let mut scratch = Vec::new();
        let none = gemm::Parallelism::None;
        for bi in 0..b {
            for hi in 0..h {
                let at = (bi * h + hi) * lq * lk;
                let (qo, ko) = (bi * lq * d + hi * hd, bi * lk * d + hi * hd);
                let s = &mut probs[at..][..lq * lk];
                // S (lq, lk) = Q_bh (lq, hd) · K_bhᵀ (hd, lk): K_bh read with row stride 1,
                // column stride d.
                gemm_strided(
                    (lq, lk, hd),
                    (s, lk),
                    (&q[qo..], d, 1),
                    (&k[ko..], 1, d),
                    false,
                    none,
                );
                let mask = self.mask.as_ref().map(|m| &m[bi * lk..][..lk]);
                for row in s.chunks_exact_mut(lk) {
                    softmax_row(row, scale, mask);
                }
                let p = self.dropped(&probs[at..][..lq * lk], at, &mut scratch);
                gemm_strided(
                    (lq, hd, lk),
                    (&mut out[qo..], d),
                    (p, lk, 1),
                    (&v[ko..], d, 1),
                    false,
                    none,
                );
            }
        }
        (out, probs)
    }

    /// The backward pass from the output gradient `go` (B, Lq, D) and the forward's `probs`:
    /// [dQ, dK, dV].
    fn grads(&self, q: &[f32], k: &[f32], v: &[f32], go: &[f32], probs: &[f32]) -> [Vec<f32>; 3] {
        let Dims { b, h, lq, lk, d } = self.dims;
        let (hd, scale) = (self.dims.hd(), self.dims.scale());
        let (mut dq, mut dk, mut dv) = (
            vec![0f32; b * lq * d],
            vec![0f32; b * lk * d],
            vec![0f32; b * lk * d],
        );
        let none = gemm::Parallelism::None;
        let (mut scratch, mut ds) = (Vec::new(), vec![0f32; lq * lk]);
        for bi in 0..b {
            for hi in 0..h {
                let at = (bi * h + hi) * lq * lk;
                let (qo, ko) = (bi * lq * d + hi * hd, bi * lk * d + hi * hd);
                let p = &probs[at..][..lq * lk];
                // dV_bh (lk, hd) = P'ᵀ (lk, lq) · dO_bh (lq, hd).
                let pd = self.dropped(p, at, &mut scratch);
                gemm_strided(
                    (lk, hd, lq),
                    (&mut dv[ko..], d),
                    (pd, 1, lk),
                    (&go[qo..], d, 1),
                    false,
                    none,
                );
                // dP (lq, lk) = dO_bh · V_bhᵀ, then the dropout's factors.
                gemm_strided(
                    (lq, lk, hd),
                    (&mut ds, lk),
                    (&go[qo..], d, 1),
                    (&v[ko..], 1, d),
                    false,
                    none,
                );
                if let Some(drop) = &self.drop {
                    ds.iter_mut().zip(&drop[at..]).for_each(|(g, m)| *g *= m);
                }
                // dS = P ∘ (dP − rowsum(dP ∘ P)) · scale.
                for (g, p) in ds.chunks_exact_mut(lk).zip(p.chunks_exact(lk)) {
                    softmax_grad_in_place(p, g);
                    g.iter_mut().for_each(|g| *g *= scale);
                }
                // dQ_bh (lq, hd) = dS · K_bh; dK_bh (lk, hd) = dSᵀ · Q_bh.
                gemm_strided(
                    (lq, hd, lk),
                    (&mut dq[qo..], d),
                    (&ds, lk, 1),
                    (&k[ko..], d, 1),
                    false,
                    none,
                );
                gemm_strided(
                    (lk, hd, lq),
                    (&mut dk[ko..], d),
                    (&ds, 1, lk),
                    (&q[qo..], d, 1),
                    false,
                    none,
                );
            }
        }
        [dq, dk, dv]
    }
}

/// `row ← softmax(scale · row + mask)` in place.
fn softmax_row(row: &mut [f32], scale: f32, mask: Option<&[f32]>) {
    match mask {
        Some(m) => row.iter_mut().zip(m).for_each(|(s, m)| *s = *s * scale + m),
        None => row.iter_mut().for_each(|s| *s *= scale),
    }
    softmax_in_place(row);
}

impl CustomOp3 for Attention {
    fn name(&self) -> &'static str {
        "pact-attention"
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
        let q = storage_slice(s1, l1, self.name())?;
        let k = storage_slice(s2, l2, self.name())?;
        let v = storage_slice(s3, l3, self.name())?;
        let (out, probs) = self.run(q, k, v);
        if let Ok(mut kept) = self.probs.lock() {
            *kept = Some(probs);
        }
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        _out: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let name = self.name();
        let go = grad.contiguous()?;
        let kept = self.probs.lock().ok().and_then(|mut p| p.take());
        let [dq, dk, dv] = with_tensor(q, name, |q| {
            with_tensor(k, name, |k| {
                with_tensor(v, name, |v| {
                    with_tensor(&go, name, |go| {
                        let probs = match kept {
                            Some(p) => p,
                            None => self.run(q, k, v).1,
                        };
                        Ok(self.grads(q, k, v, go, &probs))
                    })
                })
            })
        })?;
        let wrap = |t: &Tensor, g: Vec<f32>| -> Result<Option<Tensor>> {
            if t.track_op() {
                Ok(Some(Tensor::from_vec(g, t.shape(), t.device())?))
            } else {
                Ok(None)
            }
        };
        Ok((wrap(q, dq)?, wrap(k, dk)?, wrap(v, dv)?))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::act::layers::additive_mask;
    use crate::policy::act::test_util::assert_close_relative;
    use crate::policy::kernels::candle_ops;
    use candle_core::{Device, Var};

    fn var(shape: &[usize]) -> Var {
        Var::from_tensor(&Tensor::randn(0f32, 1.0, shape, &Device::Cpu).unwrap()).unwrap()
    }

    /// Forward and the three input gradients equal the composed ops', with and without the
    /// key-padding mask and dropout, for self-attention (queries and keys one tensor) and
    /// cross-attention of other lengths.
    #[test]
    fn attention_equals_the_composed_ops_forward_and_backward() {
        let dev = Device::Cpu;
        let (b, h, d) = (3, 4, 16);
        for (lq, lk, same) in [(5, 5, true), (7, 3, false), (1, 6, false)] {
            let x = var(&[b, lk, d]);
            let q = if same { x.clone() } else { var(&[b, lq, d]) };
            let v = var(&[b, lk, d]);
            let pad: Vec<Vec<bool>> = (0..b)
                .map(|i| (0..lk).map(|j| j + i > lk).collect())
                .collect();
            let mask = additive_mask(&pad, &dev).unwrap();
            let drop: Vec<f32> = (0..b * h * lq * lk)
                .map(|i| if i % 7 == 3 { 0.0 } else { 1.0 / 0.9 })
                .collect();
            let w = Tensor::randn(0f32, 1.0, (b, lq, d), &dev).unwrap();
            for (masked, dropped) in [(false, false), (true, false), (true, true)] {
                let label = format!("lq {lq} lk {lk} mask {masked} dropout {dropped}");
                let m = masked.then_some(&mask);
                let run = |f: &dyn Fn() -> Tensor| {
                    let y = f();
                    let g = (y.sin().unwrap() * &w)
                        .unwrap()
                        .sum_all()
                        .unwrap()
                        .backward()
                        .unwrap();
                    (y, g)
                };
                let drop = || dropped.then(|| drop.clone());
                let (ours, g1) = run(&|| attention(&q, &x, &v, h, m, drop()).unwrap());
                let (theirs, g2) =
                    run(&|| candle_ops::attention(&q, &x, &v, h, m, drop()).unwrap());
                assert_close_relative(&ours, &theirs, 1e-5, &label);
                for (t, name) in [(&q, "q"), (&x, "k"), (&v, "v")] {
                    let (a, e) = (g1.get(t.as_tensor()), g2.get(t.as_tensor()));
                    assert_close_relative(
                        a.unwrap(),
                        e.unwrap(),
                        1e-5,
                        &format!("d{name} {label}"),
                    );
                }
            }
        }
    }

    #[test]
    fn shapes_that_do_not_fit_are_errors() {
        let q = var(&[2, 3, 8]);
        let k = var(&[2, 4, 8]);
        let err = |h: usize, v: &Tensor, drop: Option<Vec<f32>>| {
            attention(&q, &k, v, h, None, drop).unwrap_err().to_string()
        };
        assert!(err(3, &k, None).contains("3 heads"));
        assert!(err(2, &q, None).contains("values [2, 3, 8]"));
        assert!(err(2, &k, Some(vec![1.0; 5])).contains("dropout mask of Some(5)"));
    }
}
