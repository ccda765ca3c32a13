//! The trainer core: builds an ACT / PACT model for in-memory episodes, initialises it from a
//! seed, and runs masked-L1 + KL training steps with AdamW and gradient clipping. Everything
//! random (init, batches, dropout, VAE noise) comes from per-step seeded RNGs, so a run is
//! deterministic for a seed and resumes exactly.
//!
//! With several threads a step's batch is split into micro-batches, one per thread, each on a
//! one-thread pool of its own (at most eight; beyond that the pools share the threads out).
//! Their losses take the whole batch's denominators, so their gradients add up to the
//! batch's, and their dropout masks and VAE noise are the batch's ([`Ctx::training_part`]).
//! Only the order of the gradient's additions depends on the thread count. Every kernel then
//! runs on its micro-batch's thread, with no handing out of work per op.

use std::collections::HashMap;
use std::path::Path;

use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor, Var};
use candle_nn::{VarBuilder, VarMap};
use rand::Rng;
use rand_pcg::Pcg64Mcg;

use super::data::{
    compute_stats, draw, samples_of, split_episodes, Batch, Batcher, SampleRef, Split,
};
use super::init::init_vars;
use super::loss::{kl_divergence_part, masked_l1, masked_l1_part, valid_count};
use super::micro::{micro_batches, micro_pools, sum_gradients, SummedGradients};
use super::optim::AdamW;
use crate::dataset::EpisodeData;
use crate::policy::act::config::{
    ActConfig, Activation, BackboneKind, Feature, FeatureType, NormMode,
};
use crate::policy::act::layers::{Ctx, Part};
use crate::policy::act::model::{ActModel, ModelInput, VaeTargets};
use crate::policy::act::normalize::{Normalizer, Stats};
use crate::policy::checkpoint::{
    count_parameters, is_trainable, now_rfc3339, read_checkpoint, write_checkpoint, PactMeta,
};
use crate::policy::{PolicyDevice, PolicyError};

/// Training options (the `pact train` flags).
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    pub pact: bool,
    pub dim: usize,
    pub steps: usize,
    pub batch: usize,
    pub chunk: usize,
    pub lr: f64,
    pub seed: u64,
    pub small_backbone: bool,
    /// Small-backbone channel widths.
    pub small_channels: Vec<usize>,
    pub val_frac: f32,
    pub kl_weight: f32,
    pub dropout: f32,
    pub n_encoder_layers: usize,
    pub n_decoder_layers: usize,
    pub n_vae_encoder_layers: usize,
    /// dim_feedforward = ffn_mult · dim (unless `dim_feedforward` is set).
    pub ffn_mult: usize,
    /// Explicit feed-forward width (LeRobot's default config uses 3200 at dim 512).
    pub dim_feedforward: Option<usize>,
    pub grad_clip: f64,
    pub weight_decay: f64,
    /// Validation samples per evaluation (evenly spaced over the validation frames).
    pub val_samples: usize,
    /// Dataset name recorded in `pact_meta.json`.
    pub dataset: String,
    /// PACT's phase denominator in frames (the session's `episode_time_s · fps`); None or
    /// shorter than the longest episode: the longest episode's length.
    pub max_episode_length: Option<usize>,
    /// Where the model trains (`--device`).
    pub device: PolicyDevice,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            pact: false,
            dim: 128,
            steps: 2000,
            batch: 8,
            chunk: 50,
            lr: 1e-4,
            seed: 1000,
            small_backbone: true,
            small_channels: vec![16, 32, 64, 128],
            val_frac: 0.1,
            kl_weight: 10.0,
            dropout: 0.1,
            n_encoder_layers: 4,
            n_decoder_layers: 1,
            n_vae_encoder_layers: 4,
            ffn_mult: 4,
            dim_feedforward: None,
            grad_clip: 10.0,
            weight_decay: 1e-4,
            val_samples: 64,
            dataset: String::new(),
            max_episode_length: None,
            device: PolicyDevice::Cpu,
        }
    }
}

/// Heads for a width: 8 when it divides, else the largest power of two that does.
pub fn heads_for(dim: usize) -> usize {
    [8usize, 4, 2, 1]
        .into_iter()
        .find(|h| dim.is_multiple_of(*h) && dim / h >= 4)
        .unwrap_or(1)
}

/// What one step reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    pub step: usize,
    pub loss: f32,
    pub l1: f32,
    pub kl: f32,
    pub grad_norm: f64,
}

pub struct Trainer<'a> {
    pub cfg: ActConfig,
    pub opts: TrainOptions,
    pub varmap: VarMap,
    pub model: ActModel,
    pub optim: AdamW,
    pub split: Split,
    pub stats: Stats,
    batcher: Batcher<'a>,
    train_samples: Vec<SampleRef>,
    val_samples: Vec<SampleRef>,
    device: Device,
    pub last_val: Option<f32>,
    pub last_train: Option<f32>,
    pub task: String,
    /// One pool per micro-batch of a step (none: the batch runs in one piece).
    micro_pools: Vec<rayon::ThreadPool>,
}

/// Build the config for episodes and options.
pub fn config_for(episodes: &[EpisodeData], opts: &TrainOptions) -> Result<ActConfig, PolicyError> {
    let first = episodes
        .iter()
        .find(|e| !e.is_empty())
        .ok_or_else(|| PolicyError::Input("no non-empty episodes to train on".into()))?;
    let sd = first.states[0].len();
    let ad = first.actions[0].len();
    let mut inputs = vec![Feature {
        key: "observation.state".into(),
        kind: FeatureType::State,
        shape: vec![sd],
    }];
    for (name, frames) in &first.images {
        let f = frames
            .first()
            .ok_or_else(|| PolicyError::Input(format!("camera {name} has no frames")))?;
        inputs.push(Feature {
            key: format!("observation.images.{name}"),
            kind: FeatureType::Visual,
            shape: vec![3, f.height as usize, f.width as usize],
        });
    }
    for e in episodes {
        if e.states.len() != e.actions.len() {
            return Err(PolicyError::Input(format!(
                "episode {}: {} states but {} actions",
                e.episode_index,
                e.states.len(),
                e.actions.len()
            )));
        }
        if e.states.iter().any(|s| s.len() != sd) || e.actions.iter().any(|a| a.len() != ad) {
            return Err(PolicyError::Input(format!(
                "episode {}: state/action widths differ from episode {}",
                e.episode_index, first.episode_index
            )));
        }
        for (name, frames) in &e.images {
            if frames.len() != e.len() {
                return Err(PolicyError::Input(format!(
                    "episode {}: camera {name} has {} frames for {} steps",
                    e.episode_index,
                    frames.len(),
                    e.len()
                )));
            }
        }
    }
    let max_len = episodes.iter().map(|e| e.len()).max().unwrap_or(0);
    let cfg = ActConfig {
        pact: opts.pact,
        input_features: inputs,
        action: Feature {
            key: "action".into(),
            kind: FeatureType::Action,
            shape: vec![ad],
        },
        chunk_size: opts.chunk,
        n_action_steps: opts.chunk,
        normalization: vec![
            (FeatureType::Visual, NormMode::MeanStd),
            (FeatureType::State, NormMode::MeanStd),
            (FeatureType::Action, NormMode::MeanStd),
        ],
        backbone: if opts.small_backbone {
            BackboneKind::Small {
                channels: opts.small_channels.clone(),
            }
        } else {
            BackboneKind::Resnet18
        },
        pre_norm: false,
        dim_model: opts.dim,
        n_heads: heads_for(opts.dim),
        dim_feedforward: opts
            .dim_feedforward
            .unwrap_or(opts.ffn_mult.max(1) * opts.dim),
        activation: Activation::Relu,
        n_encoder_layers: opts.n_encoder_layers,
        n_decoder_layers: opts.n_decoder_layers,
        use_vae: true,
        latent_dim: 32,
        n_vae_encoder_layers: opts.n_vae_encoder_layers,
        temporal_ensemble_coeff: None,
        dropout: opts.dropout,
        kl_weight: opts.kl_weight,
        optimizer_lr: opts.lr,
        optimizer_weight_decay: opts.weight_decay,
        optimizer_lr_backbone: opts.lr,
        phase_fourier_features: 8,
        max_episode_length: Some(opts.max_episode_length.unwrap_or(0).max(max_len)),
        fps: Some(first.fps),
    };
    cfg.validate().map_err(PolicyError::Input)?;
    Ok(cfg)
}

/// Copy matching `model.backbone.*` tensors from a user safetensors file into the var map
/// (names may be given with or without the `model.backbone.` prefix). Returns how many.
pub fn init_backbone_from(varmap: &VarMap, path: &Path) -> Result<usize, PolicyError> {
    let bad = |m: String| PolicyError::Checkpoint(format!("{}: {m}", path.display()));
    let t = candle_core::safetensors::load(path, &Device::Cpu).map_err(|e| bad(e.to_string()))?;
    let data = varmap
        .data()
        .lock()
        .map_err(|_| bad("poisoned var map".into()))?;
    let mut n = 0;
    for (k, v) in &t {
        let key = if k.starts_with("model.backbone.") {
            k.clone()
        } else {
            format!("model.backbone.{k}")
        };
        if let Some(var) = data.get(&key) {
            if var.as_tensor().dims() != v.dims() {
                return Err(bad(format!(
                    "{k} has shape {:?}, the backbone expects {:?}",
                    v.dims(),
                    var.as_tensor().dims()
                )));
            }
            let v = v
                .to_dtype(DType::F32)
                .and_then(|v| v.to_device(var.device()));
            var.set(&v.map_err(|e| bad(e.to_string()))?)
                .map_err(|e| bad(e.to_string()))?;
            n += 1;
        }
    }
    if n == 0 {
        return Err(bad("no tensor matches a model.backbone.* parameter".into()));
    }
    Ok(n)
}

fn step_rng(seed: u64, step: usize, stream: u64) -> Pcg64Mcg {
    Pcg64Mcg::new(((seed as u128) << 64) ^ ((step as u128) << 8) ^ stream as u128 | 1)
}

impl<'a> Trainer<'a> {
    pub fn new(
        episodes: &'a [EpisodeData],
        opts: TrainOptions,
    ) -> Result<Trainer<'a>, PolicyError> {
        let cfg = config_for(episodes, &opts)?;
        let (device, kernels) = opts.device.open()?;
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &device);
        let model = ActModel::with_kernels(vb, &cfg, true, kernels).map_err(PolicyError::from)?;
        init_vars(&varmap, opts.seed)?;
        let split = split_episodes(episodes.len(), opts.val_frac, opts.seed);
        let cameras: Vec<String> = cfg
            .cameras()
            .iter()
            .map(|c| c.key.trim_start_matches("observation.images.").to_string())
            .collect();
        let train_eps: Vec<EpisodeData> =
            split.train.iter().map(|&i| episodes[i].clone()).collect();
        let stats = compute_stats(&train_eps, &cameras);
        let norm = Normalizer::from_stats(&cfg, &stats, "training statistics")?;
        let train_samples = samples_of(episodes, &split.train);
        let all_val = samples_of(episodes, &split.val);
        let val_samples = if all_val.len() <= opts.val_samples {
            all_val
        } else {
            let k = opts.val_samples.max(1);
            (0..k).map(|i| all_val[i * all_val.len() / k]).collect()
        };
        let optim = AdamW::new(
            trainable_vars(&varmap)?,
            opts.lr,
            opts.weight_decay,
            opts.grad_clip,
        )
        .with_kernels(kernels);
        let task = episodes.first().map(|e| e.task.clone()).unwrap_or_default();
        let micro_pools = micro_pools(rayon::current_num_threads(), opts.batch)?;
        Ok(Trainer {
            batcher: Batcher {
                episodes,
                cameras,
                norm,
                chunk: cfg.chunk_size,
                max_len: cfg.max_episode_length.unwrap_or(0),
            },
            cfg,
            opts,
            varmap,
            model,
            optim,
            split,
            stats,
            train_samples,
            val_samples,
            device,
            last_val: None,
            last_train: None,
            task,
            micro_pools,
        })
    }

    /// Split each step's batch into `n` micro-batches (at most one per sample, and at most
    /// eight), each run on a pool of its own; 1 runs the batch in one piece on the global
    /// pool. A new trainer uses one per thread of the global pool. For tests and benchmarks:
    /// the result is the same step, up to the order of the gradient's additions.
    pub fn set_micro_batches(&mut self, n: usize) -> Result<(), PolicyError> {
        self.micro_pools = micro_pools(n, self.opts.batch)?;
        Ok(())
    }

    pub fn step_count(&self) -> usize {
        self.optim.step
    }

    /// One optimisation step.
    pub fn step(&mut self) -> Result<StepReport, PolicyError> {
        let (loss, l1, kl, grads) = self.loss_and_grads()?;
        let grad_norm = self
            .optim
            .step_with_squares(&grads.grads, &grads.squares)
            .map_err(PolicyError::from)?;
        let report = StepReport {
            step: self.optim.step,
            loss,
            l1,
            kl,
            grad_norm,
        };
        if !report.loss.is_finite() {
            return Err(PolicyError::Tensor(format!(
                "loss became {} at step {}",
                report.loss, report.step
            )));
        }
        self.last_train = Some(report.loss);
        Ok(report)
    }

    /// L2 norm of the gradient of every trainable variable for the next batch (no update).
    pub fn gradient_norms(&mut self) -> Result<Vec<(String, f32)>, PolicyError> {
        let (_, _, _, SummedGradients { grads, .. }) = self.loss_and_grads()?;
        let mut out = Vec::new();
        for (name, var) in &self.optim.vars {
            let n = match grads.get(var.as_tensor()) {
                Some(g) => g
                    .sqr()
                    .and_then(|g| g.sum_all())
                    .and_then(|g| g.to_scalar::<f32>())
                    .map_err(PolicyError::from)?
                    .sqrt(),
                None => 0.0,
            };
            out.push((name.clone(), n));
        }
        Ok(out)
    }

    /// Loss (total, L1, KL) and gradients for the batch of the current step.
    fn loss_and_grads(&mut self) -> Result<(f32, f32, f32, SummedGradients), PolicyError> {
        let s = self.optim.step;
        let mut rng = step_rng(self.opts.seed, s, 1);
        let refs = draw(&self.train_samples, self.opts.batch, &mut rng);
        let seed = rng.random::<u64>();
        let parts = micro_batches(refs.len(), self.micro_pools.len());
        let batches = parts
            .iter()
            .map(|p| {
                self.batcher
                    .batch(&refs[p.first..p.first + p.count], &self.device)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let mut valid = 0f32;
        for b in &batches {
            // Counts below 2²⁴: exact in f32, whatever the split.
            valid += valid_count(&b.valid).map_err(PolicyError::from)?;
        }
        let step = PartStep {
            model: &self.model,
            kl_weight: self.cfg.kl_weight,
            dropout: self.opts.dropout,
            seed,
            valid,
        };
        let outs = if parts.len() == 1 {
            vec![step.run(&batches[0], parts[0])]
        } else {
            std::thread::scope(|scope| {
                let step = &step;
                let running: Vec<_> = parts
                    .iter()
                    .zip(&batches)
                    .zip(&self.micro_pools)
                    .map(|((&part, batch), pool)| {
                        scope.spawn(move || pool.install(|| step.run(batch, part)))
                    })
                    .collect();
                running
                    .into_iter()
                    .map(|r| {
                        r.join().unwrap_or_else(|_| {
                            Err(PolicyError::Tensor(
                                "a training micro-batch panicked".into(),
                            ))
                        })
                    })
                    .collect()
            })
        };
        let outs = outs.into_iter().collect::<Result<Vec<_>, _>>()?;
        let (mut loss, mut l1, mut kl) = (0f32, 0f32, 0f32);
        for o in &outs {
            loss += o.loss;
            l1 += o.l1;
            kl += o.kl;
        }
        let stores = outs.into_iter().map(|o| o.grads).collect();
        let grads = sum_gradients(stores, &self.optim.vars)?;
        Ok((loss, l1, kl, grads))
    }

    /// Validation loss: masked L1 of the deployed prediction (latent 0, no dropout) on the
    /// validation episodes (training episodes when there are none).
    pub fn validate(&mut self) -> Result<f32, PolicyError> {
        let samples = if self.val_samples.is_empty() {
            let k = self.opts.val_samples.max(1).min(self.train_samples.len());
            (0..k)
                .map(|i| self.train_samples[i * self.train_samples.len() / k])
                .collect()
        } else {
            self.val_samples.clone()
        };
        let mut total = 0f64;
        let mut n = 0usize;
        for chunk in samples.chunks(self.opts.batch.max(1)) {
            let batch = self.batcher.batch(chunk, &self.device)?;
            let (pred, _) = self
                .model
                .forward(&model_input(&batch), None, &mut Ctx::inference())
                .map_err(PolicyError::from)?;
            let l1 = masked_l1(&pred.detach(), &batch.actions, &batch.valid)
                .map_err(PolicyError::from)?;
            total += l1.to_scalar::<f32>().map_err(PolicyError::from)? as f64 * chunk.len() as f64;
            n += chunk.len();
        }
        let v = (total / n.max(1) as f64) as f32;
        self.last_val = Some(v);
        Ok(v)
    }

    /// Unnormalised action chunks of the training graph in evaluation mode (no dropout,
    /// latent 0) for the given samples: the prediction [`Trainer::validate`] scores, and what
    /// the deployed checkpoint must reproduce.
    pub fn predict_eval(&self, samples: &[SampleRef]) -> Result<Vec<Vec<Vec<f32>>>, PolicyError> {
        let batch = self.batcher.batch(samples, &self.device)?;
        let (pred, _) = self
            .model
            .forward(&model_input(&batch), None, &mut Ctx::inference())
            .map_err(PolicyError::from)?;
        let chunks: Vec<Vec<Vec<f32>>> = pred.to_vec3::<f32>().map_err(PolicyError::from)?;
        Ok(chunks
            .iter()
            .map(|c| {
                c.iter()
                    .map(|r| self.batcher.norm.action.unnormalize(r))
                    .collect()
            })
            .collect())
    }

    /// All tensors of the model, as LeRobot's state dict.
    pub fn state_dict(&self) -> Result<HashMap<String, Tensor>, PolicyError> {
        let data = self
            .varmap
            .data()
            .lock()
            .map_err(|_| PolicyError::Tensor("poisoned var map".into()))?;
        Ok(data
            .iter()
            .map(|(k, v)| (k.clone(), v.as_tensor().detach()))
            .collect())
    }

    /// Write the model as a checkpoint directory plus `training_state.safetensors` (optimizer
    /// moments and step) for resuming.
    pub fn save(&self, dir: &Path) -> Result<(), PolicyError> {
        let tensors = self.state_dict()?;
        let meta = PactMeta {
            arch: if self.cfg.pact { "pact" } else { "act" }.into(),
            dim: self.cfg.dim_model,
            num_parameters: count_parameters(&tensors),
            backbone: if self.opts.small_backbone {
                "small"
            } else {
                "resnet18"
            }
            .into(),
            dataset: self.opts.dataset.clone(),
            task: self.task.clone(),
            steps: self.optim.step,
            val_loss: self.last_val,
            train_loss: self.last_train,
            seed: Some(self.opts.seed),
            created: now_rfc3339(),
            trial_scores: Vec::new(),
        };
        write_checkpoint(dir, &self.cfg, &tensors, &self.stats, &meta)?;
        let mut st: HashMap<String, Tensor> = HashMap::new();
        for (k, v) in &self.optim.m {
            st.insert(format!("m.{k}"), v.clone());
        }
        for (k, v) in &self.optim.v {
            st.insert(format!("v.{k}"), v.clone());
        }
        st.insert(
            "step".into(),
            Tensor::new(&[self.optim.step as u32], &Device::Cpu).map_err(PolicyError::from)?,
        );
        let p = dir.join(TRAINING_STATE);
        candle_core::safetensors::save(&st, &p)
            .map_err(|e| PolicyError::Checkpoint(format!("{}: {e}", p.display())))
    }

    /// Continue from a directory written by [`Trainer::save`] (same episodes and options).
    pub fn resume(&mut self, dir: &Path) -> Result<(), PolicyError> {
        let ck = read_checkpoint(dir)?;
        if ck.cfg.to_json() != self.cfg.to_json() {
            return Err(PolicyError::Checkpoint(format!(
                "{}: the checkpoint's config differs from this run's options; resume with the same flags",
                dir.display()
            )));
        }
        {
            let data = self
                .varmap
                .data()
                .lock()
                .map_err(|_| PolicyError::Tensor("poisoned var map".into()))?;
            for (k, var) in data.iter() {
                let t = ck.tensors.get(k).ok_or_else(|| {
                    PolicyError::Checkpoint(format!("{}: missing tensor {k}", dir.display()))
                })?;
                var.set(&t.to_device(var.device())?)
                    .map_err(PolicyError::from)?;
            }
        }
        let p = dir.join(TRAINING_STATE);
        let st = candle_core::safetensors::load(&p, &self.device)
            .map_err(|e| PolicyError::Checkpoint(format!("{}: {e}", p.display())))?;
        self.optim.m.clear();
        self.optim.v.clear();
        for (k, v) in st {
            if let Some(n) = k.strip_prefix("m.") {
                self.optim.m.insert(n.to_string(), v);
            } else if let Some(n) = k.strip_prefix("v.") {
                self.optim.v.insert(n.to_string(), v);
            } else if k == "step" {
                let s = v.to_vec1::<u32>().map_err(PolicyError::from)?;
                self.optim.step = s.first().copied().unwrap_or(0) as usize;
            }
        }
        self.last_val = ck.meta.as_ref().and_then(|m| m.val_loss);
        Ok(())
    }
}

/// File next to a checkpoint that holds the optimizer state.
pub const TRAINING_STATE: &str = "training_state.safetensors";

fn model_input(b: &Batch) -> ModelInput {
    ModelInput {
        state: Some(b.state.clone()),
        env: None,
        images: b.images.clone(),
        phase: b.phase.clone(),
    }
}

/// What one micro-batch's forward and backward pass needs, shared by the micro-batches.
struct PartStep<'m> {
    model: &'m ActModel,
    kl_weight: f32,
    dropout: f32,
    /// The step's dropout and noise seed (the whole batch's).
    seed: u64,
    /// Valid action values in the whole batch (the L1 term's denominator).
    valid: f32,
}

/// A micro-batch's share of the loss, and the gradients of that share.
struct PartOut {
    loss: f32,
    l1: f32,
    kl: f32,
    grads: GradStore,
}

impl PartStep<'_> {
    fn run(&self, batch: &Batch, part: Part) -> Result<PartOut, PolicyError> {
        let mut ctx = if part.count == part.batch {
            Ctx::training(self.dropout, self.seed)
        } else {
            Ctx::training_part(self.dropout, self.seed, part)
        };
        let (pred, ml) = self
            .model
            .forward(
                &model_input(batch),
                Some(VaeTargets {
                    actions: &batch.actions,
                    pad: &batch.pad,
                    // The masked L1 never reads the padded predictions.
                    skip_padded: true,
                }),
                &mut ctx,
            )
            .map_err(PolicyError::from)?;
        let l1 = masked_l1_part(&pred, &batch.actions, &batch.valid, self.valid)
            .map_err(PolicyError::from)?;
        let (loss, kl) = match ml {
            Some((mu, logvar)) => {
                let kl = kl_divergence_part(&mu, &logvar, part.batch).map_err(PolicyError::from)?;
                (
                    (&l1 + (&kl * self.kl_weight as f64).map_err(PolicyError::from)?)
                        .map_err(PolicyError::from)?,
                    Some(kl),
                )
            }
            None => (l1.clone(), None),
        };
        let grads = self
            .model
            .kernels()
            .backward(&loss)
            .map_err(PolicyError::from)?;
        let scalar = |t: &Tensor| t.to_scalar::<f32>().map_err(PolicyError::from);
        let kl = kl.as_ref().map(scalar).transpose()?.unwrap_or(0.0);
        Ok(PartOut {
            loss: scalar(&loss)?,
            l1: scalar(&l1)?,
            kl,
            grads,
        })
    }
}

fn trainable_vars(varmap: &VarMap) -> Result<Vec<(String, Var)>, PolicyError> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| PolicyError::Tensor("poisoned var map".into()))?;
    let mut v: Vec<(String, Var)> = data
        .iter()
        .filter(|(k, _)| is_trainable(k))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(v)
}
