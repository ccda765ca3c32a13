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
use super::layers::{Ctx, FeedForward, Kernels, LayerNorm, Mha};
use super::row_pack::RowPack;

#[derive(Debug, Clone)]
pub struct DecoderLayer {
    self_attn: Mha,
    multihead_attn: Mha,
    ff: FeedForward,
    norm1: LayerNorm,
    norm2: LayerNorm,
    norm3: LayerNorm,
    pre_norm: bool,
    kernels: Kernels,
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
    pub fn new(vb: VarBuilder, cfg: &ActConfig, k: Kernels) -> Result<DecoderLayer> {
        let d = cfg.dim_model;
        Ok(DecoderLayer {
            self_attn: Mha::new(vb.pp("self_attn"), d, cfg.n_heads, k)?,
            multihead_attn: Mha::new(vb.pp("multihead_attn"), d, cfg.n_heads, k)?,
            ff: FeedForward::new(&vb, d, cfg.dim_feedforward, cfg.activation, k)?,
            norm1: LayerNorm::new(vb.pp("norm1"), d, k)?,
            norm2: LayerNorm::new(vb.pp("norm2"), d, k)?,
            norm3: LayerNorm::new(vb.pp("norm3"), d, k)?,
            pre_norm: cfg.pre_norm,
            kernels: k,
        })
    }

    /// Self-attention block and the cross-attention query heads.
    fn self_block(&self, y: &Tensor, qpos: &Tensor, ctx: &mut Ctx) -> Result<(Tensor, Tensor)> {
        let (t, k) = (ctx.train, self.kernels);
        if self.pre_norm {
            let n = self.norm1.forward(y, t)?;
            let q = k.broadcast_add(&n, qpos)?;
            let a = self.self_attn.forward(&q, &q, &n, None, ctx)?;
            let y = (y + ctx.dropout(k, &a, None)?)?;
            let n = self.norm2.forward(&y, t)?;
            let qh = self
                .multihead_attn
                .queries(&k.broadcast_add(&n, qpos)?, t)?;
            Ok((y, qh))
        } else {
            let q = k.broadcast_add(y, qpos)?;
            let a = self.self_attn.forward(&q, &q, y, None, ctx)?;
            let y = self.norm1.forward(&(y + ctx.dropout(k, &a, None)?)?, t)?;
            let qh = self
                .multihead_attn
                .queries(&k.broadcast_add(&y, qpos)?, t)?;
            Ok((y, qh))
        }
    }

    /// Training: [`DecoderLayer::self_block`] of a zero input `(B, C, D)` (the first
    /// layer's; inference reads it from the cache): its norms and projections are the same
    /// for every sample, so they run once on `(1, C, D)` and are broadcast to the batch
    /// before attention's core, whose dropout then differs per sample. The same values and
    /// random draws as on the zero batch.
    fn self_block_from_zeros(
        &self,
        qpos: &Tensor,
        b: usize,
        ctx: &mut Ctx,
    ) -> Result<(Tensor, Tensor)> {
        let (t, k) = (ctx.train, self.kernels);
        let zeros = qpos.zeros_like()?;
        if self.pre_norm {
            let n = self.norm1.forward(&zeros, t)?;
            let q = k.broadcast_add(&n, qpos)?;
            let a = self.self_attn.forward_shared(&q, &q, &n, b, ctx)?;
            let y = ctx.dropout(k, &a, None)?;
            let n = self.norm2.forward(&y, t)?;
            let qh = self
                .multihead_attn
                .queries(&k.broadcast_add(&n, qpos)?, t)?;
            Ok((y, qh))
        } else {
            let a = self.self_attn.forward_shared(qpos, qpos, &zeros, b, ctx)?;
            let y = self.norm1.forward(&ctx.dropout(k, &a, None)?, t)?;
            let qh = self
                .multihead_attn
                .queries(&k.broadcast_add(&y, qpos)?, t)?;
            Ok((y, qh))
        }
    }

    /// Cross-attention and feed-forward. With `kept` (training), every part after
    /// attention's core runs on the kept query rows only and the output is packed `(R, D)`
    /// ([`RowPack`]), with the unpacked pass's dropout masks.
    fn cross_block(
        &self,
        y: &Tensor,
        qh: &Tensor,
        mem_k: &Tensor,
        mem: &Tensor,
        kept: Option<&RowPack>,
        ctx: &mut Ctx,
    ) -> Result<Tensor> {
        let (t, k) = (ctx.train, self.kernels);
        let b = mem.dim(0)?;
        let y = if y.dim(0)? != b {
            y.broadcast_as((b, y.dim(1)?, y.dim(2)?))?.contiguous()?
        } else {
            y.clone()
        };
        let y = match kept {
            Some(p) => p.pack(&y)?,
            None => y,
        };
        let a = self
            .multihead_attn
            .attend_kept(qh, mem_k, mem, None, kept, ctx)?;
        if self.pre_norm {
            let y = (&y + ctx.dropout(k, &a, kept)?)?;
            let n = self.norm3.forward(&y, t)?;
            let f = self.ff.forward_packed(&n, kept, ctx)?;
            y + ctx.dropout(k, &f, kept)?
        } else {
            let y = self.norm2.forward(&(&y + ctx.dropout(k, &a, kept)?)?, t)?;
            let f = self.ff.forward_packed(&y, kept, ctx)?;
            self.norm3.forward(&(&y + ctx.dropout(k, &f, kept)?)?, t)
        }
    }
}

#[derive(Debug, Clone)]
pub struct Decoder {
    layers: Vec<DecoderLayer>,
    norm: LayerNorm,
    cache: Option<Layer0Cache>,
    kernels: Kernels,
}

impl Decoder {
    pub fn new(vb: VarBuilder, cfg: &ActConfig, k: Kernels) -> Result<Decoder> {
        let layers = (0..cfg.n_decoder_layers)
            .map(|i| DecoderLayer::new(vb.pp("layers").pp(i), cfg, k))
            .collect::<Result<Vec<_>>>()?;
        Ok(Decoder {
            layers,
            norm: LayerNorm::new(vb.pp("norm"), cfg.dim_model, k)?,
            cache: None,
            kernels: k,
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

    /// `mem`: encoder output (B, S, D); `mem_pos`: (1, S, D); `qpos`: (1, C, D) → (B, C, D).
    /// In training with `kept`, the last layer's cross-attention
    /// output projection, feed-forward block and norms, and the final norm, run on the kept
    /// query rows only (each query's output depends on the others only through the
    /// self-attention before them). The rows left out come back as zeros: the loss masks
    /// them (padded actions).
    pub fn forward_kept(
        &self,
        mem: &Tensor,
        mem_pos: &Tensor,
        qpos: &Tensor,
        kept: Option<&RowPack>,
        ctx: &mut Ctx,
    ) -> Result<Tensor> {
        let kept = kept.filter(|p| ctx.train && p.drops_any());
        let b = mem.dim(0)?;
        let mem_k = self.kernels.broadcast_add(mem, mem_pos)?;
        let mut y: Option<Tensor> = None;
        for (i, layer) in self.layers.iter().enumerate() {
            let (sy, qh) = match (&self.cache, i, ctx.train) {
                (Some(c), 0, false) => (c.y.clone(), c.cross_q.clone()),
                (_, 0, true) => layer.self_block_from_zeros(qpos, b, ctx)?,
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
            let last = i + 1 == self.layers.len();
            let rows = kept.filter(|_| last);
            y = Some(layer.cross_block(&sy, &qh, &mem_k, mem, rows, ctx)?);
        }
        let y = y.ok_or_else(|| candle_core::Error::Msg("decoder has no layers".into()))?;
        let y = self.norm.forward(&y, ctx.train)?;
        match kept {
            Some(p) => p.unpack(&y),
            None => Ok(y),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::act::test_util::{assert_close_relative, assert_gradients_close};
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    fn config(pre_norm: bool, layers: usize) -> ActConfig {
        let json = format!(
            r#"{{"input_features":{{"observation.environment_state":{{"type":"ENV","shape":[2]}}}},
            "output_features":{{"action":{{"type":"ACTION","shape":[2]}}}},
            "dim_model":16,"n_heads":4,"dim_feedforward":24,"pre_norm":{pre_norm},
            "chunk_size":5,"n_action_steps":1,"n_decoder_layers":{layers},"dropout":0.3}}"#
        );
        ActConfig::from_json(&json, "test").unwrap()
    }

    /// With the padded queries left out of the last layer's row-wise parts, the kept rows'
    /// outputs and the parameters' gradients of a loss on the kept rows are the unpacked
    /// pass's, dropout on; the rows left out are zeros.
    #[test]
    fn kept_rows_equal_the_unpacked_pass_with_dropout() {
        let dev = Device::Cpu;
        for (pre_norm, layers) in [(false, 1), (true, 2)] {
            let cfg = config(pre_norm, layers);
            let varmap = VarMap::new();
            let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
            let dec = Decoder::new(vb.pp("decoder"), &cfg, Kernels::Cpu).unwrap();
            for v in varmap.data().lock().unwrap().values() {
                v.set(&Tensor::randn(0f32, 0.5, v.shape(), &dev).unwrap())
                    .unwrap();
            }
            let mem = Tensor::randn(0f32, 1.0, (3, 4, 16), &dev).unwrap();
            let mem_pos = Tensor::randn(0f32, 1.0, (1, 4, 16), &dev).unwrap();
            let qpos = Tensor::randn(0f32, 1.0, (1, 5, 16), &dev).unwrap();
            let pad: Vec<Vec<bool>> = [0, 2, 4]
                .iter()
                .map(|&n| (0..5).map(|c| c >= 5 - n).collect())
                .collect();
            let keep: Vec<f32> = pad
                .iter()
                .flat_map(|r| r.iter().flat_map(|&p| [if p { 0.0 } else { 1.0 }; 16]))
                .collect();
            let keep = Tensor::from_vec(keep, (3, 5, 16), &dev).unwrap();
            let pack = RowPack::new(&pad, 0, &dev).unwrap();
            let run = |kept: Option<&RowPack>| {
                let mut ctx = Ctx::training(0.3, 9);
                let y = dec
                    .forward_kept(&mem, &mem_pos, &qpos, kept, &mut ctx)
                    .unwrap();
                let loss = (&y * &keep).unwrap().sin().unwrap().sum_all().unwrap();
                (y, loss.backward().unwrap())
            };
            let (y_k, g_k) = run(Some(&pack));
            let (y_u, g_u) = run(None);
            let label = format!("pre-norm {pre_norm}, {layers} layers");
            let y_u_kept = (&y_u * &keep).unwrap();
            assert_close_relative(&y_k, &y_u_kept, 1e-5, &label);
            assert_gradients_close(&varmap, &g_k, &g_u, 1e-5, &label);
        }
    }

    /// The first layer's self-attention block with its projections computed once for the
    /// batch gives what it gives on a batch of zeros: outputs, and gradients (the trained
    /// query positions' included) with dropout on.
    #[test]
    fn shared_first_block_equals_the_zero_batch() {
        let dev = Device::Cpu;
        for pre_norm in [false, true] {
            let cfg = config(pre_norm, 1);
            let varmap = VarMap::new();
            let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
            let layer = DecoderLayer::new(vb.pp("layer"), &cfg, Kernels::Cpu).unwrap();
            for v in varmap.data().lock().unwrap().values() {
                v.set(&Tensor::randn(0f32, 0.5, v.shape(), &dev).unwrap())
                    .unwrap();
            }
            let qpos = candle_core::Var::randn(0f32, 1.0, (1, 5, 16), &dev).unwrap();
            let qpos = qpos.as_tensor();
            let run = |shared: bool| {
                let mut ctx = Ctx::training(0.3, 4);
                let (y, qh) = if shared {
                    layer.self_block_from_zeros(qpos, 3, &mut ctx).unwrap()
                } else {
                    let zeros = Tensor::zeros((3, 5, 16), DType::F32, &dev).unwrap();
                    layer.self_block(&zeros, qpos, &mut ctx).unwrap()
                };
                let loss = (y.sin().unwrap().sum_all().unwrap()
                    + qh.sqr().unwrap().sum_all().unwrap())
                .unwrap();
                (y, qh, loss.backward().unwrap())
            };
            let (y_s, q_s, g_s) = run(true);
            let (y_z, q_z, g_z) = run(false);
            let label = format!("pre-norm {pre_norm}");
            assert_close_relative(&y_s, &y_z, 1e-5, &format!("y, {label}"));
            assert_close_relative(&q_s, &q_z, 1e-5, &format!("queries, {label}"));
            let (a, e) = (g_s.get(qpos).unwrap(), g_z.get(qpos).unwrap());
            assert_close_relative(a, e, 1e-5, &format!("dqpos, {label}"));
            assert_gradients_close(&varmap, &g_s, &g_z, 1e-5, &label);
        }
    }
}
