//! The transformer encoder (`model.encoder`, also used as `model.vae_encoder`): DETR-style
//! layers in post-norm or pre-norm form, positions added to queries and keys in every layer,
//! and the final `norm` that exists only with pre-norm.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use super::config::ActConfig;
use super::layers::{Ctx, FeedForward, Kernels, LayerNorm, Mha};
use super::row_pack::RowPack;

/// One encoder layer (`layers.{i}`).
#[derive(Debug, Clone)]
pub struct EncoderLayer {
    self_attn: Mha,
    ff: FeedForward,
    norm1: LayerNorm,
    norm2: LayerNorm,
    pre_norm: bool,
    kernels: Kernels,
}

impl EncoderLayer {
    pub fn new(vb: VarBuilder, cfg: &ActConfig, k: Kernels) -> Result<EncoderLayer> {
        let d = cfg.dim_model;
        Ok(EncoderLayer {
            self_attn: Mha::new(vb.pp("self_attn"), d, cfg.n_heads, k)?,
            ff: FeedForward::new(&vb, d, cfg.dim_feedforward, cfg.activation, k)?,
            norm1: LayerNorm::new(vb.pp("norm1"), d, k)?,
            norm2: LayerNorm::new(vb.pp("norm2"), d, k)?,
            pre_norm: cfg.pre_norm,
            kernels: k,
        })
    }

    /// The layer's output for the first `rows` tokens only, (B, rows, D): every token is
    /// still a key and a value, but the queries, the feed-forward block and the norms run on
    /// those rows alone (everything after attention is row by row).
    pub fn forward_leading(
        &self,
        x: &Tensor,
        pos: &Tensor,
        mask: Option<&Tensor>,
        ctx: &mut Ctx,
        rows: usize,
    ) -> Result<Tensor> {
        let leading = |t: &Tensor| -> Result<Tensor> {
            if rows == t.dim(1)? {
                Ok(t.clone())
            } else {
                t.narrow(1, 0, rows)
            }
        };
        let attn = |q: &Tensor, k: &Tensor, v: &Tensor, ctx: &mut Ctx| {
            self.self_attn.forward(q, k, v, mask, ctx)
        };
        self.block(x, pos, &leading, &attn, None, ctx)
    }

    /// Training: the layer on a packed batch ([`RowPack`]): `x`, `pos` are the kept rows
    /// `(R, D)`. Returns the kept rows' outputs `(R, D)`, or with `lead = Some(n)` the first
    /// `n` tokens' of each sample `(B·n, D)`; the same values, and the same random draws, as
    /// [`EncoderLayer::forward_leading`] on the unpacked batch with the pack's key mask
    /// ([`RowPack::key_mask`]) hiding the rows left out.
    pub fn forward_packed(
        &self,
        x: &Tensor,
        pos: &Tensor,
        pack: &RowPack,
        ctx: &mut Ctx,
        lead: Option<usize>,
    ) -> Result<Tensor> {
        let rows = |t: &Tensor| match lead {
            Some(n) => pack.leading(t, n),
            None => Ok(t.clone()),
        };
        let attn = |q: &Tensor, k: &Tensor, v: &Tensor, ctx: &mut Ctx| {
            self.self_attn.attend_packed(q, k, v, pack, lead, ctx)
        };
        // The rows after attention are the lead rows (all kept, in order) or the packed ones.
        let row_pack = if lead.is_some() { None } else { Some(pack) };
        self.block(x, pos, &rows, &attn, row_pack, ctx)
    }

    /// The layer itself, post-norm or pre-norm: self-attention of the `rows` of `x` (their
    /// queries) over all of `x`, then the feed-forward block, both residual with dropout.
    /// `row_pack`: the rows after attention are that pack's kept rows, whose dropout masks
    /// are the unpacked batch's ([`RowPack::dropout`]).
    fn block(
        &self,
        x: &Tensor,
        pos: &Tensor,
        rows: &dyn Fn(&Tensor) -> Result<Tensor>,
        attn: &dyn Fn(&Tensor, &Tensor, &Tensor, &mut Ctx) -> Result<Tensor>,
        row_pack: Option<&RowPack>,
        ctx: &mut Ctx,
    ) -> Result<Tensor> {
        let (t, k) = (ctx.train, self.kernels);
        if self.pre_norm {
            let n = self.norm1.forward(x, t)?;
            let qk = k.broadcast_add(&n, pos)?;
            let a = attn(&rows(&qk)?, &qk, &n, ctx)?;
            let x = (rows(x)? + ctx.dropout(k, &a, row_pack)?)?;
            let n = self.norm2.forward(&x, t)?;
            let f = self.ff.forward_packed(&n, row_pack, ctx)?;
            x + ctx.dropout(k, &f, row_pack)?
        } else {
            let qk = k.broadcast_add(x, pos)?;
            let a = attn(&rows(&qk)?, &qk, x, ctx)?;
            let x = self
                .norm1
                .forward(&(rows(x)? + ctx.dropout(k, &a, row_pack)?)?, t)?;
            let f = self.ff.forward_packed(&x, row_pack, ctx)?;
            self.norm2
                .forward(&(&x + ctx.dropout(k, &f, row_pack)?)?, t)
        }
    }
}

/// A stack of encoder layers plus the pre-norm final norm.
#[derive(Debug, Clone)]
pub struct Encoder {
    layers: Vec<EncoderLayer>,
    norm: Option<LayerNorm>,
}

impl Encoder {
    pub fn new(vb: VarBuilder, cfg: &ActConfig, n_layers: usize, k: Kernels) -> Result<Encoder> {
        let layers = (0..n_layers)
            .map(|i| EncoderLayer::new(vb.pp("layers").pp(i), cfg, k))
            .collect::<Result<Vec<_>>>()?;
        let norm = if cfg.pre_norm {
            Some(LayerNorm::new(vb.pp("norm"), cfg.dim_model, k)?)
        } else {
            None
        };
        Ok(Encoder { layers, norm })
    }

    pub fn forward(
        &self,
        x: &Tensor,
        pos: &Tensor,
        mask: Option<&Tensor>,
        ctx: &mut Ctx,
    ) -> Result<Tensor> {
        self.forward_leading(x, pos, mask, ctx, x.dim(1)?)
    }

    /// The stack's output for the first `rows` tokens, (B, rows, D), the same as those rows
    /// of [`Encoder::forward`]: the last layer computes only them (the VAE encoder uses only
    /// its cls token's output).
    pub fn forward_leading(
        &self,
        x: &Tensor,
        pos: &Tensor,
        mask: Option<&Tensor>,
        ctx: &mut Ctx,
        rows: usize,
    ) -> Result<Tensor> {
        let mut x = x.clone();
        let s = x.dim(1)?;
        for (i, layer) in self.layers.iter().enumerate() {
            let last = i + 1 == self.layers.len();
            x = layer.forward_leading(&x, pos, mask, ctx, if last { rows } else { s })?;
        }
        if self.layers.is_empty() && rows < s {
            x = x.narrow(1, 0, rows)?;
        }
        match &self.norm {
            Some(n) => n.forward(&x, ctx.train),
            None => Ok(x),
        }
    }

    /// Training: [`Encoder::forward_leading`] on a packed batch ([`RowPack`]; `x`, `pos`
    /// the kept rows `(R, D)`; the rows left out are masked as keys): the first `rows`
    /// tokens' outputs `(B, rows, D)`. Every row-wise part runs on the kept rows only.
    pub fn forward_packed(
        &self,
        x: &Tensor,
        pos: &Tensor,
        pack: &RowPack,
        ctx: &mut Ctx,
        rows: usize,
    ) -> Result<Tensor> {
        let mut x = x.clone();
        let n = self.layers.len();
        for (i, layer) in self.layers.iter().enumerate() {
            let lead = (i + 1 == n).then_some(rows);
            x = layer.forward_packed(&x, pos, pack, ctx, lead)?;
        }
        if n == 0 {
            x = pack.leading(&x, rows)?;
        }
        let x = x.reshape((pack.batch(), rows, x.dim(1)?))?;
        match &self.norm {
            Some(n) => n.forward(&x, ctx.train),
            None => Ok(x),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::act::test_util::assert_close_relative;
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    fn config(pre_norm: bool) -> ActConfig {
        let json = format!(
            r#"{{"input_features":{{"observation.state":{{"type":"STATE","shape":[2]}},
            "observation.environment_state":{{"type":"ENV","shape":[3]}}}},
            "output_features":{{"action":{{"type":"ACTION","shape":[2]}}}},
            "dim_model":16,"n_heads":4,"dim_feedforward":24,"pre_norm":{pre_norm}}}"#
        );
        ActConfig::from_json(&json, "test").unwrap()
    }

    /// The last layer computing only the first rows gives exactly those rows of the whole
    /// output, forward and in the parameters' gradients (training mode, no dropout).
    #[test]
    fn leading_rows_equal_those_rows_of_the_full_output() {
        let dev = Device::Cpu;
        for pre_norm in [false, true] {
            let varmap = VarMap::new();
            let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
            let enc = Encoder::new(vb, &config(pre_norm), 2, Kernels::Cpu).unwrap();
            for v in varmap.data().lock().unwrap().values() {
                v.set(&Tensor::randn(0f32, 0.5, v.shape(), &dev).unwrap())
                    .unwrap();
            }
            let x = Tensor::randn(0f32, 1.0, (3, 7, 16), &dev).unwrap();
            let pos = Tensor::randn(0f32, 1.0, (1, 7, 16), &dev).unwrap();
            let pad = vec![vec![false, false, false, false, false, true, true]; 3];
            let mask = super::super::layers::additive_mask(&pad, &dev).unwrap();
            let mut ctx = Ctx::training(0.0, 1);
            let full = enc.forward(&x, &pos, Some(&mask), &mut ctx).unwrap();
            let lead = enc
                .forward_leading(&x, &pos, Some(&mask), &mut ctx, 2)
                .unwrap();
            assert_eq!(lead.dims(), [3, 2, 16]);
            let full2 = full.narrow(1, 0, 2).unwrap();
            assert_close_relative(&lead, &full2, 5e-6, &format!("pre-norm {pre_norm}"));
            let g1 = full2.sqr().unwrap().sum_all().unwrap().backward().unwrap();
            let g2 = lead.sqr().unwrap().sum_all().unwrap().backward().unwrap();
            for (name, v) in varmap.data().lock().unwrap().iter() {
                let (a, e) = (g2.get(v.as_tensor()), g1.get(v.as_tensor()));
                let label = format!("d{name}, pre-norm {pre_norm}");
                assert_close_relative(a.unwrap(), e.unwrap(), 1e-5, &label);
            }
        }
    }
}
