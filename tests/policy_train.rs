//! Training behaviour on synthetic episodes: the validation loss drops, a run is deterministic
//! for a seed, every parameter receives a gradient through the differentiable path, a saved
//! checkpoint reloads with identical outputs, PACT's phase changes its output (ACT ignores it),
//! and resume continues exactly.

use std::sync::Arc;

use pact::camera::Frame;
use pact::dataset::EpisodeData;
use pact::policy::train::{TrainOptions, Trainer};
use pact::policy::{load_policy, PolicyInput};

/// Episodes where the action leads the state toward a target that the image shows
/// (a bright square's column encodes the target of joint 0).
fn episodes(n: usize, len: usize) -> Vec<EpisodeData> {
    (0..n)
        .map(|e| {
            let target = (e as f32 / n as f32) * 40.0 - 20.0;
            let col = ((e * 13) % 12) as u32;
            let mut rgb = vec![20u8; 16 * 16 * 3];
            for y in 4..8u32 {
                for x in col..col + 4 {
                    let i = ((y * 16 + x) * 3) as usize;
                    rgb[i] = 230;
                    rgb[i + 1] = 200;
                }
            }
            let frame = Frame {
                width: 16,
                height: 16,
                rgb: Arc::new(rgb),
                captured_at: 0.0,
                seq: 0,
            };
            let mut states = Vec::new();
            let mut actions = Vec::new();
            let mut s = 0f32;
            for t in 0..len {
                let a = s + (target - s) * 0.3 + (t as f32 * 0.1).sin();
                states.push(vec![s, s * 0.5, 1.0]);
                actions.push(vec![a, -a, a * 0.1]);
                s = a;
            }
            EpisodeData {
                episode_index: e,
                task: "reach".into(),
                fps: 30,
                states,
                actions,
                images: vec![("top".into(), vec![frame; len])],
                frame_index: (0..len).collect(),
                timestamps: (0..len).map(|t| t as f64 / 30.0).collect(),
                stages: None,
            }
        })
        .collect()
}

fn tiny(pact: bool) -> TrainOptions {
    TrainOptions {
        pact,
        dim: 32,
        steps: 0,
        batch: 8,
        chunk: 5,
        lr: 1e-3,
        seed: 7,
        small_backbone: true,
        small_channels: vec![8, 16],
        val_frac: 0.25,
        dropout: 0.0,
        n_encoder_layers: 1,
        n_vae_encoder_layers: 1,
        ffn_mult: 2,
        val_samples: 32,
        ..TrainOptions::default()
    }
}

#[test]
fn validation_loss_drops() {
    let eps = episodes(8, 30);
    let mut tr = Trainer::new(&eps, tiny(false)).unwrap();
    let before = tr.validate().unwrap();
    for _ in 0..150 {
        tr.step().unwrap();
    }
    let after = tr.validate().unwrap();
    assert!(after < 0.6 * before, "val loss {before} -> {after}");
}

#[test]
fn every_parameter_gets_a_gradient() {
    let eps = episodes(4, 12);
    for pact in [false, true] {
        let mut tr = Trainer::new(&eps, tiny(pact)).unwrap();
        // One step first: at init the value bias of decoder layer 0 is zero, which zeroes the
        // gradients of that block's out_proj and norm1 weights for the first batch only.
        tr.step().unwrap();
        let norms = tr.gradient_norms().unwrap();
        assert!(norms.len() > 30);
        // Decoder layer 0 self-attends over all-zero content, so its q/k/v weights can never
        // receive a gradient (the same holds in LeRobot); everything else must.
        let dead: Vec<_> = norms
            .iter()
            .filter(|(k, n)| {
                (n.is_nan() || *n <= 0.0) && k != "model.decoder.layers.0.self_attn.in_proj_weight"
            })
            .map(|(k, _)| k.clone())
            .collect();
        assert!(dead.is_empty(), "no gradient for {dead:?}");
    }
}

#[test]
fn training_is_deterministic_for_a_seed() {
    let eps = episodes(4, 12);
    let run = |seed: u64| {
        let mut tr = Trainer::new(
            &eps,
            TrainOptions {
                seed,
                dropout: 0.1,
                ..tiny(true)
            },
        )
        .unwrap();
        (0..3)
            .map(|_| tr.step().unwrap().loss)
            .collect::<Vec<f32>>()
    };
    assert_eq!(run(3), run(3));
    assert_ne!(run(3), run(4));
}

#[test]
fn micro_batches_take_the_whole_batch_step() {
    let eps = episodes(4, 12);
    let opts = TrainOptions {
        dropout: 0.1,
        batch: 5,
        ..tiny(true)
    };
    let mut whole = Trainer::new(&eps, opts.clone()).unwrap();
    whole.set_micro_batches(1).unwrap();
    let mut split = Trainer::new(&eps, opts).unwrap();
    split.set_micro_batches(3).unwrap(); // samples 2 + 2 + 1
                                         // The same numbers up to the order of the gradient's additions. (Parameters are not
                                         // compared: those whose exact gradient is zero, such as attention's key biases, get
                                         // rounding noise, which AdamW's normalised step turns into differences of ~lr/1000.)
    let close = |a: f32, b: f32, what: &str| {
        assert!(
            (a - b).abs() <= 2e-5 * a.abs().max(b.abs()) + 1e-8,
            "{what}: whole batch {a}, micro-batches {b}"
        )
    };
    let (gw, gs) = (
        whole.gradient_norms().unwrap(),
        split.gradient_norms().unwrap(),
    );
    assert_eq!(gw.len(), gs.len());
    for ((name, a), (_, b)) in gw.iter().zip(&gs) {
        close(*a, *b, name);
    }
    for _ in 0..3 {
        let (a, b) = (whole.step().unwrap(), split.step().unwrap());
        close(a.loss, b.loss, "loss");
        close(a.kl, b.kl, "kl");
        close(a.grad_norm as f32, b.grad_norm as f32, "gradient norm");
    }
}

fn input(eps: &[EpisodeData], phase: f32) -> PolicyInput {
    PolicyInput {
        state: eps[0].states[3].clone(),
        images: vec![("top".into(), eps[0].images[0].1[3].clone())],
        phase,
        env_state: None,
    }
}

#[test]
fn checkpoint_round_trip_and_phase_behaviour() {
    let eps = episodes(4, 12);
    let dir = tempfile::tempdir().unwrap();
    for pact in [false, true] {
        let mut tr = Trainer::new(&eps, tiny(pact)).unwrap();
        for _ in 0..3 {
            tr.step().unwrap();
        }
        tr.validate().unwrap();
        let out = dir.path().join(if pact { "pact" } else { "act" });
        tr.save(&out).unwrap();
        let mut a = load_policy(&out).unwrap();
        let mut b = load_policy(&out).unwrap();
        assert_eq!(a.spec().arch, if pact { "pact" } else { "act" });
        assert_eq!(a.spec().chunk_size, 5);
        let x = a.predict_chunk(&input(&eps, 0.2)).unwrap();
        assert_eq!(x, b.predict_chunk(&input(&eps, 0.2)).unwrap());
        assert_eq!(x.len(), 5);
        let y = a.predict_chunk(&input(&eps, 0.9)).unwrap();
        if pact {
            assert_ne!(x, y, "PACT must use the phase");
        } else {
            assert_eq!(x, y, "ACT must ignore the phase");
        }
        let listed = pact::policy::registry::list_checkpoints(&[dir.path().to_path_buf()]);
        let info = listed.iter().find(|i| i.path == out).unwrap();
        assert_eq!(info.steps, 3);
        assert!(info.num_parameters > 1000 && info.val_loss.is_some());
    }
}

#[test]
fn resume_continues_exactly() {
    let eps = episodes(4, 12);
    let dir = tempfile::tempdir().unwrap();
    let mut a = Trainer::new(&eps, tiny(false)).unwrap();
    a.step().unwrap();
    a.step().unwrap();
    a.save(dir.path()).unwrap();
    let want: Vec<f32> = (0..2).map(|_| a.step().unwrap().loss).collect();
    let mut b = Trainer::new(&eps, tiny(false)).unwrap();
    b.resume(dir.path()).unwrap();
    assert_eq!(b.step_count(), 2);
    let got: Vec<f32> = (0..2).map(|_| b.step().unwrap().loss).collect();
    assert_eq!(got, want);
}

#[test]
fn wrong_inputs_are_errors() {
    let eps = episodes(4, 12);
    let dir = tempfile::tempdir().unwrap();
    let tr = Trainer::new(&eps, tiny(false)).unwrap();
    tr.save(dir.path()).unwrap();
    let mut p = load_policy(dir.path()).unwrap();
    let mut bad = input(&eps, 0.0);
    bad.images.clear();
    assert!(p
        .predict_chunk(&bad)
        .unwrap_err()
        .to_string()
        .contains("missing camera"));
    let mut bad = input(&eps, 0.0);
    bad.state.pop();
    assert!(p
        .predict_chunk(&bad)
        .unwrap_err()
        .to_string()
        .contains("observation.state"));
    let mut bad = input(&eps, 0.0);
    bad.images[0].1.width = 8;
    assert!(p
        .predict_chunk(&bad)
        .unwrap_err()
        .to_string()
        .contains("aspect ratio"));
    // A config/weights mismatch is caught at load.
    let cfg = std::fs::read_to_string(dir.path().join("config.json")).unwrap();
    std::fs::write(
        dir.path().join("config.json"),
        cfg.replace("\"dim_feedforward\": 64", "\"dim_feedforward\": 96"),
    )
    .unwrap();
    let e = load_policy(dir.path()).err().unwrap().to_string();
    assert!(
        e.contains("model.safetensors") && e.contains("shape"),
        "{e}"
    );
}
