//! A new model's initialisation, as LeRobot's ACT does it: xavier-uniform on the matrices of
//! the transformer encoder and decoder only (`ACT._reset_parameters`), PyTorch's module
//! defaults everywhere else (Linear and 1×1 Conv2d: kaiming-uniform with a = √5 and a bias
//! in ±1/√fan_in; Embedding: N(0, 1); LayerNorm: 1 and 0; MultiheadAttention: xavier-uniform
//! packed projection with zero biases), torchvision's ResNet init for the backbone
//! (kaiming-normal fan-out convolutions) with identity frozen norms, and the sinusoid table.
//! Values come from a seeded generator per tensor, so a seed gives the same model.

use candle_core::Tensor;
use candle_nn::VarMap;
use rand::Rng;
use rand_pcg::Pcg64Mcg;

use crate::policy::act::layers::gaussian;
use crate::policy::act::position::sinusoid_1d;
use crate::policy::PolicyError;

/// How one tensor starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InitRule {
    /// U(±√(6 / (fan_in + fan_out))).
    XavierUniform,
    /// PyTorch's Linear / Conv default: U(±1/√fan_in).
    KaimingUniformSqrt5,
    /// U(±1/√fan_in) of the layer's weight (`fan_in` given).
    LinearBias {
        fan_in: usize,
    },
    /// N(0, 2 / fan_out): torchvision's ResNet convolutions.
    KaimingNormalFanOut,
    /// N(0, 1): nn.Embedding.
    StandardNormal,
    Ones,
    Zeros,
    /// The VAE encoder's fixed 1-D sinusoid table.
    Sinusoid,
}

impl InitRule {
    /// The name used in the LeRobot statistics fixture.
    pub fn name(&self) -> &'static str {
        match self {
            InitRule::XavierUniform => "xavier_uniform",
            InitRule::KaimingUniformSqrt5 => "kaiming_uniform_a_sqrt5",
            InitRule::LinearBias { .. } => "linear_bias_uniform",
            InitRule::KaimingNormalFanOut => "kaiming_normal_fan_out",
            InitRule::StandardNormal => "normal_0_1",
            InitRule::Ones => "ones",
            InitRule::Zeros => "zeros",
            InitRule::Sinusoid => "buffer",
        }
    }

    /// The distribution's standard deviation for a tensor of `shape` (None: constant or table).
    pub fn expected_std(&self, shape: &[usize]) -> Option<f64> {
        let (fan_in, fan_out) = fans(shape);
        match *self {
            InitRule::XavierUniform => Some((2.0 / (fan_in + fan_out) as f64).sqrt()),
            InitRule::KaimingUniformSqrt5 => Some(1.0 / (3.0 * fan_in as f64).sqrt()),
            InitRule::LinearBias { fan_in } => Some(1.0 / (3.0 * fan_in as f64).sqrt()),
            InitRule::KaimingNormalFanOut => Some((2.0 / fan_out as f64).sqrt()),
            InitRule::StandardNormal => Some(1.0),
            InitRule::Ones | InitRule::Zeros | InitRule::Sinusoid => None,
        }
    }
}

/// PyTorch's fans: (size(1) · receptive field, size(0) · receptive field).
fn fans(shape: &[usize]) -> (usize, usize) {
    let receptive: usize = shape.iter().skip(2).product();
    let fan_in = shape.get(1).copied().unwrap_or(1) * receptive;
    let fan_out = shape.first().copied().unwrap_or(1) * receptive;
    (fan_in.max(1), fan_out.max(1))
}

/// The rule for the tensor `name` (LeRobot's state-dict name) of `shape`; `weight_shape` gives
/// the shape of a bias's weight (`…bias` → `…weight`).
pub fn init_rule(
    name: &str,
    shape: &[usize],
    weight_shape: impl Fn(&str) -> Option<Vec<usize>>,
) -> InitRule {
    let leaf = name.rsplit('.').next().unwrap_or(name);
    if name == "model.vae_encoder_pos_enc" {
        return InitRule::Sinusoid;
    }
    if name.starts_with("model.backbone.") {
        return match leaf {
            "running_var" => InitRule::Ones,
            "running_mean" | "bias" => InitRule::Zeros,
            // Frozen norms' weights; convolutions are the rank-4 tensors.
            "weight" if shape.len() == 1 => InitRule::Ones,
            _ => InitRule::KaimingNormalFanOut,
        };
    }
    if [
        "model.vae_encoder_cls_embed.weight",
        "model.encoder_1d_feature_pos_embed.weight",
        "model.decoder_pos_embed.weight",
    ]
    .contains(&name)
    {
        return InitRule::StandardNormal;
    }
    let is_norm = name
        .rsplit('.')
        .nth(1)
        .is_some_and(|m| m.starts_with("norm"));
    if is_norm {
        return if leaf == "weight" {
            InitRule::Ones
        } else {
            InitRule::Zeros
        };
    }
    // MultiheadAttention zeroes both of its biases.
    if leaf == "in_proj_bias" || name.ends_with("out_proj.bias") {
        return InitRule::Zeros;
    }
    let transformer = name.starts_with("model.encoder.") || name.starts_with("model.decoder.");
    if shape.len() >= 2 {
        // ACT re-initialises every matrix of its encoder and decoder; elsewhere only
        // MultiheadAttention's packed projection is xavier (its own reset).
        return if transformer || leaf == "in_proj_weight" {
            InitRule::XavierUniform
        } else {
            InitRule::KaimingUniformSqrt5
        };
    }
    if leaf == "bias" {
        let weight = format!("{}weight", name.strip_suffix("bias").unwrap_or(name));
        if let Some(ws) = weight_shape(&weight) {
            return InitRule::LinearBias {
                fan_in: fans(&ws).0,
            };
        }
    }
    InitRule::Zeros
}

fn sample(rule: InitRule, shape: &[usize], rng: &mut Pcg64Mcg) -> Vec<f32> {
    let n: usize = shape.iter().product();
    let (fan_in, fan_out) = fans(shape);
    let uniform = |rng: &mut Pcg64Mcg, a: f32| (0..n).map(|_| rng.random_range(-a..a)).collect();
    match rule {
        InitRule::XavierUniform => uniform(rng, (6.0 / (fan_in + fan_out) as f32).sqrt()),
        InitRule::KaimingUniformSqrt5 => uniform(rng, 1.0 / (fan_in as f32).sqrt()),
        InitRule::LinearBias { fan_in } => uniform(rng, 1.0 / (fan_in as f32).sqrt()),
        InitRule::KaimingNormalFanOut => {
            let std = (2.0 / fan_out as f32).sqrt();
            (0..n).map(|_| gaussian(rng) * std).collect()
        }
        InitRule::StandardNormal => (0..n).map(|_| gaussian(rng)).collect(),
        InitRule::Ones => vec![1.0; n],
        InitRule::Zeros => vec![0.0; n],
        InitRule::Sinusoid => sinusoid_1d(shape[1], shape[2]),
    }
}

/// Initialise every variable of `varmap` from `seed` by [`init_rule`].
pub fn init_vars(varmap: &VarMap, seed: u64) -> Result<(), PolicyError> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| PolicyError::Tensor("poisoned var map".into()))?;
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    let shape_of = |n: &str| data.get(n).map(|v| v.as_tensor().dims().to_vec());
    for (i, name) in names.iter().enumerate() {
        let var = &data[*name];
        let shape = var.as_tensor().dims().to_vec();
        let mut rng =
            Pcg64Mcg::new(((seed as u128) << 32) ^ (i as u128 * 0x9E37_79B9_7F4A_7C15) | 1);
        let rule = init_rule(name, &shape, shape_of);
        let vals = sample(rule, &shape, &mut rng);
        let t =
            Tensor::from_vec(vals, shape.as_slice(), var.device()).map_err(PolicyError::from)?;
        var.set(&t).map_err(PolicyError::from)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rule(name: &str, shape: &[usize]) -> InitRule {
        init_rule(name, shape, |w| match w {
            "model.action_head.weight" => Some(vec![6, 64]),
            "model.encoder.layers.0.linear1.weight" => Some(vec![256, 64]),
            _ => None,
        })
    }

    #[test]
    fn rules_follow_lerobot_modules() {
        use InitRule::*;
        let cases: &[(&str, &[usize], InitRule)] = &[
            (
                "model.encoder.layers.0.self_attn.in_proj_weight",
                &[192, 64],
                XavierUniform,
            ),
            (
                "model.encoder.layers.0.self_attn.out_proj.weight",
                &[64, 64],
                XavierUniform,
            ),
            (
                "model.encoder.layers.0.linear1.weight",
                &[256, 64],
                XavierUniform,
            ),
            (
                "model.encoder.layers.0.linear1.bias",
                &[256],
                LinearBias { fan_in: 64 },
            ),
            (
                "model.encoder.layers.0.self_attn.in_proj_bias",
                &[192],
                Zeros,
            ),
            (
                "model.decoder.layers.0.multihead_attn.out_proj.bias",
                &[64],
                Zeros,
            ),
            ("model.decoder.norm.weight", &[64], Ones),
            ("model.decoder.layers.0.norm3.bias", &[64], Zeros),
            (
                "model.vae_encoder.layers.0.linear2.weight",
                &[64, 256],
                KaimingUniformSqrt5,
            ),
            (
                "model.vae_encoder.layers.0.self_attn.in_proj_weight",
                &[192, 64],
                XavierUniform,
            ),
            (
                "model.vae_encoder.layers.0.self_attn.out_proj.weight",
                &[64, 64],
                KaimingUniformSqrt5,
            ),
            ("model.action_head.weight", &[6, 64], KaimingUniformSqrt5),
            ("model.action_head.bias", &[6], LinearBias { fan_in: 64 }),
            (
                "model.encoder_img_feat_input_proj.weight",
                &[64, 512, 1, 1],
                KaimingUniformSqrt5,
            ),
            ("model.decoder_pos_embed.weight", &[50, 64], StandardNormal),
            ("model.vae_encoder_pos_enc", &[1, 52, 64], Sinusoid),
            (
                "model.backbone.conv1.weight",
                &[64, 3, 7, 7],
                KaimingNormalFanOut,
            ),
            ("model.backbone.bn1.weight", &[64], Ones),
            ("model.backbone.layer1.0.bn2.running_var", &[64], Ones),
            ("model.backbone.layer2.0.downsample.1.bias", &[128], Zeros),
            ("model.backbone.layers.0.bias", &[16], Zeros),
        ];
        for (name, shape, want) in cases {
            assert_eq!(rule(name, shape), *want, "{name}");
        }
    }

    #[test]
    fn samples_have_the_rules_spread() {
        let mut rng = Pcg64Mcg::new(3);
        for (rule, shape) in [
            (InitRule::XavierUniform, vec![192usize, 64]),
            (InitRule::KaimingUniformSqrt5, vec![64, 256]),
            (InitRule::KaimingNormalFanOut, vec![64, 64, 3, 3]),
            (InitRule::StandardNormal, vec![50, 64]),
        ] {
            let v = sample(rule, &shape, &mut rng);
            let n = v.len() as f64;
            let mean = v.iter().map(|&x| x as f64).sum::<f64>() / n;
            let std = (v.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n).sqrt();
            let want = rule.expected_std(&shape).unwrap();
            assert!(
                (std / want - 1.0).abs() < 0.05,
                "{rule:?}: std {std} vs {want}"
            );
        }
    }
}
