//! The transformer decoder (`model.decoder`): DETR-style layers (self-attention over the
//! learned action queries, cross-attention into the encoder memory, feed-forward) in post- or
//! pre-norm form, then `decoder.norm` (always applied). Any layer count is supported; LeRobot's
//! `n_decoder_layers = 1` reproduces the original ACT, whose extra layers had no effect.
//!
//! Exact optimisation: decoder layer 0 starts from zeros, so its self-attention block and the
//! cross-attention query projection do not depend on the input; [`Decoder::precompute`] caches
//! them for inference.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use super::config::ActConfig;
use super::fused::broadcast_add;
use super::layers::{Ctx, FeedForward, LayerNorm, Mha};

#[derive(Debug, Clone)]
pub struct DecoderLayer {
    self_attn: Mha,
    multihead_attn: Mha,
    ff: FeedForward,
    norm1: LayerNorm,
    norm2: LayerNorm,
    norm3: LayerNorm,
    pre_norm: bool,
}

/// The input-independent part of decoder layer 0 (batch 1).
#[derive(Debug, Clone)]
pub struct Layer0Cache {
    /// Content after the self-attention block, (1, C, D).
    y: Tensor,
    /// Scaled cross-attention query heads, (1, H, C, hd).
    cross_q: Tensor,
}

impl DecoderLayer {
    pub fn new(vb: VarBuilder, cfg: &ActConfig) -> Result<DecoderLayer> {
        let d = cfg.dim_model;
        Ok(DecoderLayer {
            self_attn: Mha::new(vb.pp("self_attn"), d, cfg.n_heads)?,
            multihead_attn: Mha::new(vb.pp("multihead_attn"), d, cfg.n_heads)?,
            ff: FeedForward::new(&vb, d, cfg.dim_feedforward, cfg.activation)?,
            norm1: LayerNorm::new(vb.pp("norm1"), d)?,
            norm2: LayerNorm::new(vb.pp("norm2"), d)?,
            norm3: LayerNorm::new(vb.pp("norm3"), d)?,
            pre_norm: cfg.pre_norm,
        })
    }

    /// Self-attention block and the cross-attention query heads.
    fn self_block(&self, y: &Tensor, qpos: &Tensor, ctx: &mut Ctx) -> Result<(Tensor, Tensor)> {
        let t = ctx.train;
        if self.pre_norm {
            let n = self.norm1.forward(y, t)?;
            let q = broadcast_add(&n, qpos)?;
            let a = self.self_attn.forward(&q, &q, &n, None, ctx)?;
            let y = (y + ctx.dropout(&a)?)?;
            let n = self.norm2.forward(&y, t)?;
            let qh = self.multihead_attn.queries(&broadcast_add(&n, qpos)?, t)?;
            Ok((y, qh))
        } else {
            let q = broadcast_add(y, qpos)?;
            let a = self.self_attn.forward(&q, &q, y, None, ctx)?;
            let y = self.norm1.forward(&(y + ctx.dropout(&a)?)?, t)?;
            let qh = self.multihead_attn.queries(&broadcast_add(&y, qpos)?, t)?;
            Ok((y, qh))
        }
    }

    fn cross_block(
        &self,
        y: &Tensor,
        qh: &Tensor,
        mem_k: &Tensor,
        mem: &Tensor,
        ctx: &mut Ctx,
    ) -> Result<Tensor> {
        let t = ctx.train;
        let b = mem.dim(0)?;
        let y = if y.dim(0)? != b {
            y.broadcast_as((b, y.dim(1)?, y.dim(2)?))?.contiguous()?
        } else {
            y.clone()
        };
        let a = self.multihead_attn.attend(qh, mem_k, mem, None, ctx)?;
        if self.pre_norm {
            let y = (&y + ctx.dropout(&a)?)?;
            let n = self.norm3.forward(&y, t)?;
            let f = self.ff.forward(&n, ctx)?;
            y + ctx.dropout(&f)?
        } else {
            let y = self.norm2.forward(&(&y + ctx.dropout(&a)?)?, t)?;
            let f = self.ff.forward(&y, ctx)?;
            self.norm3.forward(&(&y + ctx.dropout(&f)?)?, t)
        }
    }
}

#[derive(Debug, Clone)]
pub struct Decoder {
    layers: Vec<DecoderLayer>,
    norm: LayerNorm,
    cache: Option<Layer0Cache>,
}

impl Decoder {
    pub fn new(vb: VarBuilder, cfg: &ActConfig) -> Result<Decoder> {
        let layers = (0..cfg.n_decoder_layers)
            .map(|i| DecoderLayer::new(vb.pp("layers").pp(i), cfg))
            .collect::<Result<Vec<_>>>()?;
        Ok(Decoder {
            layers,
            norm: LayerNorm::new(vb.pp("norm"), cfg.dim_model)?,
            cache: None,
        })
    }

    /// Cache layer 0's input-independent work (inference only; `qpos` is (1, C, D)).
    pub fn precompute(&mut self, qpos: &Tensor) -> Result<()> {
        let zeros = qpos.zeros_like()?;
        let mut ctx = Ctx::inference();
        let (y, cross_q) = self.layers[0].self_block(&zeros, qpos, &mut ctx)?;
        self.cache = Some(Layer0Cache { y, cross_q });
        Ok(())
    }

    /// `mem`: encoder output (B, S, D); `mem_pos`: (1, S, D); `qpos`: (1, C, D). → (B, C, D)
    pub fn forward(
        &self,
        mem: &Tensor,
        mem_pos: &Tensor,
        qpos: &Tensor,
        ctx: &mut Ctx,
    ) -> Result<Tensor> {
        let b = mem.dim(0)?;
        let mem_k = broadcast_add(mem, mem_pos)?;
        let mut y: Option<Tensor> = None;
        for (i, layer) in self.layers.iter().enumerate() {
            let (sy, qh) = match (&self.cache, i, ctx.train) {
                (Some(c), 0, false) => (c.y.clone(), c.cross_q.clone()),
                _ => {
                    let input = match &y {
                        Some(y) => y.clone(),
                        None => Tensor::zeros(
                            (b, qpos.dim(1)?, qpos.dim(2)?),
                            qpos.dtype(),
                            qpos.device(),
                        )?,
                    };
                    layer.self_block(&input, qpos, ctx)?
                }
            };
            y = Some(layer.cross_block(&sy, &qh, &mem_k, mem, ctx)?);
        }
        let y = y.ok_or_else(|| candle_core::Error::Msg("decoder has no layers".into()))?;
        self.norm.forward(&y, ctx.train)
    }
}
