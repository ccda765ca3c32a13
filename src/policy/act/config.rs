//! `config.json` of an ACT / PACT checkpoint: a serde model of LeRobot's `ACTConfig` (unknown
//! fields ignored, the order of `input_features` kept because it fixes the camera token order),
//! validation, and the writer that produces a file LeRobot 0.4 parses.

use serde::Deserialize;
use serde_json::{json, Map, Value};

use crate::policy::PolicyError;

/// LeRobot feature types.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FeatureType {
    State,
    Visual,
    Env,
    Action,
    Other,
}

impl FeatureType {
    fn parse(s: &str) -> FeatureType {
        match s {
            "STATE" => FeatureType::State,
            "VISUAL" => FeatureType::Visual,
            "ENV" => FeatureType::Env,
            "ACTION" => FeatureType::Action,
            _ => FeatureType::Other,
        }
    }
    pub fn as_str(self) -> &'static str {
        match self {
            FeatureType::State => "STATE",
            FeatureType::Visual => "VISUAL",
            FeatureType::Env => "ENV",
            FeatureType::Action => "ACTION",
            FeatureType::Other => "OTHER",
        }
    }
}

/// One input or output feature.
#[derive(Debug, Clone, PartialEq)]
pub struct Feature {
    pub key: String,
    pub kind: FeatureType,
    pub shape: Vec<usize>,
}

/// How a feature is normalised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NormMode {
    MeanStd,
    MinMax,
    Identity,
    /// q01 / q99.
    Quantiles,
    /// q10 / q90.
    Quantile10,
}

impl NormMode {
    fn parse(s: &str) -> Result<NormMode, String> {
        match s.to_ascii_uppercase().as_str() {
            "MEAN_STD" => Ok(NormMode::MeanStd),
            "MIN_MAX" => Ok(NormMode::MinMax),
            "IDENTITY" => Ok(NormMode::Identity),
            "QUANTILES" => Ok(NormMode::Quantiles),
            "QUANTILE10" => Ok(NormMode::Quantile10),
            other => Err(format!("unknown normalization mode {other:?}")),
        }
    }
    pub fn as_str(self) -> &'static str {
        match self {
            NormMode::MeanStd => "MEAN_STD",
            NormMode::MinMax => "MIN_MAX",
            NormMode::Identity => "IDENTITY",
            NormMode::Quantiles => "QUANTILES",
            NormMode::Quantile10 => "QUANTILE10",
        }
    }
}

/// The image backbone.
#[derive(Debug, Clone, PartialEq)]
pub enum BackboneKind {
    /// torchvision ResNet18 with frozen batch norm (LeRobot's default).
    Resnet18,
    /// This project's small CNN for sim-sized images: 3×3 stride-2 convs with these output
    /// channels (`vision_backbone: "pact_small"`, `small_backbone_channels`).
    Small { channels: Vec<usize> },
}

impl BackboneKind {
    /// Channels of the feature map the backbone produces.
    pub fn out_channels(&self) -> usize {
        match self {
            BackboneKind::Resnet18 => 512,
            BackboneKind::Small { channels } => channels.last().copied().unwrap_or(0),
        }
    }
}

/// Feed-forward activation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    Relu,
    Gelu,
}

#[derive(Debug, Deserialize)]
struct RawConfig {
    #[serde(rename = "type", default = "default_type")]
    kind: String,
    #[serde(default = "one")]
    n_obs_steps: usize,
    #[serde(default)]
    input_features: Map<String, Value>,
    #[serde(default)]
    output_features: Map<String, Value>,
    #[serde(default)]
    input_shapes: Option<Map<String, Value>>,
    #[serde(default)]
    output_shapes: Option<Map<String, Value>>,
    #[serde(default)]
    input_normalization_modes: Option<Map<String, Value>>,
    #[serde(default)]
    output_normalization_modes: Option<Map<String, Value>>,
    #[serde(default = "d_chunk")]
    chunk_size: usize,
    #[serde(default = "d_chunk")]
    n_action_steps: usize,
    #[serde(default)]
    normalization_mapping: Option<Map<String, Value>>,
    #[serde(default = "d_backbone")]
    vision_backbone: String,
    #[serde(default)]
    replace_final_stride_with_dilation: Value,
    #[serde(default)]
    pre_norm: bool,
    #[serde(default = "d_dim")]
    dim_model: usize,
    #[serde(default = "d_heads")]
    n_heads: usize,
    #[serde(default = "d_ffn")]
    dim_feedforward: usize,
    #[serde(default = "d_act")]
    feedforward_activation: String,
    #[serde(default = "d_enc")]
    n_encoder_layers: usize,
    #[serde(default = "one")]
    n_decoder_layers: usize,
    #[serde(default = "yes")]
    use_vae: bool,
    #[serde(default = "d_latent")]
    latent_dim: usize,
    #[serde(default = "d_enc")]
    n_vae_encoder_layers: usize,
    #[serde(default)]
    temporal_ensemble_coeff: Option<f32>,
    #[serde(default = "d_dropout")]
    dropout: f32,
    #[serde(default = "d_kl")]
    kl_weight: f32,
    #[serde(default = "d_lr")]
    optimizer_lr: f64,
    #[serde(default = "d_wd")]
    optimizer_weight_decay: f64,
    #[serde(default = "d_lr")]
    optimizer_lr_backbone: f64,
    // PACT / project extensions.
    #[serde(default)]
    small_backbone_channels: Option<Vec<usize>>,
    #[serde(default)]
    phase_fourier_features: Option<usize>,
    #[serde(default)]
    max_episode_length: Option<usize>,
    #[serde(default)]
    fps: Option<u32>,
}

fn default_type() -> String {
    "act".into()
}
fn one() -> usize {
    1
}
fn yes() -> bool {
    true
}
fn d_chunk() -> usize {
    100
}
fn d_backbone() -> String {
    "resnet18".into()
}
fn d_dim() -> usize {
    512
}
fn d_heads() -> usize {
    8
}
fn d_ffn() -> usize {
    3200
}
fn d_act() -> String {
    "relu".into()
}
fn d_enc() -> usize {
    4
}
fn d_latent() -> usize {
    32
}
fn d_dropout() -> f32 {
    0.1
}
fn d_kl() -> f32 {
    10.0
}
fn d_lr() -> f64 {
    1e-5
}
fn d_wd() -> f64 {
    1e-4
}

/// A validated ACT / PACT configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct ActConfig {
    /// true for `"type": "pact"` (phase token on).
    pub pact: bool,
    /// Input features in `config.json` order.
    pub input_features: Vec<Feature>,
    pub action: Feature,
    pub chunk_size: usize,
    pub n_action_steps: usize,
    /// Normalisation per feature type (absent = identity).
    pub normalization: Vec<(FeatureType, NormMode)>,
    pub backbone: BackboneKind,
    pub pre_norm: bool,
    pub dim_model: usize,
    pub n_heads: usize,
    pub dim_feedforward: usize,
    pub activation: Activation,
    pub n_encoder_layers: usize,
    pub n_decoder_layers: usize,
    pub use_vae: bool,
    pub latent_dim: usize,
    pub n_vae_encoder_layers: usize,
    pub temporal_ensemble_coeff: Option<f32>,
    pub dropout: f32,
    pub kl_weight: f32,
    pub optimizer_lr: f64,
    pub optimizer_weight_decay: f64,
    pub optimizer_lr_backbone: f64,
    /// PACT: number of Fourier frequencies of the phase (the token input is 2× this).
    pub phase_fourier_features: usize,
    /// PACT: the episode length that maps to phase 1.
    pub max_episode_length: Option<usize>,
    pub fps: Option<u32>,
}

fn bad(msg: impl Into<String>) -> PolicyError {
    PolicyError::Checkpoint(msg.into())
}

fn parse_feature(key: &str, v: &Value) -> Result<Feature, PolicyError> {
    let kind = v
        .get("type")
        .and_then(Value::as_str)
        .ok_or_else(|| bad(format!("config.json: feature {key:?} has no \"type\"")))?;
    let shape = v
        .get("shape")
        .and_then(Value::as_array)
        .ok_or_else(|| bad(format!("config.json: feature {key:?} has no \"shape\"")))?
        .iter()
        .map(|d| {
            d.as_u64().map(|d| d as usize).ok_or_else(|| {
                bad(format!(
                    "config.json: feature {key:?}: shape entries must be integers"
                ))
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Feature {
        key: key.to_string(),
        kind: FeatureType::parse(kind),
        shape,
    })
}

fn legacy_kind(key: &str) -> FeatureType {
    if key.starts_with("observation.image") {
        FeatureType::Visual
    } else if key == "observation.state" {
        FeatureType::State
    } else if key == "observation.environment_state" {
        FeatureType::Env
    } else if key == "action" {
        FeatureType::Action
    } else {
        FeatureType::Other
    }
}

fn legacy_shapes(m: &Map<String, Value>) -> Result<Vec<Feature>, PolicyError> {
    m.iter()
        .map(|(k, v)| {
            parse_feature(
                k,
                &json!({"type": legacy_kind(k).as_str(), "shape": v.clone()}),
            )
        })
        .collect()
}

impl ActConfig {
    /// Parse and validate `config.json` text. `origin` names the file in error messages.
    pub fn from_json(text: &str, origin: &str) -> Result<ActConfig, PolicyError> {
        let raw: RawConfig = serde_json::from_str(text)
            .map_err(|e| bad(format!("{origin}: not a valid policy config.json: {e}")))?;
        let pact = match raw.kind.as_str() {
            "act" => false,
            "pact" => true,
            other => {
                return Err(bad(format!(
                "{origin}: policy type {other:?} is not supported (expected \"act\" or \"pact\")"
            )))
            }
        };
        if raw.n_obs_steps != 1 {
            return Err(bad(format!(
                "{origin}: n_obs_steps must be 1, got {}",
                raw.n_obs_steps
            )));
        }
        let mut normalization = Vec::new();
        let (inputs, outputs) = if let (Some(i), Some(o)) = (&raw.input_shapes, &raw.output_shapes)
        {
            // Legacy (before LeRobot #550) layout.
            let inputs = legacy_shapes(i)?;
            let outputs = legacy_shapes(o)?;
            let mut modes: Vec<(String, String)> = Vec::new();
            for m in [
                &raw.input_normalization_modes,
                &raw.output_normalization_modes,
            ]
            .into_iter()
            .flatten()
            {
                for (k, v) in m {
                    modes.push((k.clone(), v.as_str().unwrap_or("identity").to_string()));
                }
            }
            for (k, mode) in modes {
                let kind = if k.starts_with("observation.image") {
                    FeatureType::Visual
                } else {
                    legacy_kind(&k)
                };
                let mode = NormMode::parse(&mode).map_err(|e| bad(format!("{origin}: {e}")))?;
                if !normalization.iter().any(|(t, _)| *t == kind) {
                    normalization.push((kind, mode));
                }
            }
            (inputs, outputs)
        } else {
            let inputs = raw
                .input_features
                .iter()
                .map(|(k, v)| parse_feature(k, v))
                .collect::<Result<Vec<_>, _>>()?;
            let outputs = raw
                .output_features
                .iter()
                .map(|(k, v)| parse_feature(k, v))
                .collect::<Result<Vec<_>, _>>()?;
            let mapping = raw.normalization_mapping.clone().unwrap_or_else(|| {
                let mut m = Map::new();
                for t in ["VISUAL", "STATE", "ACTION"] {
                    m.insert(t.into(), Value::String("MEAN_STD".into()));
                }
                m
            });
            for (t, v) in &mapping {
                let mode = NormMode::parse(v.as_str().unwrap_or(""))
                    .map_err(|e| bad(format!("{origin}: normalization_mapping.{t}: {e}")))?;
                normalization.push((FeatureType::parse(t), mode));
            }
            (inputs, outputs)
        };
        let action = outputs
            .into_iter()
            .find(|f| f.kind == FeatureType::Action)
            .ok_or_else(|| bad(format!("{origin}: output_features has no ACTION feature")))?;
        if action.shape.len() != 1 || action.shape[0] == 0 {
            return Err(bad(format!(
                "{origin}: action shape must be [A], got {:?}",
                action.shape
            )));
        }
        let backbone = match raw.vision_backbone.as_str() {
            "resnet18" => BackboneKind::Resnet18,
            "pact_small" => {
                let channels = raw.small_backbone_channels.clone().unwrap_or_else(|| vec![16, 32, 64, 128]);
                if channels.is_empty() || channels.contains(&0) {
                    return Err(bad(format!(
                        "{origin}: small_backbone_channels must be non-empty and positive, got {channels:?}"
                    )));
                }
                BackboneKind::Small { channels }
            }
            other => {
                return Err(bad(format!(
                    "{origin}: vision_backbone {other:?} is not supported (use \"resnet18\" or \"pact_small\")"
                )))
            }
        };
        let dilation = match &raw.replace_final_stride_with_dilation {
            Value::Bool(b) => *b,
            Value::Number(n) => n.as_i64().unwrap_or(0) != 0,
            _ => false,
        };
        if dilation {
            return Err(bad(format!(
                "{origin}: replace_final_stride_with_dilation is not possible with {} (torchvision rejects dilation in BasicBlock)",
                raw.vision_backbone
            )));
        }
        let activation = match raw.feedforward_activation.as_str() {
            "relu" => Activation::Relu,
            "gelu" => Activation::Gelu,
            other => {
                return Err(bad(format!(
                    "{origin}: feedforward_activation {other:?} is not supported (relu or gelu)"
                )))
            }
        };
        let cfg = ActConfig {
            pact,
            input_features: inputs,
            action,
            chunk_size: raw.chunk_size,
            n_action_steps: raw.n_action_steps,
            normalization,
            backbone,
            pre_norm: raw.pre_norm,
            dim_model: raw.dim_model,
            n_heads: raw.n_heads,
            dim_feedforward: raw.dim_feedforward,
            activation,
            n_encoder_layers: raw.n_encoder_layers,
            n_decoder_layers: raw.n_decoder_layers,
            use_vae: raw.use_vae,
            latent_dim: raw.latent_dim,
            n_vae_encoder_layers: raw.n_vae_encoder_layers,
            temporal_ensemble_coeff: raw.temporal_ensemble_coeff,
            dropout: raw.dropout,
            kl_weight: raw.kl_weight,
            optimizer_lr: raw.optimizer_lr,
            optimizer_weight_decay: raw.optimizer_weight_decay,
            optimizer_lr_backbone: raw.optimizer_lr_backbone,
            phase_fourier_features: raw.phase_fourier_features.unwrap_or(8),
            max_episode_length: raw.max_episode_length,
            fps: raw.fps,
        };
        cfg.validate().map_err(|e| bad(format!("{origin}: {e}")))?;
        Ok(cfg)
    }

    /// Structural checks shared by parsing and by configs built in code.
    pub fn validate(&self) -> Result<(), String> {
        if self.dim_model == 0 || self.n_heads == 0 || !self.dim_model.is_multiple_of(self.n_heads)
        {
            return Err(format!(
                "n_heads ({}) must divide dim_model ({})",
                self.n_heads, self.dim_model
            ));
        }
        if !self.dim_model.is_multiple_of(2) {
            return Err(format!("dim_model must be even, got {}", self.dim_model));
        }
        if self.chunk_size == 0 || self.n_action_steps == 0 || self.n_action_steps > self.chunk_size
        {
            return Err(format!(
                "need 1 <= n_action_steps ({}) <= chunk_size ({})",
                self.n_action_steps, self.chunk_size
            ));
        }
        if self.temporal_ensemble_coeff.is_some() && self.n_action_steps != 1 {
            return Err("temporal_ensemble_coeff requires n_action_steps = 1".into());
        }
        if self.n_encoder_layers == 0 || self.n_decoder_layers == 0 {
            return Err("n_encoder_layers and n_decoder_layers must be at least 1".into());
        }
        if self.cameras().is_empty() && self.env_feature().is_none() {
            return Err("the policy needs at least one VISUAL input or an ENV state".into());
        }
        for cam in self.cameras() {
            if cam.shape.len() != 3 || cam.shape[0] != 3 || cam.shape[1] == 0 || cam.shape[2] == 0 {
                return Err(format!(
                    "camera {} must have shape [3, H, W], got {:?}",
                    cam.key, cam.shape
                ));
            }
        }
        if let Some(s) = self.state_feature() {
            if s.shape.len() != 1 || s.shape[0] == 0 {
                return Err(format!(
                    "observation.state must have shape [S], got {:?}",
                    s.shape
                ));
            }
        }
        if let Some(s) = self.env_feature() {
            if s.shape.len() != 1 || s.shape[0] == 0 {
                return Err(format!("{} must have shape [S], got {:?}", s.key, s.shape));
            }
        }
        if self.pact && self.phase_fourier_features == 0 {
            return Err("phase_fourier_features must be at least 1".into());
        }
        Ok(())
    }

    pub fn state_feature(&self) -> Option<&Feature> {
        self.input_features
            .iter()
            .find(|f| f.key == "observation.state" && f.kind == FeatureType::State)
    }

    pub fn env_feature(&self) -> Option<&Feature> {
        self.input_features
            .iter()
            .find(|f| f.kind == FeatureType::Env)
    }

    /// Camera features in input order.
    pub fn cameras(&self) -> Vec<&Feature> {
        self.input_features
            .iter()
            .filter(|f| f.kind == FeatureType::Visual)
            .collect()
    }

    pub fn action_dim(&self) -> usize {
        self.action.shape[0]
    }

    pub fn state_dim(&self) -> usize {
        self.state_feature().map(|f| f.shape[0]).unwrap_or(0)
    }

    pub fn norm_mode(&self, kind: FeatureType) -> NormMode {
        self.normalization
            .iter()
            .find(|(t, _)| *t == kind)
            .map(|(_, m)| *m)
            .unwrap_or(NormMode::Identity)
    }

    /// Number of 1-D encoder tokens: latent, [state], [env], [phase].
    pub fn n_1d_tokens(&self) -> usize {
        1 + usize::from(self.state_feature().is_some())
            + usize::from(self.env_feature().is_some())
            + usize::from(self.pact)
    }

    /// The config as LeRobot writes it (field order kept). Project extensions are written only
    /// for PACT or the small backbone, so a plain ACT + ResNet18 file parses in LeRobot.
    pub fn to_json(&self) -> Value {
        let feats = |fs: &[&Feature]| {
            let mut m = Map::new();
            for f in fs {
                m.insert(
                    f.key.clone(),
                    json!({"type": f.kind.as_str(), "shape": f.shape}),
                );
            }
            Value::Object(m)
        };
        let inputs: Vec<&Feature> = self.input_features.iter().collect();
        let mut norm = Map::new();
        for (t, m) in &self.normalization {
            norm.insert(t.as_str().into(), Value::String(m.as_str().into()));
        }
        let act = match self.activation {
            Activation::Relu => "relu",
            Activation::Gelu => "gelu",
        };
        let mut m = Map::new();
        m.insert("type".into(), json!(if self.pact { "pact" } else { "act" }));
        m.insert("n_obs_steps".into(), json!(1));
        m.insert("input_features".into(), feats(&inputs));
        m.insert("output_features".into(), feats(&[&self.action]));
        for (k, v) in [
            ("device", json!("cpu")),
            ("use_amp", json!(false)),
            ("use_peft", json!(false)),
            ("push_to_hub", json!(false)),
            ("repo_id", Value::Null),
            ("private", Value::Null),
            ("tags", Value::Null),
            ("license", Value::Null),
            ("pretrained_path", Value::Null),
            ("chunk_size", json!(self.chunk_size)),
            ("n_action_steps", json!(self.n_action_steps)),
            ("normalization_mapping", Value::Object(norm)),
            (
                "vision_backbone",
                json!(match self.backbone {
                    BackboneKind::Resnet18 => "resnet18",
                    BackboneKind::Small { .. } => "pact_small",
                }),
            ),
            ("pretrained_backbone_weights", Value::Null),
            ("replace_final_stride_with_dilation", json!(false)),
            ("pre_norm", json!(self.pre_norm)),
            ("dim_model", json!(self.dim_model)),
            ("n_heads", json!(self.n_heads)),
            ("dim_feedforward", json!(self.dim_feedforward)),
            ("feedforward_activation", json!(act)),
            ("n_encoder_layers", json!(self.n_encoder_layers)),
            ("n_decoder_layers", json!(self.n_decoder_layers)),
            ("use_vae", json!(self.use_vae)),
            ("latent_dim", json!(self.latent_dim)),
            ("n_vae_encoder_layers", json!(self.n_vae_encoder_layers)),
            (
                "temporal_ensemble_coeff",
                json!(self.temporal_ensemble_coeff),
            ),
            ("dropout", json!(self.dropout)),
            ("kl_weight", json!(self.kl_weight)),
            ("optimizer_lr", json!(self.optimizer_lr)),
            ("optimizer_weight_decay", json!(self.optimizer_weight_decay)),
            ("optimizer_lr_backbone", json!(self.optimizer_lr_backbone)),
        ] {
            m.insert(k.into(), v);
        }
        let extended = self.pact || !matches!(self.backbone, BackboneKind::Resnet18);
        if extended {
            if let BackboneKind::Small { channels } = &self.backbone {
                m.insert("small_backbone_channels".into(), json!(channels));
            }
            if self.pact {
                m.insert(
                    "phase_fourier_features".into(),
                    json!(self.phase_fourier_features),
                );
                m.insert("max_episode_length".into(), json!(self.max_episode_length));
            }
            m.insert("fps".into(), json!(self.fps));
        }
        Value::Object(m)
    }
}

#[cfg(test)]
mod tests;
