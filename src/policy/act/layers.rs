//! Building blocks shared by the ACT encoder, decoder and VAE encoder: linear layers, layer norm,
//! torch-compatible multi-head attention (`in_proj_weight` split into q/k/v row blocks), the
//! feed-forward block, dropout and the forward context. Each layer keeps the [`Kernels`] its
//! model was built with and computes through them.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;
use rand::Rng;
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;

use super::config::Activation;
use super::row_pack::RowPack;
use crate::policy::kernels::cpu_f32::share_out;
use crate::policy::kernels::dropout_mask::{self, Factor};
pub(crate) use crate::policy::kernels::{Kernels, Linear};

/// Forward-pass context: training flag, dropout probability and the seeded RNG that draws
/// dropout masks and VAE noise (candle's CPU RNG cannot be seeded).
///
/// Every random draw is of a batch-major tensor, the same count per sample. A micro-batch's
/// context ([`Ctx::training_part`]) draws exactly its samples' share of what the whole batch
/// would draw, and leaves the generator where the whole batch's draw would: a batch split
/// into micro-batches gets the same masks and noise as in one piece.
pub struct Ctx {
    pub train: bool,
    pub dropout: f32,
    pub rng: Pcg64Mcg,
    /// Training: sample the VAE latent `mu + σ·ε` (false: ε = 0, the latent is `mu` — how the
    /// LeRobot training fixtures were made, for a deterministic comparison).
    pub sample_latent: bool,
    /// The samples this forward pass holds, when it is part of a larger batch.
    part: Option<Part>,
}

/// A micro-batch's place in its batch: samples `first..first + count` of `batch`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Part {
    pub first: usize,
    pub count: usize,
    pub batch: usize,
}

/// Factors per block of a dropout mask made in parallel (an even count: each draw gives two).
const MASK_BLOCK: usize = 1 << 16;

impl Ctx {
    pub fn inference() -> Ctx {
        Ctx {
            train: false,
            dropout: 0.0,
            rng: Pcg64Mcg::new(0),
            sample_latent: false,
            part: None,
        }
    }

    pub fn training(dropout: f32, seed: u64) -> Ctx {
        Ctx {
            train: true,
            dropout,
            rng: Pcg64Mcg::new(seed as u128 | 1),
            sample_latent: true,
            part: None,
        }
    }

    /// [`Ctx::training`] for the samples `part` of a batch, drawing what those samples would
    /// draw in the whole batch's pass with the same seed.
    pub fn training_part(dropout: f32, seed: u64, part: Part) -> Ctx {
        assert!(
            part.count > 0 && part.first + part.count <= part.batch,
            "micro-batch {part:?} outside its batch"
        );
        Ctx {
            part: Some(part),
            ..Ctx::training(dropout, seed)
        }
    }

    /// For a draw of `n` values by this pass: the offset of its first value in the whole
    /// batch's draw, and that draw's length.
    fn place(&self, n: usize) -> (usize, usize) {
        match self.part {
            None => (0, n),
            Some(p) => {
                assert!(
                    n.is_multiple_of(p.count),
                    "a random draw of {n} values is not batch-major over {} samples",
                    p.count
                );
                let per = n / p.count;
                (p.first * per, per * p.batch)
            }
        }
    }

    /// Inverted dropout of `x` through `kernels` (identity outside training); with `pack`,
    /// `x` is that pack's kept rows `(R, W)` and gets the unpacked batch's mask
    /// ([`RowPack::dropout_mask`]).
    pub fn dropout(
        &mut self,
        kernels: Kernels,
        x: &Tensor,
        pack: Option<&RowPack>,
    ) -> Result<Tensor> {
        let mask = match pack {
            Some(p) => p.dropout_mask(x, self)?,
            None => self.dropout_mask(x.elem_count()),
        };
        kernels.dropout(x, mask)
    }

    /// `n` inverted-dropout factors (0, or 1 / keep with probability keep), or `None` when
    /// nothing is dropped (outside training, or p = 0). Large masks are made in blocks shared
    /// out over the threads, each block's generator jumped ahead to its first draw: the same
    /// draws, so the same mask, whatever the thread count.
    pub fn dropout_mask(&mut self, n: usize) -> Option<Vec<f32>> {
        if !self.train || self.dropout <= 0.0 {
            return None;
        }
        let keep = 1.0 - self.dropout;
        // `random::<f32>()` is (u32 >> 8)·2⁻²⁴, below `keep` exactly when (u32 >> 8) is below
        // ⌈keep·2²⁴⌉. Each 64-bit draw gives two such words, the low half first, so factor e
        // of the whole draw comes from draw e / 2 ([`dropout_mask::fill`]).
        let factor = Factor {
            below: (f64::from(keep) * 16_777_216.0).ceil() as u32,
            scale: 1.0 / keep,
        };
        let (offset, whole) = self.place(n);
        let start = &self.rng;
        let mut mask: Vec<f32> = Vec::with_capacity(n);
        let out = &mut mask.spare_capacity_mut()[..n];
        if n >= 2 * MASK_BLOCK && share_out(n) {
            out.par_chunks_mut(MASK_BLOCK)
                .enumerate()
                .for_each(|(i, part)| {
                    dropout_mask::fill(start, offset + i * MASK_BLOCK, part, factor)
                });
        } else {
            dropout_mask::fill(start, offset, out, factor);
        }
        // SAFETY: `fill` wrote every one of the first `n` elements.
        unsafe { mask.set_len(n) };
        self.rng.advance(whole.div_ceil(2) as u128);
        Some(mask)
    }

    /// Standard normal samples of `shape` from the seeded RNG (two draws each).
    pub fn randn(&mut self, shape: &[usize], dev: &candle_core::Device) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        let (offset, whole) = self.place(n);
        let mut rng = self.rng.clone();
        rng.advance(2 * offset as u128);
        let v: Vec<f32> = (0..n).map(|_| gaussian(&mut rng)).collect();
        self.rng.advance(2 * whole as u128);
        Tensor::from_vec(v, shape, dev)
    }
}

/// Box–Muller standard normal.
pub fn gaussian(rng: &mut Pcg64Mcg) -> f32 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    ((-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()) as f32
}

/// The linear layer `prefix.weight` (out, in), `prefix.bias` (out) of `vb`.
pub fn linear(vb: VarBuilder, in_dim: usize, out_dim: usize, k: Kernels) -> Result<Linear> {
    let weight = vb.get((out_dim, in_dim), "weight")?;
    k.linear(weight, vb.get(out_dim, "bias")?)
}

/// LayerNorm over the last dimension, eps 1e-5.
#[derive(Debug, Clone)]
pub struct LayerNorm {
    pub weight: Tensor,
    pub bias: Tensor,
    kernels: Kernels,
}

impl LayerNorm {
    pub fn new(vb: VarBuilder, dim: usize, kernels: Kernels) -> Result<LayerNorm> {
        Ok(LayerNorm {
            weight: vb.get(dim, "weight")?,
            bias: vb.get(dim, "bias")?,
            kernels,
        })
    }

    /// `train`: with a backward pass.
    pub fn forward(&self, x: &Tensor, train: bool) -> Result<Tensor> {
        self.kernels
            .layer_norm(x, &self.weight, &self.bias, 1e-5, train)
    }
}

pub fn activate(x: &Tensor, act: Activation) -> Result<Tensor> {
    match act {
        Activation::Relu => x.relu(),
        Activation::Gelu => x.gelu_erf(),
    }
}

/// torch `nn.MultiheadAttention(D, n_heads)` in eval semantics (batch-first tensors here;
/// numerically identical to torch's sequence-first layout).
#[derive(Debug, Clone)]
pub struct Mha {
    pub in_proj_weight: Tensor,
    pub in_proj_bias: Tensor,
    pub out_proj: Linear,
    pub dim: usize,
    pub heads: usize,
    kernels: Kernels,
    /// Frozen weights: the q, k, v blocks of `in_proj_weight` as three linear layers
    /// (transposed and packed once).
    proj_t: Option<[Linear; 3]>,
}

impl Mha {
    pub fn new(vb: VarBuilder, dim: usize, heads: usize, kernels: Kernels) -> Result<Mha> {
        let in_proj_weight = vb.get((3 * dim, dim), "in_proj_weight")?;
        let in_proj_bias = vb.get(3 * dim, "in_proj_bias")?;
        let proj_t = if in_proj_weight.is_variable() {
            None
        } else {
            let block = |i: usize| -> Result<Linear> {
                kernels.linear(
                    in_proj_weight.narrow(0, i * dim, dim)?.contiguous()?,
                    in_proj_bias.narrow(0, i * dim, dim)?.contiguous()?,
                )
            };
            Some([block(0)?, block(1)?, block(2)?])
        };
        Ok(Mha {
            in_proj_weight,
            in_proj_bias,
            out_proj: linear(vb.pp("out_proj"), dim, dim, kernels)?,
            dim,
            heads,
            kernels,
            proj_t,
        })
    }

    fn proj(&self, x: &Tensor, block: usize) -> Result<Tensor> {
        if let Some(blocks) = &self.proj_t {
            return blocks[block].forward(x);
        }
        let d = self.dim;
        let rows = block * d..(block + 1) * d;
        self.kernels.linear_rows(
            x,
            &self.in_proj_weight,
            &self.in_proj_bias,
            Some(rows),
            false,
        )
    }

    /// (B, L, D) → (B, H, L, hd)
    fn split(&self, x: &Tensor) -> Result<Tensor> {
        let (b, l, _) = x.dims3()?;
        x.reshape((b, l, self.heads, self.dim / self.heads))?
            .transpose(1, 2)?
            .contiguous()
    }

    /// The queries of `q` as [`Mha::attend`] takes them: in training the projection
    /// `(B, Lq, D)` for attention's core ([`Kernels::attention`]), otherwise the scaled
    /// heads `(B, H, Lq, hd)` (inference caches the input-independent ones).
    pub fn queries(&self, q: &Tensor, train: bool) -> Result<Tensor> {
        if train {
            return self.proj(q, 0);
        }
        let hd = self.dim / self.heads;
        let scale = 1.0 / (hd as f64).sqrt();
        self.split(&self.proj(q, 0)?)?.affine(scale, 0.0)
    }

    /// Attention with precomputed [`Mha::queries`]. `mask`: additive `(B, 1, 1, Lk)`
    /// (−inf = ignore).
    pub fn attend(
        &self,
        qh: &Tensor,
        k: &Tensor,
        v: &Tensor,
        mask: Option<&Tensor>,
        ctx: &mut Ctx,
    ) -> Result<Tensor> {
        self.attend_kept(qh, k, v, mask, None, ctx)
    }

    /// [`Mha::attend`]; in training with `kept`, the output projection runs on the kept
    /// query rows only and their outputs come packed, `(R, D)` ([`RowPack::pack`]).
    pub fn attend_kept(
        &self,
        qh: &Tensor,
        k: &Tensor,
        v: &Tensor,
        mask: Option<&Tensor>,
        kept: Option<&RowPack>,
        ctx: &mut Ctx,
    ) -> Result<Tensor> {
        if ctx.train {
            let (k, v) = (self.proj(k, 1)?, self.proj(v, 2)?);
            let (b, lq, lk) = (qh.dim(0)?, qh.dim(1)?, k.dim(1)?);
            let drop = ctx.dropout_mask(b * self.heads * lq * lk);
            let out = self.kernels.attention(qh, &k, &v, self.heads, mask, drop)?;
            let out = match kept {
                Some(p) => p.pack(&out)?,
                None => out,
            };
            return self.out_proj.forward(&out);
        }
        if kept.is_some() {
            return Err(candle_core::Error::Msg(
                "attention: rows are left out only in training".into(),
            ));
        }
        let kh = self.split(&self.proj(k, 1)?)?;
        let vh = self.split(&self.proj(v, 2)?)?;
        let b = kh.dim(0)?;
        let qh = if qh.dim(0)? != b {
            qh.broadcast_as((b, qh.dim(1)?, qh.dim(2)?, qh.dim(3)?))?
                .contiguous()?
        } else {
            qh.clone()
        };
        let mut scores = qh.matmul(&kh.t()?)?;
        if let Some(m) = mask {
            scores = scores.broadcast_add(m)?;
        }
        let attn = self.kernels.softmax_last_dim(&scores, false)?;
        let out = attn.matmul(&vh)?; // (B, H, Lq, hd)
        let lq = out.dim(2)?;
        let out = out.transpose(1, 2)?.reshape((b, lq, self.dim))?;
        self.out_proj.forward(&out)
    }

    pub fn forward(
        &self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        mask: Option<&Tensor>,
        ctx: &mut Ctx,
    ) -> Result<Tensor> {
        let qh = self.queries(q, ctx.train)?;
        self.attend(&qh, k, v, mask, ctx)
    }

    /// Training attention of inputs shared by all `b` samples, `(1, L, D)`: the projections
    /// run once and are broadcast to `(b, L, D)` before the core, where each sample draws
    /// its own dropout mask, as for a batch of `b` copies. → `(b, Lq, D)`.
    pub fn forward_shared(
        &self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        b: usize,
        ctx: &mut Ctx,
    ) -> Result<Tensor> {
        let batch = |x: Tensor| -> Result<Tensor> {
            let (_, l, d) = x.dims3()?;
            x.broadcast_as((b, l, d))?.contiguous()
        };
        let q = batch(self.proj(q, 0)?)?;
        let k = batch(self.proj(k, 1)?)?;
        let v = batch(self.proj(v, 2)?)?;
        let (lq, lk) = (q.dim(1)?, k.dim(1)?);
        let drop = ctx.dropout_mask(b * self.heads * lq * lk);
        let out = self.kernels.attention(&q, &k, &v, self.heads, None, drop)?;
        self.out_proj.forward(&out)
    }

    /// Training attention over a packed batch ([`RowPack`]). `k`, `v`: the kept rows' key
    /// and value inputs `(R, D)`; `q`: the query inputs, the same kept rows, or with
    /// `lead = Some(n)` the first `n` tokens of each sample `(B·n, D)`. The projections run
    /// on those rows only; attention's core sees the batch spread back to `(B, S, D)`, with
    /// the pack's key mask hiding the rows left out. Returns the query rows' outputs, the
    /// same rows as `q`, and draws the dropout mask the unpacked pass would.
    pub fn attend_packed(
        &self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        pack: &RowPack,
        lead: Option<usize>,
        ctx: &mut Ctx,
    ) -> Result<Tensor> {
        let mask = pack.key_mask();
        let q = self.proj(q, 0)?;
        let k = pack.unpack(&self.proj(k, 1)?)?;
        let v = pack.unpack(&self.proj(v, 2)?)?;
        let (b, lk) = (k.dim(0)?, k.dim(1)?);
        let q = match lead {
            Some(n) => q.reshape((b, n, self.dim))?,
            None => pack.unpack(&q)?,
        };
        let lq = q.dim(1)?;
        let drop = ctx.dropout_mask(b * self.heads * lq * lk);
        let out = self
            .kernels
            .attention(&q, &k, &v, self.heads, Some(mask), drop)?;
        let out = match lead {
            Some(n) => out.reshape((b * n, self.dim))?,
            None => pack.pack(&out)?,
        };
        self.out_proj.forward(&out)
    }
}

/// Key-padding mask `(B, L)` of booleans (true = ignore) → additive `(B, 1, 1, L)`.
pub fn additive_mask(pad: &[Vec<bool>], dev: &candle_core::Device) -> Result<Tensor> {
    let b = pad.len();
    let l = pad.first().map(|r| r.len()).unwrap_or(0);
    let v: Vec<f32> = pad
        .iter()
        .flat_map(|r| r.iter().map(|&p| if p { f32::NEG_INFINITY } else { 0.0 }))
        .collect();
    Tensor::from_vec(v, (b, 1, 1, l), dev)
}

/// Two-layer feed-forward block `linear2(dropout(act(linear1(x))))`.
#[derive(Debug, Clone)]
pub struct FeedForward {
    pub linear1: Linear,
    pub linear2: Linear,
    pub act: Activation,
    kernels: Kernels,
}

impl FeedForward {
    pub fn new(
        vb: &VarBuilder,
        dim: usize,
        ffn: usize,
        act: Activation,
        k: Kernels,
    ) -> Result<FeedForward> {
        Ok(FeedForward {
            linear1: linear(vb.pp("linear1"), dim, ffn, k)?,
            linear2: linear(vb.pp("linear2"), ffn, dim, k)?,
            act,
            kernels: k,
        })
    }

    pub fn forward(&self, x: &Tensor, ctx: &mut Ctx) -> Result<Tensor> {
        self.forward_packed(x, None, ctx)
    }

    /// [`FeedForward::forward`] of `x`; with `pack`, `x` is a packed `(R, D)` and its dropout
    /// mask the unpacked batch's ([`RowPack::dropout`]).
    pub fn forward_packed(
        &self,
        x: &Tensor,
        pack: Option<&RowPack>,
        ctx: &mut Ctx,
    ) -> Result<Tensor> {
        let h = match self.act {
            Activation::Relu => self.linear1.forward_act(x, true)?,
            act => activate(&self.linear1.forward(x)?, act)?,
        };
        let h = ctx.dropout(self.kernels, &h, pack)?;
        self.linear2.forward(&h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngCore;

    #[test]
    fn dropout_masks_keep_what_rands_f32_draws_keep_two_per_draw() {
        // The last size is made in blocks (in parallel with several threads); it is odd, and
        // its last block is partial.
        let blocked = 3 * MASK_BLOCK + 4_097;
        for (p, n) in [
            (0.1f32, 10_001usize),
            (0.5, 4_000),
            (0.3, 1),
            (0.1, blocked),
        ] {
            let mut ctx = Ctx::training(p, 7);
            let mask = ctx.dropout_mask(n).expect("training with p > 0");
            assert_eq!(mask.len(), n);
            // The same draws, each half turned into an f32 in [0, 1) the way rand does.
            let keep = 1.0 - p;
            let mut rng = Pcg64Mcg::new(7 | 1);
            let mut expect = Vec::new();
            while expect.len() < n {
                let v = rng.next_u64();
                for half in [v as u32, (v >> 32) as u32] {
                    let u = (half >> 8) as f32 * (1.0 / 16_777_216.0);
                    expect.push(if u < keep { 1.0 / keep } else { 0.0 });
                }
            }
            expect.truncate(n);
            assert_eq!(mask, expect, "p {p}, {n} factors");
            // The generator is left after the draws the mask used.
            assert_eq!(
                ctx.rng.next_u64(),
                rng.next_u64(),
                "{n} factors: generator state"
            );
            if n > 1000 {
                let kept = mask.iter().filter(|&&f| f > 0.0).count() as f64 / n as f64;
                let sd = (f64::from(keep * p) / n as f64).sqrt();
                assert!(
                    (kept - f64::from(keep)).abs() < 5.0 * sd,
                    "p {p}: kept {kept}"
                );
            }
        }
        // That conversion is rand's: its f32 from the same generator is the low half's.
        let (mut a, mut b) = (Pcg64Mcg::new(3), Pcg64Mcg::new(3));
        for _ in 0..100 {
            let low = (b.next_u64() as u32 >> 8) as f32 * (1.0 / 16_777_216.0);
            assert_eq!(a.random::<f32>(), low);
        }
        assert!(Ctx::training(0.0, 1).dropout_mask(5).is_none());
        assert!(Ctx::inference().dropout_mask(5).is_none());
    }

    #[test]
    fn micro_batches_draw_their_share_of_the_whole_batch() {
        let dev = candle_core::Device::Cpu;
        // Per-sample counts: odd (parts start on either half of a draw), even, and one over
        // a parallel block per sample (the blocks then start mid-draw too).
        for per in [3usize, 8, 2 * MASK_BLOCK + 1] {
            let batch = 5;
            let mut whole = Ctx::training(0.3, 11);
            let masks: Vec<Vec<f32>> = (0..2)
                .map(|_| whole.dropout_mask(per * batch).unwrap())
                .collect();
            let noise = whole.randn(&[batch, 3], &dev).unwrap();
            let noise = noise.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let after = whole.rng.next_u64();
            for (first, count) in [(0, 2), (2, 2), (4, 1), (1, 3)] {
                let part = Part {
                    first,
                    count,
                    batch,
                };
                let mut ctx = Ctx::training_part(0.3, 11, part);
                for mask in &masks {
                    let got = ctx.dropout_mask(per * count).unwrap();
                    assert_eq!(
                        got,
                        mask[first * per..(first + count) * per],
                        "{part:?}, {per}"
                    );
                }
                let got = ctx.randn(&[count, 3], &dev).unwrap();
                let got = got.flatten_all().unwrap().to_vec1::<f32>().unwrap();
                assert_eq!(got, noise[first * 3..(first + count) * 3], "{part:?} noise");
                assert_eq!(ctx.rng.next_u64(), after, "{part:?}: generator left behind");
            }
        }
    }
}
