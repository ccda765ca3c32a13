//! The ACT / PACT network (`model.*` in LeRobot's state dict): backbone per camera, 1×1 input
//! projection, 2-D sine positions, the 1-D tokens (latent, state, env, PACT phase), encoder,
//! decoder and action head. Inputs are already normalised; outputs are normalised actions.

use candle_core::{DType, Device, Result, Tensor};
use candle_nn::VarBuilder;

use super::backbone::{resnet18_out, Resnet18};
use super::config::{ActConfig, BackboneKind};
use super::decoder::Decoder;
use super::encoder::Encoder;
use super::layers::{linear, Ctx, Kernels, Linear};
use super::position::sine_2d;
use super::row_pack::RowPack;
use super::small_backbone::{small_out, SmallBackbone};
use super::vae::VaeEncoder;
use crate::policy::phase::{fourier_features, fourier_features_tensor};

/// Normalised model inputs for a batch.
#[derive(Debug, Clone)]
pub struct ModelInput {
    /// (B, Sd)
    pub state: Option<Tensor>,
    /// (B, Senv)
    pub env: Option<Tensor>,
    /// Per camera in config order, (B, 3, H, W).
    pub images: Vec<Tensor>,
    /// PACT: phase per batch row.
    pub phase: Vec<f32>,
}

/// Training targets for the VAE path.
pub struct VaeTargets<'a> {
    /// (B, C, A) normalised actions.
    pub actions: &'a Tensor,
    /// `pad[b][c]`: the action is padding.
    pub pad: &'a [Vec<bool>],
    /// Leave the padded actions' queries out of the decoder's last row-wise parts: their
    /// predictions then come back as the action head's bias, which a loss that masks them
    /// (training's) never reads. False: every prediction computed (a forward to compare).
    pub skip_padded: bool,
}

#[derive(Debug, Clone)]
enum Backbone {
    Resnet(Resnet18),
    Small(SmallBackbone),
}

impl Backbone {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        match self {
            Backbone::Resnet(r) => r.forward(x),
            Backbone::Small(s) => s.forward(x),
        }
    }
}

/// Feature-map (h, w) of the configured backbone for an input of (H, W).
pub fn feature_map_size(cfg: &ActConfig, h: usize, w: usize) -> (usize, usize) {
    match &cfg.backbone {
        BackboneKind::Resnet18 => (resnet18_out(h), resnet18_out(w)),
        BackboneKind::Small { channels } => {
            (small_out(h, channels.len()), small_out(w, channels.len()))
        }
    }
}

#[derive(Debug, Clone)]
pub struct ActModel {
    pub cfg: ActConfig,
    /// Backbone and 1×1 projection; absent when the config has no cameras (as in LeRobot).
    backbone: Option<Backbone>,
    img_proj: Option<Linear>,
    state_proj: Option<Linear>,
    env_proj: Option<Linear>,
    latent_proj: Linear,
    phase_proj: Option<Linear>,
    pos_1d: Tensor,
    /// Sine positions of every camera's tokens, concatenated: (S_img, D).
    pos_img: Tensor,
    /// Inference cache of the whole encoder position table, (1, S, D).
    pos_cache: Option<Tensor>,
    decoder_pos: Tensor,
    encoder: Encoder,
    decoder: Decoder,
    action_head: Linear,
    pub vae: Option<VaeEncoder>,
    kernels: Kernels,
}

impl ActModel {
    /// Build from a VarBuilder rooted at the state-dict root (keys start with `model.`).
    /// `training`: keep the backbone unfolded and build the VAE encoder (if `use_vae`). The
    /// kernels are the fast CPU ones for f32 on the CPU, candle's ops elsewhere.
    pub fn new(vb: VarBuilder, cfg: &ActConfig, training: bool) -> Result<ActModel> {
        let kernels = Kernels::select(vb.device(), vb.dtype());
        ActModel::with_kernels(vb, cfg, training, kernels)
    }

    /// [`ActModel::new`] computing through `kernels`.
    pub fn with_kernels(
        vb: VarBuilder,
        cfg: &ActConfig,
        training: bool,
        k: Kernels,
    ) -> Result<ActModel> {
        let vb = vb.pp("model");
        let d = cfg.dim_model;
        let has_images = !cfg.cameras().is_empty();
        let backbone =
            match (&cfg.backbone, has_images) {
                (_, false) => None,
                (BackboneKind::Resnet18, true) => Some(Backbone::Resnet(Resnet18::new(
                    vb.pp("backbone"),
                    !training,
                    k,
                )?)),
                (BackboneKind::Small { channels }, true) => Some(Backbone::Small(
                    SmallBackbone::new(vb.pp("backbone"), channels, k)?,
                )),
            };
        let cf = cfg.backbone.out_channels();
        let ip = vb.pp("encoder_img_feat_input_proj");
        // A 1×1 convolution in the checkpoint: a linear layer over the feature channels.
        let img_proj = if has_images {
            Some(k.linear(
                ip.get((d, cf, 1, 1), "weight")?.reshape((d, cf))?,
                ip.get(d, "bias")?,
            )?)
        } else {
            None
        };
        let state_proj = match cfg.state_feature() {
            Some(f) => Some(linear(
                vb.pp("encoder_robot_state_input_proj"),
                f.shape[0],
                d,
                k,
            )?),
            None => None,
        };
        let env_proj = match cfg.env_feature() {
            Some(f) => Some(linear(
                vb.pp("encoder_env_state_input_proj"),
                f.shape[0],
                d,
                k,
            )?),
            None => None,
        };
        let latent_proj = linear(vb.pp("encoder_latent_input_proj"), cfg.latent_dim, d, k)?;
        let phase_proj = if cfg.pact {
            Some(linear(
                vb.pp("encoder_phase_input_proj"),
                2 * cfg.phase_fourier_features,
                d,
                k,
            )?)
        } else {
            None
        };
        let pos_1d = vb
            .pp("encoder_1d_feature_pos_embed")
            .get((cfg.n_1d_tokens(), d), "weight")?;
        let mut pos = Vec::new();
        for cam in cfg.cameras() {
            let (h, w) = feature_map_size(cfg, cam.shape[1], cam.shape[2]);
            pos.extend(sine_2d(h, w, d));
        }
        let n_img = pos.len() / d;
        let pos_img = Tensor::from_vec(pos, (n_img, d), vb.device())?;
        let decoder_pos = vb
            .pp("decoder_pos_embed")
            .get((cfg.chunk_size, d), "weight")?;
        let encoder = Encoder::new(vb.pp("encoder"), cfg, cfg.n_encoder_layers, k)?;
        let mut decoder = Decoder::new(vb.pp("decoder"), cfg, k)?;
        let action_head = linear(vb.pp("action_head"), d, cfg.action_dim(), k)?;
        let vae = if training && cfg.use_vae {
            Some(VaeEncoder::new(&vb, cfg, k)?)
        } else {
            None
        };
        let mut pos_cache = None;
        if !training {
            decoder.precompute(&decoder_pos.unsqueeze(0)?)?;
            pos_cache = Some(Tensor::cat(&[&pos_1d, &pos_img], 0)?.unsqueeze(0)?);
        }
        Ok(ActModel {
            cfg: cfg.clone(),
            backbone,
            img_proj,
            state_proj,
            env_proj,
            latent_proj,
            phase_proj,
            pos_1d,
            pos_img,
            pos_cache,
            decoder_pos,
            encoder,
            decoder,
            action_head,
            vae,
            kernels: k,
        })
    }

    pub fn device(&self) -> &Device {
        self.pos_img.device()
    }

    /// The kernels this model computes through.
    pub fn kernels(&self) -> Kernels {
        self.kernels
    }

    /// Per-camera image tokens (B, h·w, D), row-major.
    fn image_tokens(&self, img: &Tensor) -> Result<Tensor> {
        let (Some(backbone), Some(proj)) = (&self.backbone, &self.img_proj) else {
            return Err(candle_core::Error::Msg(
                "this model has no image inputs".into(),
            ));
        };
        let fm = backbone.forward(img)?;
        let (b, c, h, w) = fm.dims4()?;
        let flat = fm.reshape((b, c, h * w))?.transpose(1, 2)?; // (B, hw, C)
        proj.forward(&flat)
    }

    /// Forward pass. With `vae` targets (training) the latent is sampled from the VAE
    /// encoder and (mu, logvar) are returned. → (actions (B, C, A), Option<(mu, logvar)>)
    pub fn forward(
        &self,
        input: &ModelInput,
        vae: Option<VaeTargets>,
        ctx: &mut Ctx,
    ) -> Result<(Tensor, Option<(Tensor, Tensor)>)> {
        self.forward_with_phase(input, None, vae, ctx)
    }

    /// [`forward`](Self::forward) with the PACT phase given as a tensor `(B,)` of values in
    /// [0, 1] (the caller clamps) instead of `input.phase`: its Fourier features are computed
    /// with tensor ops ([`fourier_features_tensor`]), bit-identical to the CPU features, so a
    /// gradient reaches the phase (saliency). `None` uses `input.phase`; ACT ignores both.
    pub fn forward_with_phase(
        &self,
        input: &ModelInput,
        phase: Option<&Tensor>,
        vae: Option<VaeTargets>,
        ctx: &mut Ctx,
    ) -> Result<(Tensor, Option<(Tensor, Tensor)>)> {
        let cfg = &self.cfg;
        let dev = self.device().clone();
        let b = input
            .state
            .as_ref()
            .or(input.env.as_ref())
            .or(input.images.first())
            .map(|t| t.dim(0))
            .transpose()?
            .unwrap_or(1);
        let d = cfg.dim_model;
        let pad = vae.as_ref().filter(|t| t.skip_padded).map(|t| t.pad);
        let (latent, mu_logvar) = match (&self.vae, vae, ctx.train) {
            (Some(enc), Some(t), true) => {
                let (mu, logvar) = enc.forward(input.state.as_ref(), t.actions, t.pad, ctx)?;
                let noise = if ctx.sample_latent {
                    ctx.randn(&[b, cfg.latent_dim], &dev)?
                } else {
                    Tensor::zeros((b, cfg.latent_dim), DType::F32, &dev)?
                };
                let z = (&mu + (logvar.affine(0.5, 0.0)?.exp()? * noise)?)?;
                (self.latent_proj.forward(&z)?, Some((mu, logvar)))
            }
            _ => (
                self.latent_proj
                    .bias
                    .unsqueeze(0)?
                    .broadcast_as((b, d))?
                    .contiguous()?,
                None,
            ),
        };
        let mut tokens = vec![latent.unsqueeze(1)?];
        if let Some(p) = &self.state_proj {
            let s = input.state.as_ref().ok_or_else(|| {
                candle_core::Error::Msg("the model needs observation.state".into())
            })?;
            tokens.push(p.forward(s)?.unsqueeze(1)?);
        }
        if let Some(p) = &self.env_proj {
            let s = input.env.as_ref().ok_or_else(|| {
                candle_core::Error::Msg("the model needs the environment state".into())
            })?;
            tokens.push(p.forward(s)?.unsqueeze(1)?);
        }
        if let (Some(p), Some(pt)) = (&self.phase_proj, phase) {
            if pt.dims() != [b] {
                return Err(candle_core::Error::Msg(format!(
                    "PACT needs a phase tensor of shape ({b},), got {:?}",
                    pt.dims()
                )));
            }
            let ft = fourier_features_tensor(pt, cfg.phase_fourier_features)?;
            tokens.push(p.forward(&ft)?.unsqueeze(1)?);
        } else if let Some(p) = &self.phase_proj {
            if input.phase.len() != b {
                return Err(candle_core::Error::Msg(format!(
                    "PACT needs one phase per batch row ({b}), got {}",
                    input.phase.len()
                )));
            }
            let f = cfg.phase_fourier_features;
            let feats: Vec<f32> = input
                .phase
                .iter()
                .flat_map(|&p| fourier_features(p, f))
                .collect();
            let ft = Tensor::from_vec(feats, (b, 2 * f), &dev)?;
            tokens.push(p.forward(&ft)?.unsqueeze(1)?);
        }
        if input.images.len() != cfg.cameras().len() {
            return Err(candle_core::Error::Msg(format!(
                "the model needs {} camera images, got {}",
                cfg.cameras().len(),
                input.images.len()
            )));
        }
        // One backbone pass over all cameras when their images have the same size (the
        // backbone is shared and per-sample): fewer, wider convolution products.
        let same_size = input.images.windows(2).all(|p| p[0].dims() == p[1].dims());
        if input.images.len() > 1 && same_size {
            let rows = input.images[0].dim(0)?;
            let all = self.image_tokens(&Tensor::cat(&input.images, 0)?)?;
            for k in 0..input.images.len() {
                tokens.push(all.narrow(0, k * rows, rows)?);
            }
        } else {
            for img in &input.images {
                tokens.push(self.image_tokens(img)?);
            }
        }
        let x = Tensor::cat(&tokens, 1)?;
        let pos = match (&self.pos_cache, ctx.train) {
            (Some(p), false) => p.clone(),
            _ => Tensor::cat(&[&self.pos_1d, &self.pos_img], 0)?.unsqueeze(0)?,
        };
        let mem = self.encoder.forward(&x, &pos, None, ctx)?;
        // Training with `skip_padded`: the padded actions' queries skip the decoder's last
        // row-wise parts.
        let kept = match pad {
            Some(pad) if ctx.train => Some(RowPack::new(pad, 0, &dev)?),
            _ => None,
        };
        let y = self.decoder.forward_kept(
            &mem,
            &pos,
            &self.decoder_pos.unsqueeze(0)?,
            kept.as_ref(),
            ctx,
        )?;
        let actions = self.action_head.forward(&y)?;
        Ok((actions, mu_logvar))
    }
}
