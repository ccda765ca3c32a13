//! A new model starts as LeRobot 0.4.4's ACT does: the same tensors, each initialised by the
//! same rule with the same spread. The reference is `tests/fixtures/act/init_stats.json`,
//! exported from LeRobot's own `ACTPolicy` by `tools/parity/export_init_stats.py` (statistics
//! pooled over 8 seeds, with the rule read from LeRobot's and torchvision's code).

use std::collections::HashMap;
use std::sync::Arc;

use pact::camera::Frame;
use pact::dataset::EpisodeData;
use pact::policy::train::init::init_rule;
use pact::policy::train::{TrainOptions, Trainer};
use serde_json::Value;

fn fixture() -> Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/act/init_stats.json"
    );
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Episodes shaped like the fixture's config (6-d state and action, two 96×128 cameras).
fn episodes(h: u32, w: u32, cameras: &[&str]) -> Vec<EpisodeData> {
    let frame = Frame {
        width: w,
        height: h,
        rgb: Arc::new(vec![100u8; (h * w * 3) as usize]),
        captured_at: 0.0,
        seq: 0,
    };
    (0..2)
        .map(|e| EpisodeData {
            episode_index: e,
            task: "t".into(),
            fps: 30,
            states: (0..3).map(|t| vec![t as f32; 6]).collect(),
            actions: (0..3).map(|t| vec![t as f32 + 1.0; 6]).collect(),
            images: cameras
                .iter()
                .map(|c| (c.to_string(), vec![frame.clone(); 3]))
                .collect(),
            frame_index: (0..3).collect(),
            timestamps: (0..3).map(|t| t as f64 / 30.0).collect(),
            stages: None,
        })
        .collect()
}

fn stats(v: &[f32]) -> (f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = v.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

#[test]
fn initialisation_matches_lerobot_act_tensor_by_tensor() {
    let fx = fixture();
    let d = &fx["pact_defaults"];
    let hw: Vec<u32> = serde_json::from_value(d["image_hw"].clone()).unwrap();
    let cams: Vec<String> = serde_json::from_value(d["cameras"].clone()).unwrap();
    let cams: Vec<&str> = cams.iter().map(String::as_str).collect();
    let eps = episodes(hw[0], hw[1], &cams);
    let get = |k: &str| d[k].as_u64().unwrap() as usize;
    let opts = TrainOptions {
        pact: false,
        dim: get("dim_model"),
        chunk: get("chunk_size"),
        small_backbone: false,
        n_encoder_layers: get("n_encoder_layers"),
        n_decoder_layers: get("n_decoder_layers"),
        n_vae_encoder_layers: get("n_vae_encoder_layers"),
        ffn_mult: get("ffn_mult"),
        seed: 3,
        ..TrainOptions::default()
    };
    let tr = Trainer::new(&eps, opts).unwrap();
    assert_eq!(tr.cfg.n_heads, get("n_heads"));
    let ours: HashMap<String, Vec<f32>> = tr
        .state_dict()
        .unwrap()
        .into_iter()
        .map(|(k, t)| (k, t.flatten_all().unwrap().to_vec1::<f32>().unwrap()))
        .collect();
    let shapes: HashMap<String, Vec<usize>> = tr
        .state_dict()
        .unwrap()
        .into_iter()
        .map(|(k, t)| (k, t.dims().to_vec()))
        .collect();

    let tensors = fx["tensors"].as_array().unwrap();
    let mut theirs: Vec<&str> = tensors
        .iter()
        .map(|t| t["name"].as_str().unwrap())
        .collect();
    let mut names: Vec<&str> = ours.keys().map(String::as_str).collect();
    theirs.sort_unstable();
    names.sort_unstable();
    assert_eq!(
        names, theirs,
        "the state dict's tensor names differ from LeRobot's"
    );

    let mut failures = Vec::new();
    for t in tensors {
        let name = t["name"].as_str().unwrap();
        let shape: Vec<usize> = serde_json::from_value(t["shape"].clone()).unwrap();
        assert_eq!(shapes[name], shape, "{name}: shape");
        let rule = init_rule(name, &shape, |w| shapes.get(w).cloned());
        let want_rule = t["rule"].as_str().unwrap();
        if rule.name() != want_rule {
            failures.push(format!(
                "{name}: rule {} where LeRobot uses {want_rule}",
                rule.name()
            ));
            continue;
        }
        let (mean, std) = stats(&ours[name]);
        let (want_mean, want_std) = (t["mean"].as_f64().unwrap(), t["std"].as_f64().unwrap());
        match want_rule {
            "ones" | "zeros" => {
                let c = if want_rule == "ones" { 1.0 } else { 0.0 };
                if ours[name].iter().any(|&x| x != c) {
                    failures.push(format!("{name}: not all {c}"));
                }
            }
            "buffer" => {
                if (mean - want_mean).abs() > 1e-4 || (std - want_std).abs() > 1e-4 {
                    failures.push(format!(
                        "{name}: table mean/std {mean}/{std} vs {want_mean}/{want_std}"
                    ));
                }
            }
            _ => {
                // One seed's sample std is within a few standard errors of the pooled one;
                // the expected std is the rule's own formula.
                let se = t["std_rel_se_1seed"].as_f64().unwrap();
                let tol = (5.0 * se).max(0.01);
                if (std / want_std - 1.0).abs() > tol {
                    failures.push(format!(
                        "{name}: std {std:.5} vs LeRobot's {want_std:.5} (tolerance {:.1} %)",
                        tol * 100.0
                    ));
                }
                let expected_std = t["expected_std"].as_f64().unwrap();
                let want_expected = rule.expected_std(&shape).unwrap();
                if (want_expected / expected_std - 1.0).abs() > 1e-4 {
                    failures.push(format!(
                        "{name}: the rule's std {want_expected} vs {expected_std}"
                    ));
                }
                let numel = ours[name].len() as f64;
                if mean.abs() > 5.0 * want_std / numel.sqrt() + 1e-6 {
                    failures.push(format!("{name}: mean {mean:.5} is off zero"));
                }
                if let Some(b) = t["bound"].as_f64() {
                    if ours[name]
                        .iter()
                        .any(|&x| (x as f64).abs() > b * (1.0 + 1e-6))
                    {
                        failures.push(format!("{name}: a value outside ±{b}"));
                    }
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
