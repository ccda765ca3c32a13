//! config.json: camera order and unknown keys, the round trip, refusals, and legacy configs.

use super::*;

const LEROBOT: &str = r#"{"type":"act","n_obs_steps":1,
 "input_features":{"observation.state":{"type":"STATE","shape":[6]},
   "observation.images.wrist":{"type":"VISUAL","shape":[3,480,640]},
   "observation.images.front":{"type":"VISUAL","shape":[3,480,640]}},
 "output_features":{"action":{"type":"ACTION","shape":[6]}},
 "device":"cpu","pretrained_revision":null,"chunk_size":100,"n_action_steps":100,
 "normalization_mapping":{"VISUAL":"MEAN_STD","STATE":"MEAN_STD","ACTION":"MEAN_STD"},
 "vision_backbone":"resnet18","pre_norm":false,"dim_model":512,"n_heads":8,
 "dim_feedforward":3200,"feedforward_activation":"relu","n_encoder_layers":4,"n_decoder_layers":1,
 "use_vae":true,"latent_dim":32,"n_vae_encoder_layers":4,"temporal_ensemble_coeff":null}"#;

#[test]
fn keeps_camera_order_and_ignores_unknown_fields() {
    let c = ActConfig::from_json(LEROBOT, "config.json").unwrap();
    let cams: Vec<_> = c.cameras().iter().map(|f| f.key.clone()).collect();
    assert_eq!(
        cams,
        ["observation.images.wrist", "observation.images.front"]
    );
    assert_eq!(c.state_dim(), 6);
    assert_eq!(c.n_1d_tokens(), 2);
    assert!(!c.pact);
}

#[test]
fn round_trips_through_to_json() {
    let c = ActConfig::from_json(LEROBOT, "config.json").unwrap();
    let text = serde_json::to_string(&c.to_json()).unwrap();
    assert!(!text.contains("phase_fourier_features"));
    assert_eq!(ActConfig::from_json(&text, "x").unwrap(), c);
}

#[test]
fn rejects_unknown_backbone_and_bad_heads() {
    let e = ActConfig::from_json(
        &LEROBOT.replace("\"resnet18\"", "\"vit_b\""),
        "ck/config.json",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("ck/config.json") && e.contains("vit_b"), "{e}");
    let e = ActConfig::from_json(&LEROBOT.replace("\"n_heads\":8", "\"n_heads\":7"), "c")
        .unwrap_err()
        .to_string();
    assert!(e.contains("n_heads"), "{e}");
    let e = ActConfig::from_json(&LEROBOT.replace("[3,480,640]}", "[480,640]}"), "c")
        .unwrap_err()
        .to_string();
    assert!(e.contains("[3, H, W]"), "{e}");
}

#[test]
fn legacy_config_maps_shapes_and_modes() {
    let legacy = r#"{"input_shapes":{"observation.images.top":[3,96,96],"observation.state":[14]},
      "output_shapes":{"action":[14]},
      "input_normalization_modes":{"observation.images.top":"mean_std","observation.state":"min_max"},
      "output_normalization_modes":{"action":"mean_std"}}"#;
    let c = ActConfig::from_json(legacy, "c").unwrap();
    assert_eq!(c.cameras().len(), 1);
    assert_eq!(c.norm_mode(FeatureType::State), NormMode::MinMax);
    assert_eq!(c.norm_mode(FeatureType::Action), NormMode::MeanStd);
    assert_eq!(c.action_dim(), 14);
}
