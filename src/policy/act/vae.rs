//! The VAE encoder used only in training (`model.vae_encoder*`): a transformer over
//! `[cls, state, actions]` with a key-padding mask on padded actions, whose cls output gives
//! the latent's mean and log-variance.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use super::config::ActConfig;
use super::encoder::Encoder;
use super::layers::{linear, Ctx, Kernels, Linear};
use super::position::sinusoid_1d;
use super::row_pack::RowPack;

#[derive(Debug, Clone)]
pub struct VaeEncoder {
    cls_embed: Tensor,
    state_proj: Option<Linear>,
    action_proj: Linear,
    encoder: Encoder,
    /// The `vae_encoder_pos_enc` buffer (kept so the state dict matches LeRobot).
    pub pos_enc: Tensor,
    pos_const: Tensor,
    latent_out: Linear,
    latent_dim: usize,
}

impl VaeEncoder {
    /// `vb` points at `model`.
    pub fn new(vb: &VarBuilder, cfg: &ActConfig, k: Kernels) -> Result<VaeEncoder> {
        let d = cfg.dim_model;
        let has_state = cfg.state_feature().is_some();
        let s = 1 + usize::from(has_state) + cfg.chunk_size;
        let pos_const = Tensor::from_vec(sinusoid_1d(s, d), (1, s, d), vb.device())?;
        Ok(VaeEncoder {
            cls_embed: vb.pp("vae_encoder_cls_embed").get((1, d), "weight")?,
            state_proj: if has_state {
                Some(linear(
                    vb.pp("vae_encoder_robot_state_input_proj"),
                    cfg.state_dim(),
                    d,
                    k,
                )?)
            } else {
                None
            },
            action_proj: linear(
                vb.pp("vae_encoder_action_input_proj"),
                cfg.action_dim(),
                d,
                k,
            )?,
            encoder: Encoder::new(vb.pp("vae_encoder"), cfg, cfg.n_vae_encoder_layers, k)?,
            pos_enc: vb.get((1, s, d), "vae_encoder_pos_enc")?,
            pos_const,
            latent_out: linear(
                vb.pp("vae_encoder_latent_output_proj"),
                d,
                2 * cfg.latent_dim,
                k,
            )?,
            latent_dim: cfg.latent_dim,
        })
    }

    /// `state`: (B, Sd) normalised; `actions`: (B, C, A) normalised; `pad[b][c]` true where the
    /// action is padding. Returns (mu, logvar), each (B, latent).
    ///
    /// In training the padded actions' rows are left out of every row-wise part of the
    /// encoder ([`RowPack`]): they are masked as keys and only the cls output is read, so
    /// nothing kept depends on them. The result, and the random draws, are the unpacked
    /// pass's.
    pub fn forward(
        &self,
        state: Option<&Tensor>,
        actions: &Tensor,
        pad: &[Vec<bool>],
        ctx: &mut Ctx,
    ) -> Result<(Tensor, Tensor)> {
        let packed = ctx.train;
        self.forward_packed_or_not(state, actions, pad, ctx, packed)
    }

    fn forward_packed_or_not(
        &self,
        state: Option<&Tensor>,
        actions: &Tensor,
        pad: &[Vec<bool>],
        ctx: &mut Ctx,
        packed: bool,
    ) -> Result<(Tensor, Tensor)> {
        let b = actions.dim(0)?;
        let d = self.cls_embed.dim(1)?;
        let mut tokens = vec![self
            .cls_embed
            .unsqueeze(0)?
            .broadcast_as((b, 1, d))?
            .contiguous()?];
        let mut lead = vec![false];
        if let (Some(p), Some(s)) = (&self.state_proj, state) {
            tokens.push(p.forward(s)?.unsqueeze(1)?);
            lead.push(false);
        }
        tokens.push(self.action_proj.forward(actions)?);
        let x = Tensor::cat(&tokens, 1)?;
        let mask_rows: Vec<Vec<bool>> = pad
            .iter()
            .map(|r| lead.iter().copied().chain(r.iter().copied()).collect())
            .collect();
        // Only the cls token's output is used, so the last layer computes only its row.
        let pack = RowPack::new(&mask_rows, lead.len(), x.device())?;
        let cls = if packed && pack.drops_any() {
            let pos = pack.pack_constant(&self.pos_const)?;
            self.encoder
                .forward_packed(&pack.pack(&x)?, &pos, &pack, ctx, 1)?
        } else {
            let mask = pack.key_mask();
            self.encoder
                .forward_leading(&x, &self.pos_const, Some(mask), ctx, 1)?
        }
        .squeeze(1)?;
        let lat = self.latent_out.forward(&cls)?;
        Ok((
            lat.narrow(1, 0, self.latent_dim)?,
            lat.narrow(1, self.latent_dim, self.latent_dim)?,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::act::test_util::{assert_close_relative, assert_gradients_close};
    use candle_core::{DType, Device};
    use candle_nn::VarMap;

    fn config(pre_norm: bool, act: &str) -> ActConfig {
        let json = format!(
            r#"{{"input_features":{{"observation.state":{{"type":"STATE","shape":[3]}},
            "observation.environment_state":{{"type":"ENV","shape":[2]}}}},
            "output_features":{{"action":{{"type":"ACTION","shape":[2]}}}},
            "dim_model":16,"n_heads":4,"dim_feedforward":24,"pre_norm":{pre_norm},
            "feedforward_activation":"{act}","chunk_size":6,"n_action_steps":1,
            "n_vae_encoder_layers":3,"dropout":0.3}}"#
        );
        ActConfig::from_json(&json, "test").unwrap()
    }

    /// Leaving the padded actions out (training's packed pass) gives the unpacked pass's mean
    /// and log-variance and parameter gradients, with dropout on: the same masks are drawn.
    #[test]
    fn the_packed_pass_equals_the_unpacked_one_with_dropout() {
        let dev = Device::Cpu;
        for (pre_norm, act) in [(false, "relu"), (true, "gelu")] {
            let cfg = config(pre_norm, act);
            let varmap = VarMap::new();
            let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
            let vae = VaeEncoder::new(&vb.pp("model"), &cfg, Kernels::Cpu).unwrap();
            for v in varmap.data().lock().unwrap().values() {
                v.set(&Tensor::randn(0f32, 0.5, v.shape(), &dev).unwrap())
                    .unwrap();
            }
            let state = Tensor::randn(0f32, 1.0, (3, 3), &dev).unwrap();
            let actions = Tensor::randn(0f32, 1.0, (3, 6, 2), &dev).unwrap();
            let pad: Vec<Vec<bool>> = [0, 2, 5]
                .iter()
                .map(|&n| (0..6).map(|c| c >= 6 - n).collect())
                .collect();
            let run = |packed: bool| {
                let mut ctx = Ctx::training(cfg.dropout, 5);
                let (mu, logvar) = vae
                    .forward_packed_or_not(Some(&state), &actions, &pad, &mut ctx, packed)
                    .unwrap();
                let loss = (mu.sqr().unwrap().sum_all().unwrap()
                    + logvar.sin().unwrap().sum_all().unwrap())
                .unwrap();
                (mu, logvar, loss.backward().unwrap())
            };
            let (mu_p, lv_p, g_p) = run(true);
            let (mu_u, lv_u, g_u) = run(false);
            let label = format!("pre-norm {pre_norm}, {act}");
            assert_close_relative(&mu_p, &mu_u, 1e-5, &format!("mu, {label}"));
            assert_close_relative(&lv_p, &lv_u, 1e-5, &format!("logvar, {label}"));
            assert_gradients_close(&varmap, &g_p, &g_u, 1e-5, &label);
        }
    }
}
