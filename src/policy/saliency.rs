//! Gradient saliency of a loaded ACT / PACT checkpoint: how much a scalar of the predicted,
//! unnormalised action chunk changes with each camera pixel and with the PACT phase.
//!
//! * The scalar `S` is either the L2 norm of the whole chunk (`‖chunk‖₂` over all steps and
//!   joints, in dataset units) or the sum of one joint over the chunk ([`Target`]).
//! * Image saliency is taken with respect to the *raw* pixel value in [0, 1], through the
//!   camera's normalisation (done here with tensor ops, so its scale is part of the gradient).
//!   The per-pixel map is `max over R,G,B of |∂S/∂x|` (Simonyan et al., 2014); the signed
//!   CHW gradient is kept too.
//! * Phase saliency is `∂S/∂φ` with φ = frame / max_episode_length. The phase enters through
//!   tensor-op Fourier features ([`crate::policy::phase::fourier_features_tensor`]); ACT has
//!   no phase input, so its phase saliency is exactly 0.
//!
//! Inference semantics: no dropout, latent 0, frozen backbone norms. The model is a second,
//! differentiable build of the checkpoint ([`build_differentiable_model`]): unfolded norms and
//! the composed layer norm / softmax (candle's fused kernels have no backward). Its output
//! equals the inference model's to float rounding.

use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor, Var};

use super::act::config::ActConfig;
use super::act::layers::Ctx;
use super::act::model::{ActModel, ModelInput};
use super::act::normalize::{Affine, Normalizer};
use super::checkpoint::{build_differentiable_model, count_parameters, read_checkpoint};
use super::phase::phase_of;
use super::runtime::{camera_input, camera_key, spec_of};
use super::{PolicyError, PolicyInput, PolicySpec};

/// The scalar of the predicted chunk that is differentiated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// L2 norm of the unnormalised chunk (all steps, all joints).
    ChunkNorm,
    /// Sum over the chunk of one joint (action index).
    Joint(usize),
}

impl Target {
    /// Short description for titles and `summary.json`.
    pub fn describe(&self, joint_names: &[String]) -> String {
        match self {
            Target::ChunkNorm => "L2 norm of the predicted chunk".into(),
            Target::Joint(j) => format!(
                "sum of {} over the chunk",
                joint_names
                    .get(*j)
                    .cloned()
                    .unwrap_or_else(|| format!("joint {j}"))
            ),
        }
    }
}

/// One camera's saliency.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraSaliency {
    /// Camera name without the `observation.images.` prefix.
    pub name: String,
    pub width: u32,
    pub height: u32,
    /// Per pixel, row-major: max over RGB of |∂S/∂x|.
    pub map: Vec<f32>,
    /// Signed ∂S/∂x, CHW (3·H·W).
    pub grad: Vec<f32>,
}

/// Saliency of one observation.
#[derive(Debug, Clone, PartialEq)]
pub struct Saliency {
    /// The differentiated scalar S.
    pub value: f32,
    /// The predicted chunk (unnormalised), `chunk_size` rows of `action_dim`.
    pub chunk: Vec<Vec<f32>>,
    /// Per camera, in the model's input order (empty when only the phase was asked for).
    pub cameras: Vec<CameraSaliency>,
    /// ∂S/∂φ (exactly 0 for ACT).
    pub phase: f32,
}

/// A checkpoint loaded for gradient analysis.
pub struct SaliencyModel {
    model: ActModel,
    norm: Normalizer,
    spec: PolicySpec,
    dir: PathBuf,
    device: Device,
}

/// Raw inputs of one observation: state, per camera CHW values in [0, 1], phase.
struct Raw {
    state: Option<Vec<f32>>,
    images: Vec<Vec<f32>>,
    phase: f32,
}

impl SaliencyModel {
    /// Load a checkpoint directory (the same layout `policy::load_policy` reads).
    pub fn load(dir: &Path) -> Result<SaliencyModel, PolicyError> {
        let ck = read_checkpoint(dir)?;
        let device = Device::Cpu;
        let model = build_differentiable_model(&ck, &device)?;
        let norm = Normalizer::from_stats(&ck.cfg, &ck.stats, &dir.display().to_string())?;
        let spec = spec_of(&ck.cfg, count_parameters(&ck.tensors));
        Ok(SaliencyModel {
            model,
            norm,
            spec,
            dir: dir.to_path_buf(),
            device,
        })
    }

    pub fn config(&self) -> &ActConfig {
        &self.model.cfg
    }

    pub fn spec(&self) -> &PolicySpec {
        &self.spec
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The phase the model was trained to see at `frame` (frame / max_episode_length).
    pub fn phase_of_frame(&self, frame: usize) -> f32 {
        phase_of(frame, self.model.cfg.max_episode_length.unwrap_or(0))
    }

    /// Check and convert a control-loop style input into raw [0, 1] tensors' data.
    fn raw(&self, input: &PolicyInput) -> Result<Raw, PolicyError> {
        let cfg = &self.model.cfg;
        let identity = Affine::identity(3);
        let mut images = Vec::new();
        for cam in cfg.cameras() {
            let frame = input
                .images
                .iter()
                .find(|(n, _)| camera_key(n) == cam.key)
                .map(|(_, f)| f)
                .ok_or_else(|| PolicyError::Input(format!("missing camera {}", cam.key)))?;
            images.push(camera_input(
                frame,
                &cam.key,
                (cam.shape[1], cam.shape[2]),
                &identity,
            )?);
        }
        let state = match cfg.state_feature() {
            Some(f) => {
                if input.state.len() != f.shape[0] {
                    return Err(PolicyError::Input(format!(
                        "observation.state has {} values, the model expects {}",
                        input.state.len(),
                        f.shape[0]
                    )));
                }
                if input.state.iter().any(|x| !x.is_finite()) {
                    return Err(PolicyError::Input(
                        "observation.state contains NaN or infinity".into(),
                    ));
                }
                Some(input.state.clone())
            }
            None => None,
        };
        if cfg.env_feature().is_some() {
            return Err(PolicyError::Input(
                "saliency of models with an environment-state input is not supported".into(),
            ));
        }
        Ok(Raw {
            state,
            images,
            phase: input.phase.clamp(0.0, 1.0),
        })
    }

    /// `(x − center) / norm_scale · mul + add` per channel, as tensor ops on (B, 3, H, W).
    fn normalize_image(&self, x: &Tensor, a: &Affine) -> candle_core::Result<Tensor> {
        let c = Tensor::from_vec(a.center.clone(), (1, 3, 1, 1), &self.device)?;
        let s = Tensor::from_vec(a.norm_scale.clone(), (1, 3, 1, 1), &self.device)?;
        x.broadcast_sub(&c)?
            .broadcast_div(&s)?
            .affine(a.mul as f64, a.add as f64)
    }

    /// Normalised model output (B, C, A) → the per-row scalar S (B,).
    fn scalar(&self, y: &Tensor, target: Target) -> candle_core::Result<(Tensor, Tensor)> {
        let a = &self.norm.action;
        let n = a.center.len();
        let scale = Tensor::from_vec(a.unnorm_scale.clone(), (1, 1, n), &self.device)?;
        let center = Tensor::from_vec(a.center.clone(), (1, 1, n), &self.device)?;
        let un = y
            .affine(1.0 / a.mul as f64, -(a.add as f64) / a.mul as f64)?
            .broadcast_mul(&scale)?
            .broadcast_add(&center)?;
        let s = match target {
            Target::ChunkNorm => un.sqr()?.sum((1, 2))?.sqrt()?,
            Target::Joint(j) => {
                if j >= n {
                    return Err(candle_core::Error::Msg(format!(
                        "joint index {j} is out of range (the model predicts {n} values)"
                    )));
                }
                un.narrow(2, j, 1)?.sum((1, 2))?
            }
        };
        Ok((un, s))
    }

    /// Forward a batch of raw inputs; `track_images` makes the pixels variables.
    #[allow(clippy::type_complexity)]
    fn forward(
        &self,
        raws: &[Raw],
        target: Target,
        track_images: bool,
    ) -> candle_core::Result<(Tensor, Tensor, Vec<Var>, Var)> {
        let cfg = &self.model.cfg;
        let b = raws.len();
        let state = match raws.first().and_then(|r| r.state.as_ref()) {
            Some(_) => {
                let aff = self
                    .norm
                    .state
                    .as_ref()
                    .ok_or_else(|| candle_core::Error::Msg("no state normaliser".into()))?;
                let v: Vec<f32> = raws
                    .iter()
                    .flat_map(|r| aff.normalize(r.state.as_deref().unwrap_or(&[])))
                    .collect();
                let d = v.len() / b.max(1);
                Some(Tensor::from_vec(v, (b, d), &self.device)?)
            }
            None => None,
        };
        let mut vars = Vec::new();
        let mut images = Vec::new();
        for (i, cam) in cfg.cameras().iter().enumerate() {
            let (h, w) = (cam.shape[1], cam.shape[2]);
            let data: Vec<f32> = raws.iter().flat_map(|r| r.images[i].clone()).collect();
            let x = if track_images {
                let v = Var::from_vec(data, (b, 3, h, w), &self.device)?;
                let t = v.as_tensor().clone();
                vars.push(v);
                t
            } else {
                Tensor::from_vec(data, (b, 3, h, w), &self.device)?
            };
            images.push(self.normalize_image(&x, &self.norm.cameras[i])?);
        }
        let phases: Vec<f32> = raws.iter().map(|r| r.phase).collect();
        let phase = Var::from_vec(phases.clone(), b, &self.device)?;
        let input = ModelInput {
            state,
            env: None,
            images,
            phase: phases,
        };
        // Training kernels (differentiable) with dropout 0 and no VAE targets: latent 0.
        let mut ctx = Ctx::training(0.0, 0);
        let (y, _) =
            self.model
                .forward_with_phase(&input, Some(phase.as_tensor()), None, &mut ctx)?;
        let (un, s) = self.scalar(&y, target)?;
        Ok((un, s, vars, phase))
    }

    /// S for an input, without gradients (finite-difference checks, summaries).
    pub fn value(&self, input: &PolicyInput, target: Target) -> Result<f32, PolicyError> {
        let raw = self.raw(input)?;
        let (_, s, _, _) = self
            .forward(&[raw], target, false)
            .map_err(PolicyError::from)?;
        s.sum_all()
            .and_then(|v| v.to_scalar::<f32>())
            .map_err(PolicyError::from)
    }

    /// S with raw image data given directly (CHW in [0, 1] per camera, model order): lets
    /// tests perturb one pixel value by a fraction of 1/255.
    pub fn value_raw(
        &self,
        state: &[f32],
        images: &[Vec<f32>],
        phase: f32,
        target: Target,
    ) -> Result<f32, PolicyError> {
        let raw = self.raw_from_parts(state, images, phase)?;
        let (_, s, _, _) = self
            .forward(&[raw], target, false)
            .map_err(PolicyError::from)?;
        s.sum_all()
            .and_then(|v| v.to_scalar::<f32>())
            .map_err(PolicyError::from)
    }

    /// [`gradients`](Self::gradients) with raw image data (see [`value_raw`](Self::value_raw)).
    pub fn gradients_raw(
        &self,
        state: &[f32],
        images: &[Vec<f32>],
        phase: f32,
        target: Target,
    ) -> Result<Saliency, PolicyError> {
        let raw = self.raw_from_parts(state, images, phase)?;
        self.gradients_of(raw, target)
    }

    fn raw_from_parts(
        &self,
        state: &[f32],
        images: &[Vec<f32>],
        phase: f32,
    ) -> Result<Raw, PolicyError> {
        let cfg = &self.model.cfg;
        if images.len() != cfg.cameras().len() {
            return Err(PolicyError::Input(format!(
                "the model needs {} camera images, got {}",
                cfg.cameras().len(),
                images.len()
            )));
        }
        for (cam, img) in cfg.cameras().iter().zip(images) {
            let n: usize = cam.shape.iter().product();
            if img.len() != n {
                return Err(PolicyError::Input(format!(
                    "{} needs {n} values (CHW), got {}",
                    cam.key,
                    img.len()
                )));
            }
        }
        Ok(Raw {
            state: cfg.state_feature().map(|_| state.to_vec()),
            images: images.to_vec(),
            phase,
        })
    }

    /// Image and phase saliency of one observation.
    pub fn gradients(&self, input: &PolicyInput, target: Target) -> Result<Saliency, PolicyError> {
        let raw = self.raw(input)?;
        self.gradients_of(raw, target)
    }

    fn gradients_of(&self, raw: Raw, target: Target) -> Result<Saliency, PolicyError> {
        let (un, s, vars, phase) = self
            .forward(&[raw], target, true)
            .map_err(PolicyError::from)?;
        let grads = s.backward().map_err(PolicyError::from)?;
        let value = s.sum_all().and_then(|v| v.to_scalar::<f32>());
        let chunk = un.squeeze(0).and_then(|c| c.to_vec2::<f32>());
        let mut cameras = Vec::new();
        for (cam, var) in self.model.cfg.cameras().iter().zip(&vars) {
            let (h, w) = (cam.shape[1], cam.shape[2]);
            let (grad, map) = match grads.get(var.as_tensor()) {
                Some(g) => {
                    let g = g.squeeze(0).map_err(PolicyError::from)?;
                    let map = g
                        .abs()
                        .and_then(|a| a.max(0))
                        .and_then(|m| m.flatten_all())
                        .and_then(|m| m.to_vec1::<f32>())
                        .map_err(PolicyError::from)?;
                    let grad = g
                        .flatten_all()
                        .and_then(|g| g.to_vec1::<f32>())
                        .map_err(PolicyError::from)?;
                    (grad, map)
                }
                // No path from this camera to the output: the gradient is zero.
                None => (vec![0.0; 3 * h * w], vec![0.0; h * w]),
            };
            let name = cam
                .key
                .strip_prefix("observation.images.")
                .unwrap_or(&cam.key)
                .to_string();
            cameras.push(CameraSaliency {
                name,
                width: w as u32,
                height: h as u32,
                map,
                grad,
            });
        }
        let phase_grad = phase_gradient(&grads, &phase, 1)?;
        Ok(Saliency {
            value: value.map_err(PolicyError::from)?,
            chunk: chunk.map_err(PolicyError::from)?,
            cameras,
            phase: phase_grad[0],
        })
    }

    /// ∂S/∂φ for many observations at once (batched forward; the rows do not interact at
    /// inference, so each row's gradient is its own). Exactly 0 for ACT.
    pub fn phase_saliency(
        &self,
        inputs: &[PolicyInput],
        target: Target,
    ) -> Result<Vec<f32>, PolicyError> {
        let mut out = Vec::with_capacity(inputs.len());
        for batch in inputs.chunks(8) {
            let raws = batch
                .iter()
                .map(|i| self.raw(i))
                .collect::<Result<Vec<_>, _>>()?;
            let (_, s, _, phase) = self
                .forward(&raws, target, false)
                .map_err(PolicyError::from)?;
            let total = s.sum_all().map_err(PolicyError::from)?;
            let grads = total.backward().map_err(PolicyError::from)?;
            out.extend(phase_gradient(&grads, &phase, batch.len())?);
        }
        Ok(out)
    }
}

/// The phase variable's gradient, zeros when it is not in the graph (ACT).
fn phase_gradient(
    grads: &candle_core::backprop::GradStore,
    phase: &Var,
    n: usize,
) -> Result<Vec<f32>, PolicyError> {
    match grads.get(phase.as_tensor()) {
        Some(g) => g.to_vec1::<f32>().map_err(PolicyError::from),
        None => Ok(vec![0.0; n]),
    }
}

/// Share of a saliency map's mass inside a mask (None when the map is all zero or the
/// sizes differ): Σ map[mask] / Σ map.
pub fn mass_share(map: &[f32], mask: &[bool]) -> Option<f64> {
    if map.len() != mask.len() {
        return None;
    }
    let total: f64 = map.iter().map(|v| v.abs() as f64).sum();
    if total <= 0.0 || !total.is_finite() {
        return None;
    }
    let inside: f64 = map
        .iter()
        .zip(mask)
        .filter(|(_, m)| **m)
        .map(|(v, _)| v.abs() as f64)
        .sum();
    Some(inside / total)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mass_share_counts_the_masked_mass() {
        let map = [1.0, 3.0, 0.0, 4.0];
        let mask = [false, true, true, false];
        assert_eq!(mass_share(&map, &mask), Some(3.0 / 8.0));
        assert_eq!(mass_share(&[0.0; 4], &mask), None);
        assert_eq!(mass_share(&map, &mask[..3]), None);
    }

    #[test]
    fn target_descriptions_name_the_joint() {
        let names = vec!["shoulder_pan.pos".to_string()];
        assert_eq!(
            Target::Joint(0).describe(&names),
            "sum of shoulder_pan.pos over the chunk"
        );
        assert_eq!(
            Target::Joint(3).describe(&names),
            "sum of joint 3 over the chunk"
        );
    }
}
