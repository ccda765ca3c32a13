//! The transformer encoder (`model.encoder`, also used as `model.vae_encoder`): DETR-style
//! layers in post-norm or pre-norm form, positions added to queries and keys in every layer,
//! and the final `norm` that exists only with pre-norm.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use super::config::ActConfig;
use super::fused::broadcast_add;
use super::layers::{Ctx, FeedForward, LayerNorm, Mha};

/// One encoder layer (`layers.{i}`).
#[derive(Debug, Clone)]
pub struct EncoderLayer {
    self_attn: Mha,
    ff: FeedForward,
    norm1: LayerNorm,
    norm2: LayerNorm,
    pre_norm: bool,
}

impl EncoderLayer {
    pub fn new(vb: VarBuilder, cfg: &ActConfig) -> Result<EncoderLayer> {
        let d = cfg.dim_model;
        Ok(EncoderLayer {
            self_attn: Mha::new(vb.pp("self_attn"), d, cfg.n_heads)?,
            ff: FeedForward::new(&vb, d, cfg.dim_feedforward, cfg.activation)?,
            norm1: LayerNorm::new(vb.pp("norm1"), d)?,
            norm2: LayerNorm::new(vb.pp("norm2"), d)?,
            pre_norm: cfg.pre_norm,
        })
    }

    /// `x`: (B, S, D); `pos`: (1 or B, S, D); `mask`: additive key-padding mask.
    pub fn forward(
        &self,
        x: &Tensor,
        pos: &Tensor,
        mask: Option<&Tensor>,
        ctx: &mut Ctx,
    ) -> Result<Tensor> {
        let t = ctx.train;
        if self.pre_norm {
            let n = self.norm1.forward(x, t)?;
            let qk = broadcast_add(&n, pos)?;
            let a = self.self_attn.forward(&qk, &qk, &n, mask, ctx)?;
            let x = (x + ctx.dropout(&a)?)?;
            let n = self.norm2.forward(&x, t)?;
            let f = self.ff.forward(&n, ctx)?;
            x + ctx.dropout(&f)?
        } else {
            let qk = broadcast_add(x, pos)?;
            let a = self.self_attn.forward(&qk, &qk, x, mask, ctx)?;
            let x = self.norm1.forward(&(x + ctx.dropout(&a)?)?, t)?;
            let f = self.ff.forward(&x, ctx)?;
            self.norm2.forward(&(&x + ctx.dropout(&f)?)?, t)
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
    pub fn new(vb: VarBuilder, cfg: &ActConfig, n_layers: usize) -> Result<Encoder> {
        let layers = (0..n_layers)
            .map(|i| EncoderLayer::new(vb.pp("layers").pp(i), cfg))
            .collect::<Result<Vec<_>>>()?;
        let norm = if cfg.pre_norm {
            Some(LayerNorm::new(vb.pp("norm"), cfg.dim_model)?)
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
        let mut x = x.clone();
        for layer in &self.layers {
            x = layer.forward(&x, pos, mask, ctx)?;
        }
        match &self.norm {
            Some(n) => n.forward(&x, ctx.train),
            None => Ok(x),
        }
    }
}
