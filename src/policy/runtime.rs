//! A loaded checkpoint as a [`Policy`]: check the input against the config, normalise,
//! predict the chunk, unnormalise. Camera frames (RGB8) become f32 [0,1] CHW tensors with the
//! camera's normalisation fused into the same pass.

use std::path::Path;

use candle_core::{Device, Tensor};

use super::act::config::ActConfig;
use super::act::layers::Ctx;
use super::act::model::{ActModel, ModelInput};
use super::act::normalize::{Affine, Normalizer};
use super::checkpoint::{build_inference_model_on, count_parameters, read_checkpoint};
use super::{Policy, PolicyDevice, PolicyError, PolicyInput, PolicySpec};
use crate::camera::resize::resize_frame;
use crate::camera::Frame;

/// Camera feature key for a camera name (`top` → `observation.images.top`).
pub fn camera_key(name: &str) -> String {
    if name.starts_with("observation.") {
        name.to_string()
    } else {
        format!("observation.images.{name}")
    }
}

/// RGB8 HWC frame → normalised f32 CHW values.
pub fn frame_to_chw(frame: &Frame, affine: &Affine) -> Vec<f32> {
    let (w, h) = (frame.width as usize, frame.height as usize);
    let mut out = vec![0f32; 3 * h * w];
    let plane = h * w;
    for (i, px) in frame.rgb.chunks_exact(3).take(plane).enumerate() {
        for c in 0..3 {
            let v = px[c] as f32 / 255.0;
            out[c * plane + i] =
                (v - affine.center[c]) / affine.norm_scale[c] * affine.mul + affine.add;
        }
    }
    out
}

/// A camera frame as the model's normalised CHW input of `(height, width)`: resized with
/// [`resize_frame`], the filter the training loader uses for `--image-size`, then normalised.
pub fn camera_input(
    frame: &Frame,
    key: &str,
    (height, width): (usize, usize),
    affine: &Affine,
) -> Result<Vec<f32>, PolicyError> {
    if frame.rgb.len() < 3 * frame.width as usize * frame.height as usize {
        return Err(PolicyError::Input(format!(
            "{key}: frame buffer is too short"
        )));
    }
    let frame = resize_frame(frame, width as u32, height as u32).map_err(|e| {
        PolicyError::Input(format!(
            "{key}: {e} (the model was trained on {width}x{height})"
        ))
    })?;
    Ok(frame_to_chw(&frame, affine))
}

/// f32 CHW values in [0,1] → normalised in place.
pub fn normalize_chw(values: &mut [f32], affine: &Affine) {
    let plane = values.len() / 3;
    for (c, chunk) in values.chunks_mut(plane.max(1)).enumerate().take(3) {
        for v in chunk {
            *v = (*v - affine.center[c]) / affine.norm_scale[c] * affine.mul + affine.add;
        }
    }
}

/// An ACT / PACT policy ready for inference.
pub struct ActPolicy {
    model: ActModel,
    norm: Normalizer,
    spec: PolicySpec,
    device: Device,
}

/// Image input for [`ActPolicy::predict_raw`]: CHW f32 in [0, 1].
pub struct RawImage {
    pub key: String,
    pub shape: [usize; 3],
    pub data: Vec<f32>,
}

impl ActPolicy {
    pub fn from_dir(dir: &Path) -> Result<ActPolicy, PolicyError> {
        ActPolicy::from_dir_on(dir, PolicyDevice::Cpu)
    }

    /// [`ActPolicy::from_dir`] on `device` (`--device`).
    pub fn from_dir_on(dir: &Path, device: PolicyDevice) -> Result<ActPolicy, PolicyError> {
        // A device this build or machine cannot run fails before the checkpoint is read.
        let (device, kernels) = device.open()?;
        let ck = read_checkpoint(dir)?;
        let model = build_inference_model_on(&ck, &device, kernels)?;
        let norm = Normalizer::from_stats(&ck.cfg, &ck.stats, &dir.display().to_string())?;
        let num_parameters = count_parameters(&ck.tensors);
        let spec = spec_of(&ck.cfg, num_parameters);
        Ok(ActPolicy {
            model,
            norm,
            spec,
            device,
        })
    }

    pub fn config(&self) -> &ActConfig {
        &self.model.cfg
    }

    /// Predict from f32 inputs (the `pact policy infer` path): state, env, images in [0,1].
    pub fn predict_raw(
        &mut self,
        state: Option<&[f32]>,
        env: Option<&[f32]>,
        images: &[RawImage],
        phase: f32,
    ) -> Result<Vec<Vec<f32>>, PolicyError> {
        let cfg = self.model.cfg.clone();
        let mut imgs = Vec::new();
        for (i, cam) in cfg.cameras().iter().enumerate() {
            let img = images
                .iter()
                .find(|r| r.key == cam.key)
                .ok_or_else(|| PolicyError::Input(format!("missing camera image {}", cam.key)))?;
            let expect = [cam.shape[0], cam.shape[1], cam.shape[2]];
            if img.shape != expect || img.data.len() != expect.iter().product::<usize>() {
                return Err(PolicyError::Input(format!(
                    "{} has shape {:?}, the model was trained on {:?} (resize the camera, no silent resize)",
                    cam.key, img.shape, expect
                )));
            }
            let mut v = img.data.clone();
            normalize_chw(&mut v, &self.norm.cameras[i]);
            imgs.push(v);
        }
        self.run(state, env, imgs, phase)
    }

    fn run(
        &mut self,
        state: Option<&[f32]>,
        env: Option<&[f32]>,
        images: Vec<Vec<f32>>,
        phase: f32,
    ) -> Result<Vec<Vec<f32>>, PolicyError> {
        let cfg = &self.model.cfg;
        let vec_input = |name: &str,
                         want: usize,
                         v: Option<&[f32]>,
                         a: Option<&Affine>|
         -> Result<Option<Tensor>, PolicyError> {
            match (a, v) {
                (None, _) => Ok(None),
                (Some(_), None) => Err(PolicyError::Input(format!("the model needs {name}"))),
                (Some(a), Some(v)) => {
                    if v.len() != want {
                        return Err(PolicyError::Input(format!(
                            "{name} has {} values, the model expects {want}",
                            v.len()
                        )));
                    }
                    if v.iter().any(|x| !x.is_finite()) {
                        return Err(PolicyError::Input(format!(
                            "{name} contains NaN or infinity"
                        )));
                    }
                    Tensor::from_vec(a.normalize(v), (1, want), &self.device)
                        .map(Some)
                        .map_err(PolicyError::from)
                }
            }
        };
        let state = vec_input(
            "observation.state",
            cfg.state_dim(),
            state,
            self.norm.state.as_ref(),
        )?;
        let env_dim = cfg.env_feature().map(|f| f.shape[0]).unwrap_or(0);
        let env = vec_input(
            "the environment state",
            env_dim,
            env,
            self.norm.env.as_ref(),
        )?;
        let mut img_t = Vec::new();
        for (cam, v) in cfg.cameras().iter().zip(images) {
            img_t.push(
                Tensor::from_vec(v, (1, 3, cam.shape[1], cam.shape[2]), &self.device)
                    .map_err(PolicyError::from)?,
            );
        }
        let input = ModelInput {
            state,
            env,
            images: img_t,
            phase: vec![phase.clamp(0.0, 1.0)],
        };
        let (actions, _) = self
            .model
            .forward(&input, None, &mut Ctx::inference())
            .map_err(PolicyError::from)?;
        let rows: Vec<Vec<f32>> = actions
            .squeeze(0)
            .and_then(|a| a.to_vec2::<f32>())
            .map_err(PolicyError::from)?;
        Ok(rows
            .iter()
            .map(|r| self.norm.action.unnormalize(r))
            .collect())
    }
}

impl Policy for ActPolicy {
    fn spec(&self) -> &PolicySpec {
        &self.spec
    }

    fn predict_chunk(&mut self, input: &PolicyInput) -> Result<Vec<Vec<f32>>, PolicyError> {
        let cfg = self.model.cfg.clone();
        let mut imgs = Vec::new();
        for (i, cam) in cfg.cameras().iter().enumerate() {
            let frame = input
                .images
                .iter()
                .find(|(n, _)| camera_key(n) == cam.key)
                .map(|(_, f)| f)
                .ok_or_else(|| {
                    PolicyError::Input(format!(
                        "missing camera {} (got {:?})",
                        cam.key,
                        input
                            .images
                            .iter()
                            .map(|(n, _)| n.as_str())
                            .collect::<Vec<_>>()
                    ))
                })?;
            imgs.push(camera_input(
                frame,
                &cam.key,
                (cam.shape[1], cam.shape[2]),
                &self.norm.cameras[i],
            )?);
        }
        let state = cfg.state_feature().map(|_| input.state.as_slice());
        let env = match cfg.env_feature() {
            None => None,
            Some(f) => Some(env_state_of(input, f.shape[0])?),
        };
        self.run(state, env, imgs, input.phase)
    }
}

/// The input's environment state, checked against the `want` values the model expects.
fn env_state_of(input: &PolicyInput, want: usize) -> Result<&[f32], PolicyError> {
    match input.env_state.as_deref() {
        None => Err(PolicyError::Input(format!(
            "this model needs observation.environment_state ({want} values) and the bench publishes none; on the sim set `environment_state = true` in the session's [sim] section"
        ))),
        Some(v) if v.len() != want => Err(PolicyError::Input(format!(
            "observation.environment_state has {} values, the model expects {want} (the session's task publishes another layout than the model was trained on)",
            v.len()
        ))),
        Some(v) => Ok(v),
    }
}

/// The UI-facing facts of a config.
pub fn spec_of(cfg: &ActConfig, num_parameters: usize) -> PolicySpec {
    PolicySpec {
        arch: if cfg.pact { "pact" } else { "act" }.into(),
        dim: cfg.dim_model,
        chunk_size: cfg.chunk_size,
        n_action_steps: cfg.n_action_steps,
        temporal_ensemble_coeff: cfg.temporal_ensemble_coeff,
        state_dim: cfg.state_dim(),
        action_dim: cfg.action_dim(),
        env_state_dim: cfg.env_feature().map_or(0, |f| f.shape[0]),
        cameras: cfg
            .cameras()
            .iter()
            .map(|c| {
                let name = c
                    .key
                    .strip_prefix("observation.images.")
                    .unwrap_or(&c.key)
                    .to_string();
                (name, [c.shape[0], c.shape[1], c.shape[2]])
            })
            .collect(),
        fps: cfg.fps,
        num_parameters,
        max_episode_length: cfg.max_episode_length,
    }
}

/// Read a `pact policy infer` input file: `observation.state` [S], `observation.images.<cam>`
/// [3,H,W] f32 in [0,1], optional `observation.environment_state`, and `phase` (PACT).
pub fn predict_from_safetensors(
    policy: &mut ActPolicy,
    path: &Path,
) -> Result<Vec<Vec<f32>>, PolicyError> {
    let bad = |m: String| PolicyError::Input(format!("{}: {m}", path.display()));
    let t = candle_core::safetensors::load(path, &Device::Cpu).map_err(|e| bad(e.to_string()))?;
    let vec_of = |k: &str| -> Result<Option<Vec<f32>>, PolicyError> {
        match t.get(k) {
            None => Ok(None),
            Some(v) => v
                .to_dtype(candle_core::DType::F32)
                .and_then(|v| v.flatten_all())
                .and_then(|v| v.to_vec1::<f32>())
                .map(Some)
                .map_err(|e| bad(format!("{k}: {e}"))),
        }
    };
    let state = vec_of("observation.state")?;
    let env_key = policy.config().env_feature().map(|f| f.key.clone());
    let env = match &env_key {
        Some(k) => vec_of(k)?,
        None => None,
    };
    let phase = vec_of("phase")?.and_then(|v| v.first().copied());
    if policy.config().pact && phase.is_none() {
        return Err(bad(
            "a PACT model needs a `phase` scalar in the input file".into()
        ));
    }
    let mut images = Vec::new();
    for cam in policy.config().cameras() {
        let v = t
            .get(&cam.key)
            .ok_or_else(|| bad(format!("missing camera tensor {}", cam.key)))?;
        let dims = v.dims().to_vec();
        let dims = if dims.len() == 4 && dims[0] == 1 {
            dims[1..].to_vec()
        } else {
            dims
        };
        if dims.len() != 3 {
            return Err(bad(format!(
                "{} must be [3,H,W], got {:?}",
                cam.key,
                v.dims()
            )));
        }
        let data = vec_of(&cam.key)?.unwrap_or_default();
        images.push(RawImage {
            key: cam.key.clone(),
            shape: [dims[0], dims[1], dims[2]],
            data,
        });
    }
    policy.predict_raw(
        state.as_deref(),
        env.as_deref(),
        &images,
        phase.unwrap_or(0.0),
    )
}

/// A deterministic synthetic input with the shapes a policy expects (benchmarks, smoke tests);
/// the environment state, when the model has one, is zeros.
pub fn synthetic_input(spec: &PolicySpec, seed: u64) -> PolicyInput {
    let mut x = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut next = move || {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (x >> 33) as u32
    };
    let images = spec
        .cameras
        .iter()
        .map(|(name, [_, h, w])| {
            let rgb: Vec<u8> = (0..h * w * 3).map(|_| (next() & 0xff) as u8).collect();
            (
                name.clone(),
                Frame {
                    width: *w as u32,
                    height: *h as u32,
                    rgb: std::sync::Arc::new(rgb),
                    captured_at: 0.0,
                    seq: 0,
                },
            )
        })
        .collect();
    PolicyInput {
        state: (0..spec.state_dim)
            .map(|_| (next() % 1000) as f32 / 10.0 - 50.0)
            .collect(),
        images,
        phase: 0.3,
        env_state: (spec.env_state_dim > 0).then(|| vec![0.0; spec.env_state_dim]),
    }
}

/// One control step with temporal ensembling on (the model runs every step): returns the action.
pub fn select_action_step(
    policy: &mut dyn Policy,
    selector: &mut super::ensemble::ActionSelector,
    input: &PolicyInput,
) -> Result<Vec<f32>, PolicyError> {
    if !selector.needs_inference() {
        if let Some(a) = selector.next_without_inference() {
            return Ok(a);
        }
    }
    let chunk = policy.predict_chunk(input)?;
    Ok(selector.push_chunk(&chunk))
}
