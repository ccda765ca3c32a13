//! Normalisation statistics and the affine maps LeRobot's normalizer / unnormalizer apply.
//! Statistics come from the processor safetensors (LeRobot ≥ 0.4: flat `"<feature>.<stat>"`)
//! or the legacy buffers inside `model.safetensors` (≤ 0.3: `normalize_inputs.buffer_<key>.*`).

use std::collections::HashMap;

use super::config::{ActConfig, Feature, FeatureType, NormMode};
use crate::policy::PolicyError;

/// LeRobot's normalizer eps.
pub const EPS: f32 = 1e-8;

/// LeRobot's maps in its own operation order: `x' = (x − center) / norm_scale · mul + add`;
/// inverse `x = (x' − add) / mul · unnorm_scale + center`. MEAN_STD: center = mean,
/// norm_scale = std + eps, unnorm_scale = std, mul = 1, add = 0. MIN_MAX (and quantiles):
/// center = min, scales = max − min (eps where equal), mul = 2, add = −1.
#[derive(Debug, Clone, PartialEq)]
pub struct Affine {
    pub center: Vec<f32>,
    pub norm_scale: Vec<f32>,
    pub unnorm_scale: Vec<f32>,
    pub mul: f32,
    pub add: f32,
}

impl Affine {
    pub fn identity(n: usize) -> Affine {
        Affine {
            center: vec![0.0; n],
            norm_scale: vec![1.0; n],
            unnorm_scale: vec![1.0; n],
            mul: 1.0,
            add: 0.0,
        }
    }

    pub fn normalize(&self, x: &[f32]) -> Vec<f32> {
        x.iter()
            .zip(self.center.iter().zip(&self.norm_scale))
            .map(|(x, (c, s))| {
                let v = (x - c) / s;
                if self.mul == 1.0 && self.add == 0.0 {
                    v
                } else {
                    v * self.mul + self.add
                }
            })
            .collect()
    }

    pub fn unnormalize(&self, x: &[f32]) -> Vec<f32> {
        x.iter()
            .zip(self.center.iter().zip(&self.unnorm_scale))
            .map(|(x, (c, s))| {
                if self.mul == 1.0 && self.add == 0.0 {
                    x * s + c
                } else {
                    (x - self.add) / self.mul * s + c
                }
            })
            .collect()
    }
}

/// Flat statistics: `"<feature>.<stat>"` → values.
pub type Stats = HashMap<String, Vec<f32>>;

/// Per-feature affine maps for one model.
#[derive(Debug, Clone, PartialEq)]
pub struct Normalizer {
    pub state: Option<Affine>,
    pub env: Option<Affine>,
    /// Per camera, per channel.
    pub cameras: Vec<Affine>,
    pub action: Affine,
}

fn affine_for(
    f: &Feature,
    mode: NormMode,
    stats: &Stats,
    channels: usize,
    origin: &str,
) -> Result<Affine, PolicyError> {
    let get = |name: &str| -> Option<Result<Vec<f32>, PolicyError>> {
        stats.get(&format!("{}.{name}", f.key)).map(|v| {
            if v.len() == channels {
                Ok(v.clone())
            } else {
                Err(PolicyError::Checkpoint(format!(
                    "{origin}: statistic {}.{name} has {} values, expected {channels}",
                    f.key,
                    v.len()
                )))
            }
        })
    };
    let pair = |a: &str, b: &str| -> Result<Option<(Vec<f32>, Vec<f32>)>, PolicyError> {
        match (get(a), get(b)) {
            (Some(x), Some(y)) => Ok(Some((x?, y?))),
            _ => Ok(None),
        }
    };
    let found = match mode {
        NormMode::Identity => None,
        NormMode::MeanStd => pair("mean", "std")?.map(|(mean, std)| Affine {
            norm_scale: std.iter().map(|s| s + EPS).collect(),
            unnorm_scale: std,
            center: mean,
            mul: 1.0,
            add: 0.0,
        }),
        NormMode::MinMax | NormMode::Quantiles | NormMode::Quantile10 => {
            let (lo, hi) = match mode {
                NormMode::MinMax => ("min", "max"),
                NormMode::Quantiles => ("q01", "q99"),
                _ => ("q10", "q90"),
            };
            pair(lo, hi)?.map(|(min, max)| {
                let denom: Vec<f32> = min
                    .iter()
                    .zip(&max)
                    .map(|(a, b)| if b == a { EPS } else { b - a })
                    .collect();
                Affine {
                    center: min,
                    norm_scale: denom.clone(),
                    unnorm_scale: denom,
                    mul: 2.0,
                    add: -1.0,
                }
            })
        }
    };
    if found.is_none() && mode != NormMode::Identity {
        // LeRobot leaves a feature without statistics unchanged; so do we, loudly.
        tracing::warn!(
            "{origin}: no {} statistics for {}; using identity",
            mode.as_str(),
            f.key
        );
    }
    Ok(found.unwrap_or_else(|| Affine::identity(channels)))
}

impl Normalizer {
    pub fn from_stats(
        cfg: &ActConfig,
        stats: &Stats,
        origin: &str,
    ) -> Result<Normalizer, PolicyError> {
        let state = match cfg.state_feature() {
            Some(f) => Some(affine_for(
                f,
                cfg.norm_mode(FeatureType::State),
                stats,
                f.shape[0],
                origin,
            )?),
            None => None,
        };
        let env = match cfg.env_feature() {
            Some(f) => Some(affine_for(
                f,
                cfg.norm_mode(FeatureType::Env),
                stats,
                f.shape[0],
                origin,
            )?),
            None => None,
        };
        let cameras = cfg
            .cameras()
            .iter()
            .map(|f| affine_for(f, cfg.norm_mode(FeatureType::Visual), stats, 3, origin))
            .collect::<Result<Vec<_>, _>>()?;
        let action = affine_for(
            &cfg.action,
            cfg.norm_mode(FeatureType::Action),
            stats,
            cfg.action_dim(),
            origin,
        )?;
        Ok(Normalizer {
            state,
            env,
            cameras,
            action,
        })
    }
}

/// Rename legacy (≤ 0.3) buffers `normalize_inputs.buffer_observation_state.mean` etc. into
/// flat statistics, matching buffer names against the config's feature keys.
pub fn legacy_stats(cfg: &ActConfig, tensors: &HashMap<String, Vec<f32>>) -> Stats {
    let mut out = Stats::new();
    let mut keys: Vec<&str> = cfg.input_features.iter().map(|f| f.key.as_str()).collect();
    keys.push(cfg.action.key.as_str());
    for (name, v) in tensors {
        let Some(rest) = name
            .strip_prefix("normalize_inputs.buffer_")
            .or_else(|| name.strip_prefix("unnormalize_outputs.buffer_"))
        else {
            continue;
        };
        let Some((buf, stat)) = rest.rsplit_once('.') else {
            continue;
        };
        if let Some(key) = keys.iter().find(|k| k.replace('.', "_") == buf) {
            out.insert(format!("{key}.{stat}"), v.clone());
        }
    }
    out
}

/// ImageNet statistics LeRobot uses for cameras by default.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> ActConfig {
        ActConfig::from_json(
            r#"{"input_features":{"observation.state":{"type":"STATE","shape":[2]},
            "observation.images.top":{"type":"VISUAL","shape":[3,8,8]}},
            "output_features":{"action":{"type":"ACTION","shape":[2]}},
            "normalization_mapping":{"VISUAL":"MEAN_STD","STATE":"MIN_MAX","ACTION":"MEAN_STD"}}"#,
            "c",
        )
        .unwrap()
    }

    #[test]
    fn mean_std_and_min_max_match_lerobot_formulas() {
        let mut s = Stats::new();
        s.insert("observation.state.min".into(), vec![0.0, 1.0]);
        s.insert("observation.state.max".into(), vec![10.0, 1.0]);
        s.insert("action.mean".into(), vec![1.0, -1.0]);
        s.insert("action.std".into(), vec![2.0, 0.5]);
        let n = Normalizer::from_stats(&cfg(), &s, "stats").unwrap();
        let st = n.state.unwrap().normalize(&[2.5, 1.0]);
        assert!((st[0] - (2.0 * 2.5 / 10.0 - 1.0)).abs() < 1e-6);
        assert!(
            (st[1] - (-1.0)).abs() < 1e-6,
            "max == min uses eps: {}",
            st[1]
        );
        let a = n.action.normalize(&[3.0, 0.0]);
        assert!((a[0] - 2.0 / (2.0 + EPS)).abs() < 1e-6);
        assert_eq!(n.action.unnormalize(&[1.0, 2.0]), vec![3.0, 0.0]);
        // The camera has no statistics: identity (as LeRobot).
        assert_eq!(n.cameras[0], Affine::identity(3));
    }

    #[test]
    fn wrong_statistic_length_is_an_error() {
        let mut s = Stats::new();
        s.insert("action.mean".into(), vec![1.0]);
        s.insert("action.std".into(), vec![2.0]);
        let e = Normalizer::from_stats(&cfg(), &s, "post.safetensors")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("post.safetensors") && e.contains("action.mean"),
            "{e}"
        );
    }

    #[test]
    fn legacy_buffers_are_matched_to_features() {
        let mut t = HashMap::new();
        t.insert(
            "normalize_inputs.buffer_observation_images_top.mean".to_string(),
            vec![0.5; 3],
        );
        t.insert(
            "unnormalize_outputs.buffer_action.std".to_string(),
            vec![2.0; 2],
        );
        t.insert("model.action_head.bias".to_string(), vec![0.0; 2]);
        let s = legacy_stats(&cfg(), &t);
        assert_eq!(s.len(), 2);
        assert_eq!(s["observation.images.top.mean"], vec![0.5; 3]);
        assert_eq!(s["action.std"], vec![2.0; 2]);
    }
}
