//! Checkpoint directories in LeRobot's layout: `config.json`, `model.safetensors`, the
//! pre/post-processor JSON and statistics files, plus this project's `pact_meta.json`
//! (what model selection needs). Reading checks every tensor name and shape against the
//! config and fails loudly on anything unexpected.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use candle_core::{DType, Device, Shape, Tensor};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder};
use serde::{Deserialize, Serialize};
use serde_json::json;

use super::act::config::{ActConfig, FeatureType};
use super::act::model::ActModel;
use super::act::normalize::{legacy_stats, Stats};
use super::kernels::Kernels;
use super::PolicyError;

pub const CONFIG: &str = "config.json";
pub const MODEL: &str = "model.safetensors";
pub const META: &str = "pact_meta.json";
pub const PRE_JSON: &str = "policy_preprocessor.json";
pub const POST_JSON: &str = "policy_postprocessor.json";
pub const PRE_STATS: &str = "policy_preprocessor_step_3_normalizer_processor.safetensors";
pub const POST_STATS: &str = "policy_postprocessor_step_0_unnormalizer_processor.safetensors";

/// What model selection needs, next to the weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PactMeta {
    pub arch: String,
    pub dim: usize,
    pub num_parameters: usize,
    #[serde(default)]
    pub backbone: String,
    #[serde(default)]
    pub dataset: String,
    #[serde(default)]
    pub task: String,
    #[serde(default)]
    pub steps: usize,
    #[serde(default)]
    pub val_loss: Option<f32>,
    #[serde(default)]
    pub train_loss: Option<f32>,
    #[serde(default)]
    pub seed: Option<u64>,
    /// UTC, RFC 3339.
    #[serde(default)]
    pub created: String,
    /// Appended by the evaluation tools (free-form records).
    #[serde(default)]
    pub trial_scores: Vec<serde_json::Value>,
}

fn err(path: &Path, msg: impl std::fmt::Display) -> PolicyError {
    PolicyError::Checkpoint(format!("{}: {msg}", path.display()))
}

/// A checkpoint read from disk.
#[derive(Debug)]
pub struct Checkpoint {
    pub dir: PathBuf,
    pub cfg: ActConfig,
    pub tensors: HashMap<String, Tensor>,
    pub stats: Stats,
    pub meta: Option<PactMeta>,
}

fn flat_f32(t: &Tensor) -> Result<Vec<f32>, candle_core::Error> {
    t.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()
}

fn read_stats_file(path: &Path) -> Result<Stats, PolicyError> {
    let t = candle_core::safetensors::load(path, &Device::Cpu).map_err(|e| err(path, e))?;
    let mut s = Stats::new();
    for (k, v) in t {
        s.insert(k, flat_f32(&v).map_err(|e| err(path, e))?);
    }
    Ok(s)
}

/// Statistics file named in a processor JSON for the given registry step.
fn processor_stats(
    dir: &Path,
    json_name: &str,
    registry: &str,
) -> Result<Option<Stats>, PolicyError> {
    let p = dir.join(json_name);
    if !p.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&p).map_err(|e| err(&p, e))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| err(&p, format!("invalid JSON: {e}")))?;
    let steps = v
        .get("steps")
        .and_then(|s| s.as_array())
        .ok_or_else(|| err(&p, "no \"steps\" array"))?;
    for step in steps {
        if step.get("registry_name").and_then(|r| r.as_str()) == Some(registry) {
            if let Some(f) = step.get("state_file").and_then(|f| f.as_str()) {
                return read_stats_file(&dir.join(f)).map(Some);
            }
        }
    }
    Ok(None)
}

/// Read config, weights, statistics and metadata of a checkpoint directory.
pub fn read_checkpoint(dir: &Path) -> Result<Checkpoint, PolicyError> {
    let cfg_path = dir.join(CONFIG);
    let text = std::fs::read_to_string(&cfg_path).map_err(|e| {
        err(
            &cfg_path,
            format!("cannot read ({e}); is this a checkpoint directory?"),
        )
    })?;
    let cfg = parse_config(&text, &cfg_path)?;
    let model_path = dir.join(MODEL);
    let tensors = candle_core::safetensors::load(&model_path, &Device::Cpu)
        .map_err(|e| err(&model_path, e))?;
    let tensors = to_model_dtype(tensors, &model_path)?;
    let mut stats = processor_stats(dir, PRE_JSON, "normalizer_processor")?.unwrap_or_default();
    if let Some(post) = processor_stats(dir, POST_JSON, "unnormalizer_processor")? {
        for (k, v) in post {
            if k.starts_with(&format!("{}.", cfg.action.key)) || !stats.contains_key(&k) {
                stats.insert(k, v);
            }
        }
    }
    if stats.is_empty() {
        let mut legacy = HashMap::new();
        for (k, t) in &tensors {
            if k.starts_with("normalize_") || k.starts_with("unnormalize_") {
                legacy.insert(k.clone(), flat_f32(t).map_err(|e| err(&model_path, e))?);
            }
        }
        stats = legacy_stats(&cfg, &legacy);
    }
    let meta_path = dir.join(META);
    let meta = if meta_path.exists() {
        let t = std::fs::read_to_string(&meta_path).map_err(|e| err(&meta_path, e))?;
        Some(serde_json::from_str(&t).map_err(|e| err(&meta_path, format!("invalid: {e}")))?)
    } else {
        None
    };
    Ok(Checkpoint {
        dir: dir.to_path_buf(),
        cfg,
        tensors,
        stats,
        meta,
    })
}

/// Parse a checkpoint's `config.json`. The policy `type` must be there: LeRobot's config
/// parser (draccus) refuses a config without it, so guessing one here would load a
/// checkpoint LeRobot itself cannot.
pub fn parse_config(text: &str, path: &Path) -> Result<ActConfig, PolicyError> {
    if let Ok(serde_json::Value::Object(m)) = serde_json::from_str::<serde_json::Value>(text) {
        if !m.contains_key("type") {
            return Err(err(
                path,
                "has no \"type\" field, so LeRobot would not load it either; add \"type\": \"act\" \
                 (or \"pact\" for a PACT checkpoint) at the top level",
            ));
        }
    }
    ActConfig::from_json(text, &path.display().to_string())
}

/// The model runs in f32. Floating-point weights of another precision (f64, f16, bf16) are
/// cast to it, as PyTorch's `load_state_dict` casts into the model's parameters when LeRobot
/// loads a checkpoint; integer tensors are not weights and are refused, naming the tensor.
fn to_model_dtype(
    tensors: HashMap<String, Tensor>,
    path: &Path,
) -> Result<HashMap<String, Tensor>, PolicyError> {
    let mut out = HashMap::with_capacity(tensors.len());
    for (name, t) in tensors {
        let t = match t.dtype() {
            DType::F32 => t,
            DType::F64 | DType::F16 | DType::BF16 => t
                .to_dtype(DType::F32)
                .map_err(|e| err(path, format!("{name}: {e}")))?,
            other => {
                return Err(err(
                    path,
                    format!(
                        "tensor {name} is {other:?}; model weights must be floating point \
                         (save them as float32)"
                    ),
                ))
            }
        };
        out.insert(name, t);
    }
    Ok(out)
}

/// Check an observation file for `pact policy infer` against the model's features, as
/// LeRobot's preprocessor would take it: a state or environment vector may be `[S]` or a
/// batch of one `[1, S]` (its `to_batch` step adds that dimension), in any numeric dtype (the
/// normaliser's arithmetic promotes integers to float32); a camera image is `[3, H, W]` or
/// `[1, 3, H, W]` and must be floating point in [0, 1] — integer pixels (uint8 0–255) would be
/// normalised as if 255 were white-times-255, so they are refused with the fix. Any other
/// shape is refused, naming the file, the tensor and the shapes accepted.
pub fn check_observation(path: &Path, cfg: &ActConfig) -> Result<(), PolicyError> {
    let bad = |m: String| PolicyError::Input(format!("{}: {m}", path.display()));
    let t = candle_core::safetensors::load(path, &Device::Cpu).map_err(|e| bad(e.to_string()))?;
    let vectors = [cfg.state_feature(), cfg.env_feature()];
    for f in vectors.into_iter().flatten() {
        let Some(v) = t.get(&f.key) else { continue };
        let n = f.shape.iter().product::<usize>();
        let dims = v.dims();
        let ok = matches!(dims, [s] if *s == n) || matches!(dims, [1, s] if *s == n);
        if !ok {
            return Err(bad(format!(
                "{} has shape {dims:?}; the model takes [{n}] or a batch of one [1, {n}]",
                f.key
            )));
        }
    }
    for cam in cfg.cameras() {
        let Some(v) = t.get(&cam.key) else { continue };
        let dims = v.dims();
        let chw = match dims {
            [1, c, h, w] | [c, h, w] => [*c, *h, *w],
            _ => {
                return Err(bad(format!(
                    "{} has shape {dims:?}; the model takes [3, H, W] or [1, 3, H, W]",
                    cam.key
                )))
            }
        };
        if chw[0] != 3 {
            return Err(bad(format!(
                "{} has {} channels; the model takes RGB [3, H, W]",
                cam.key, chw[0]
            )));
        }
        if !v.dtype().is_float() {
            return Err(bad(format!(
                "{} is {:?}; images must be float in [0, 1] (divide uint8 pixels by 255)",
                cam.key,
                v.dtype()
            )));
        }
    }
    Ok(())
}

/// A VarBuilder backend over loaded tensors that checks shapes and records what was used.
struct CheckedBackend {
    tensors: HashMap<String, Tensor>,
    used: Mutex<HashSet<String>>,
}

impl SimpleBackend for CheckedBackend {
    fn get(
        &self,
        s: Shape,
        name: &str,
        _h: Init,
        dtype: DType,
        dev: &Device,
    ) -> candle_core::Result<Tensor> {
        let t = self.tensors.get(name).ok_or_else(|| {
            candle_core::Error::Msg(format!("missing tensor {name} (expected shape {s:?})"))
        })?;
        if t.shape() != &s {
            return Err(candle_core::Error::Msg(format!(
                "tensor {name} has shape {:?}, the config implies {s:?}",
                t.dims()
            )));
        }
        if let Ok(mut u) = self.used.lock() {
            u.insert(name.to_string());
        }
        t.to_dtype(dtype)?.to_device(dev)
    }

    fn get_unchecked(&self, name: &str, dtype: DType, dev: &Device) -> candle_core::Result<Tensor> {
        let t = self
            .tensors
            .get(name)
            .ok_or_else(|| candle_core::Error::Msg(format!("missing tensor {name}")))?;
        t.to_dtype(dtype)?.to_device(dev)
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }
}

/// Build the inference model from a checkpoint, rejecting unexpected tensors.
pub fn build_inference_model(ck: &Checkpoint, dev: &Device) -> Result<ActModel, PolicyError> {
    let kernels = Kernels::select(dev, DType::F32);
    build_model(ck, &ck.cfg, dev, false, kernels)
}

/// [`build_inference_model`] computing through `kernels` (a
/// [`PolicyDevice`](super::PolicyDevice) opens both).
pub(crate) fn build_inference_model_on(
    ck: &Checkpoint,
    dev: &Device,
    kernels: Kernels,
) -> Result<ActModel, PolicyError> {
    build_model(ck, &ck.cfg, dev, false, kernels)
}

/// The same weights with every kernel differentiable (unfolded backbone norms, composed
/// layer norm / softmax when run with a training [`Ctx`](super::act::layers::Ctx)) and no
/// VAE encoder: for gradients with respect to the inputs (saliency). Run it with
/// `Ctx::training(0.0, _)` and no VAE targets: no dropout, latent 0, the inference output.
pub fn build_differentiable_model(ck: &Checkpoint, dev: &Device) -> Result<ActModel, PolicyError> {
    let mut cfg = ck.cfg.clone();
    cfg.use_vae = false;
    build_model(ck, &cfg, dev, true, Kernels::select(dev, DType::F32))
}

fn build_model(
    ck: &Checkpoint,
    cfg: &ActConfig,
    dev: &Device,
    training: bool,
    kernels: Kernels,
) -> Result<ActModel, PolicyError> {
    let model_path = ck.dir.join(MODEL);
    let backend = std::sync::Arc::new(CheckedBackend {
        tensors: ck.tensors.clone(),
        used: Mutex::new(HashSet::new()),
    });
    struct Shared(std::sync::Arc<CheckedBackend>);
    impl SimpleBackend for Shared {
        fn get(
            &self,
            s: Shape,
            n: &str,
            h: Init,
            d: DType,
            dev: &Device,
        ) -> candle_core::Result<Tensor> {
            self.0.get(s, n, h, d, dev)
        }
        fn get_unchecked(&self, n: &str, d: DType, dev: &Device) -> candle_core::Result<Tensor> {
            self.0.get_unchecked(n, d, dev)
        }
        fn contains_tensor(&self, n: &str) -> bool {
            self.0.contains_tensor(n)
        }
    }
    let vb = VarBuilder::from_backend(Box::new(Shared(backend.clone())), DType::F32, dev.clone());
    let model =
        ActModel::with_kernels(vb, cfg, training, kernels).map_err(|e| err(&model_path, e))?;
    let used = backend.used.lock().map(|u| u.clone()).unwrap_or_default();
    let mut unexpected: Vec<&String> = ck
        .tensors
        .keys()
        .filter(|k| {
            !used.contains(*k)
                && !k.starts_with("model.vae_encoder")
                && !k.starts_with("normalize_")
                && !k.starts_with("unnormalize_")
        })
        .collect();
    unexpected.sort();
    if !unexpected.is_empty() {
        return Err(err(
            &model_path,
            format!(
                "{} tensor(s) are not used by the architecture in config.json (config and weights disagree): {}",
                unexpected.len(),
                unexpected.iter().take(8).map(|s| s.as_str()).collect::<Vec<_>>().join(", ")
            ),
        ));
    }
    Ok(model)
}

fn stats_tensors(
    cfg: &ActConfig,
    stats: &Stats,
) -> Result<HashMap<String, Tensor>, candle_core::Error> {
    let visual: Vec<String> = cfg
        .input_features
        .iter()
        .filter(|f| f.kind == FeatureType::Visual)
        .map(|f| f.key.clone())
        .collect();
    let mut out = HashMap::new();
    for (k, v) in stats {
        let is_img = k
            .rsplit_once('.')
            .map(|(f, _)| visual.iter().any(|c| c == f))
            .unwrap_or(false);
        let t = if is_img && v.len() == 3 {
            Tensor::from_vec(v.clone(), (3, 1, 1), &Device::Cpu)?
        } else {
            Tensor::from_vec(v.clone(), v.len(), &Device::Cpu)?
        };
        out.insert(k.clone(), t);
    }
    Ok(out)
}

fn features_json(cfg: &ActConfig, with_inputs: bool) -> serde_json::Value {
    let mut m = serde_json::Map::new();
    if with_inputs {
        for f in &cfg.input_features {
            m.insert(
                f.key.clone(),
                json!({"type": f.kind.as_str(), "shape": f.shape}),
            );
        }
    }
    m.insert(
        cfg.action.key.clone(),
        json!({"type": "ACTION", "shape": cfg.action.shape}),
    );
    serde_json::Value::Object(m)
}

/// Write a checkpoint directory (created if needed) that LeRobot ≥ 0.4 can load.
pub fn write_checkpoint(
    dir: &Path,
    cfg: &ActConfig,
    tensors: &HashMap<String, Tensor>,
    stats: &Stats,
    meta: &PactMeta,
) -> Result<(), PolicyError> {
    std::fs::create_dir_all(dir).map_err(|e| err(dir, format!("cannot create: {e}")))?;
    let write = |name: &str, text: String| -> Result<(), PolicyError> {
        let p = dir.join(name);
        std::fs::write(&p, text).map_err(|e| err(&p, e))
    };
    let pretty = |v: &serde_json::Value| serde_json::to_string_pretty(v).unwrap_or_default();
    write(CONFIG, pretty(&cfg.to_json()))?;
    let model_path = dir.join(MODEL);
    candle_core::safetensors::save(tensors, &model_path).map_err(|e| err(&model_path, e))?;
    let mut norm_map = serde_json::Map::new();
    for (t, m) in &cfg.normalization {
        norm_map.insert(t.as_str().into(), json!(m.as_str()));
    }
    let pre = json!({"name": "policy_preprocessor", "steps": [
        {"registry_name": "rename_observations_processor", "config": {"rename_map": {}}},
        {"registry_name": "to_batch_processor", "config": {}},
        {"registry_name": "device_processor", "config": {"device": "cpu", "float_dtype": null}},
        {"registry_name": "normalizer_processor", "config": {"eps": 1e-8,
            "features": features_json(cfg, true), "norm_map": norm_map.clone()}, "state_file": PRE_STATS}
    ]});
    let post = json!({"name": "policy_postprocessor", "steps": [
        {"registry_name": "unnormalizer_processor", "config": {"eps": 1e-8,
            "features": features_json(cfg, false), "norm_map": norm_map}, "state_file": POST_STATS},
        {"registry_name": "device_processor", "config": {"device": "cpu", "float_dtype": null}}
    ]});
    write(PRE_JSON, pretty(&pre))?;
    write(POST_JSON, pretty(&post))?;
    let st = stats_tensors(cfg, stats).map_err(|e| err(dir, e))?;
    for name in [PRE_STATS, POST_STATS] {
        let p = dir.join(name);
        candle_core::safetensors::save(&st, &p).map_err(|e| err(&p, e))?;
    }
    write(META, serde_json::to_string_pretty(meta).unwrap_or_default())?;
    Ok(())
}

/// Parameters in a state dict, excluding frozen buffers (batch-norm statistics, fixed tables).
pub fn count_parameters(tensors: &HashMap<String, Tensor>) -> usize {
    tensors
        .iter()
        .filter(|(k, _)| is_trainable(k))
        .map(|(_, t)| t.elem_count())
        .sum()
}

/// False for LeRobot buffers that are never trained.
pub fn is_trainable(name: &str) -> bool {
    let frozen_bn = name.starts_with("model.backbone.")
        && (name.contains(".bn") || name.contains("downsample.1") || name.contains("bn1."))
        && !name.contains("layers.");
    !(frozen_bn
        || name == "model.vae_encoder_pos_enc"
        || name.starts_with("normalize")
        || name.starts_with("unnormalize"))
}

/// Current UTC time as RFC 3339 (seconds precision).
pub fn now_rfc3339() -> String {
    let (y, m, d, hh, mm, ss) = crate::utc::civil(crate::utc::now_secs());
    format!("{y:04}-{m:02}-{d:02}T{hh:02}:{mm:02}:{ss:02}Z")
}
