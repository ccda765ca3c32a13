//! The VAE encoder used only in training (`model.vae_encoder*`): a transformer over
//! `[cls, state, actions]` with a key-padding mask on padded actions, whose cls output gives
//! the latent's mean and log-variance.

use candle_core::{Result, Tensor};
use candle_nn::VarBuilder;

use super::config::ActConfig;
use super::encoder::Encoder;
use super::layers::{additive_mask, Ctx, Linear};
use super::position::sinusoid_1d;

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
    pub fn new(vb: &VarBuilder, cfg: &ActConfig) -> Result<VaeEncoder> {
        let d = cfg.dim_model;
        let has_state = cfg.state_feature().is_some();
        let s = 1 + usize::from(has_state) + cfg.chunk_size;
        let pos_const = Tensor::from_vec(sinusoid_1d(s, d), (1, s, d), vb.device())?;
        Ok(VaeEncoder {
            cls_embed: vb.pp("vae_encoder_cls_embed").get((1, d), "weight")?,
            state_proj: if has_state {
                Some(Linear::new(
                    vb.pp("vae_encoder_robot_state_input_proj"),
                    cfg.state_dim(),
                    d,
                )?)
            } else {
                None
            },
            action_proj: Linear::new(vb.pp("vae_encoder_action_input_proj"), cfg.action_dim(), d)?,
            encoder: Encoder::new(vb.pp("vae_encoder"), cfg, cfg.n_vae_encoder_layers)?,
            pos_enc: vb.get((1, s, d), "vae_encoder_pos_enc")?,
            pos_const,
            latent_out: Linear::new(
                vb.pp("vae_encoder_latent_output_proj"),
                d,
                2 * cfg.latent_dim,
            )?,
            latent_dim: cfg.latent_dim,
        })
    }

    /// `state`: (B, Sd) normalised; `actions`: (B, C, A) normalised; `pad[b][c]` true where the
    /// action is padding. Returns (mu, logvar), each (B, latent).
    pub fn forward(
        &self,
        state: Option<&Tensor>,
        actions: &Tensor,
        pad: &[Vec<bool>],
        ctx: &mut Ctx,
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
        let mask = additive_mask(&mask_rows, x.device())?;
        // Only the cls token's output is used, so the last layer computes only its row.
        let cls = self
            .encoder
            .forward_leading(&x, &self.pos_const, Some(&mask), ctx, 1)?
            .squeeze(1)?;
        let lat = self.latent_out.forward(&cls)?;
        Ok((
            lat.narrow(1, 0, self.latent_dim)?,
            lat.narrow(1, self.latent_dim, self.latent_dim)?,
        ))
    }
}
