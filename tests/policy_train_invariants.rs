//! Invariants between the training graph and the deployed runtime, over backbone (small,
//! ResNet18) × arch (ACT, PACT) × cameras (one, two) × start (fresh, `--backbone-init`,
//! `--resume`):
//! (a) the training graph in evaluation mode and the runtime forward of the saved checkpoint
//!     give the same action chunks on the same samples;
//! (b) after one step every trainable backbone tensor had a non-zero gradient and changed.
//! These catch a training graph that differs from the deployed one (for example frozen
//! batch norms whose scale was taken before the trainer set the variables, which made every
//! ResNet18 convolution output zero during training).

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use candle_core::Tensor;
use pact::camera::Frame;
use pact::dataset::EpisodeData;
use pact::policy::phase::phase_of;
use pact::policy::train::data::SampleRef;
use pact::policy::train::trainer::init_backbone_from;
use pact::policy::train::{TrainOptions, Trainer};
use pact::policy::{load_policy, Policy, PolicyInput};

const H: u32 = 24;
const W: u32 = 32;
const CAMERAS: [&str; 2] = ["top", "side"];

/// Episodes whose images vary per frame (a moving bright block) and whose actions are O(1),
/// so an absolute tolerance is a relative one.
fn episodes(n: usize, len: usize, cameras: usize) -> Vec<EpisodeData> {
    (0..n)
        .map(|e| {
            let frame_at = |t: usize, cam: usize| {
                let mut rgb = vec![0u8; (H * W * 3) as usize];
                let col = ((t * 3 + e * 7 + cam * 5) % (W as usize - 6)) as u32;
                for y in 0..H {
                    for x in 0..W {
                        let i = ((y * W + x) * 3) as usize;
                        let inside = (col..col + 6).contains(&x) && (6..14).contains(&y);
                        rgb[i] = if inside { 240 } else { (x * 5 + y * 3) as u8 };
                        rgb[i + 1] = if inside { 200 } else { (y * 7) as u8 };
                        rgb[i + 2] = (e * 40 + cam * 60) as u8;
                    }
                }
                Frame {
                    width: W,
                    height: H,
                    rgb: Arc::new(rgb),
                    captured_at: t as f64 / 30.0,
                    seq: t as u64,
                }
            };
            let images = CAMERAS[..cameras]
                .iter()
                .enumerate()
                .map(|(c, name)| (name.to_string(), (0..len).map(|t| frame_at(t, c)).collect()))
                .collect();
            let states = (0..len)
                .map(|t| {
                    let x = (t as f32 * 0.2 + e as f32).sin();
                    vec![x, 0.5 * x, (e as f32) * 0.1, 1.0 - x, 0.3, x * x]
                })
                .collect();
            let actions = (0..len)
                .map(|t| {
                    let x = ((t + 1) as f32 * 0.2 + e as f32).sin();
                    vec![x, 0.5 * x, (e as f32) * 0.1, 1.0 - x, 0.3, x * x]
                })
                .collect();
            EpisodeData {
                episode_index: e,
                task: "reach".into(),
                fps: 30,
                states,
                actions,
                images,
                frame_index: (0..len).collect(),
                timestamps: (0..len).map(|t| t as f64 / 30.0).collect(),
                stages: None,
            }
        })
        .collect()
}

fn options(pact: bool, small_backbone: bool, seed: u64) -> TrainOptions {
    TrainOptions {
        pact,
        dim: 32,
        steps: 2,
        batch: 2,
        chunk: 4,
        lr: 1e-3,
        seed,
        small_backbone,
        small_channels: vec![8, 16],
        val_frac: 0.0,
        n_encoder_layers: 1,
        n_vae_encoder_layers: 1,
        n_decoder_layers: 1,
        val_samples: 4,
        ..TrainOptions::default()
    }
}

#[derive(Debug, Clone, Copy)]
enum Start {
    Fresh,
    BackboneInit,
    Resume,
}

/// A backbone file as a user would pass to `--backbone-init`: another run's backbone with
/// non-trivial frozen norms (so a graph that ignores them differs from one that uses them).
fn write_backbone_file(eps: &[EpisodeData], opts: &TrainOptions, path: &Path) {
    let other = Trainer::new(
        eps,
        TrainOptions {
            seed: opts.seed + 17,
            ..opts.clone()
        },
    )
    .unwrap();
    let mut out: HashMap<String, Tensor> = HashMap::new();
    for (k, v) in other.state_dict().unwrap() {
        let Some(bare) = k.strip_prefix("model.backbone.") else {
            continue;
        };
        let v = if k.ends_with("running_var") {
            (v.ones_like().unwrap() * 0.6).unwrap()
        } else if k.ends_with("running_mean") {
            (v.ones_like().unwrap() * 0.05).unwrap()
        } else if v.rank() == 1 && k.ends_with(".weight") && !k.contains("conv") {
            (v.ones_like().unwrap() * 0.9).unwrap()
        } else {
            v
        };
        out.insert(bare.to_string(), v);
    }
    candle_core::safetensors::save(&out, path).unwrap();
}

fn trainer_for<'a>(
    eps: &'a [EpisodeData],
    opts: &TrainOptions,
    start: Start,
    scratch: &Path,
) -> Trainer<'a> {
    let mut tr = Trainer::new(eps, opts.clone()).unwrap();
    match start {
        Start::Fresh => {}
        Start::BackboneInit => {
            let file = scratch.join("backbone.safetensors");
            write_backbone_file(eps, opts, &file);
            assert!(init_backbone_from(&tr.varmap, &file).unwrap() > 0);
        }
        Start::Resume => {
            let dir = scratch.join("first");
            tr.step().unwrap();
            tr.save(&dir).unwrap();
            tr = Trainer::new(eps, opts.clone()).unwrap();
            tr.resume(&dir).unwrap();
            assert_eq!(tr.step_count(), 1);
        }
    }
    tr
}

fn backbone_tensors(tr: &Trainer) -> Vec<(String, Vec<f32>)> {
    let mut v: Vec<(String, Vec<f32>)> = tr
        .optim
        .vars
        .iter()
        .filter(|(k, _)| k.starts_with("model.backbone."))
        .map(|(k, var)| {
            (
                k.clone(),
                var.as_tensor()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap(),
            )
        })
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

/// Largest |deployed − trained| over the samples' action chunks, the deployed policy fed the
/// samples' frames from `eps` (the cameras' frames, at whatever size they have there).
fn largest_gap(
    policy: &mut dyn Policy,
    eps: &[EpisodeData],
    samples: &[SampleRef],
    trained: &[Vec<Vec<f32>>],
    max_len: usize,
) -> f32 {
    let mut worst = 0f32;
    for (s, want) in samples.iter().zip(trained) {
        let ep = &eps[s.episode];
        let input = PolicyInput {
            state: ep.states[s.frame].clone(),
            images: ep
                .images
                .iter()
                .map(|(n, f)| (n.clone(), f[s.frame].clone()))
                .collect(),
            phase: phase_of(s.frame, max_len),
            env_state: None,
        };
        let got = policy.predict_chunk(&input).unwrap();
        assert_eq!(got.len(), want.len(), "chunk length");
        for (g, w) in got.iter().flatten().zip(want.iter().flatten()) {
            worst = worst.max((g - w).abs());
        }
    }
    worst
}

fn check(small_backbone: bool, pact: bool, cameras: usize, start: Start) {
    let what = format!(
        "{} {} {cameras} camera(s) {start:?}",
        if small_backbone { "small" } else { "resnet18" },
        if pact { "pact" } else { "act" }
    );
    let eps = episodes(2, 10, cameras);
    let opts = options(pact, small_backbone, 11);
    let scratch = tempfile::tempdir().unwrap();
    let mut tr = trainer_for(&eps, &opts, start, scratch.path());

    // (b) every trainable backbone tensor gets a gradient and moves.
    let norms: HashMap<String, f32> = tr.gradient_norms().unwrap().into_iter().collect();
    let before = backbone_tensors(&tr);
    assert!(!before.is_empty(), "{what}: no trainable backbone tensor");
    for (name, _) in &before {
        let n = norms[name];
        assert!(
            n > 0.0 && n.is_finite(),
            "{what}: {name} has gradient norm {n}"
        );
    }
    tr.step().unwrap();
    for ((name, a), (_, b)) in before.iter().zip(backbone_tensors(&tr)) {
        assert!(a != &b, "{what}: {name} did not change after a step");
    }

    // (a) the training graph in evaluation mode equals the deployed checkpoint.
    let dir = scratch.path().join("model");
    tr.save(&dir).unwrap();
    let mut policy = load_policy(&dir).unwrap();
    let max_len = tr.cfg.max_episode_length.unwrap();
    let samples: Vec<SampleRef> = [(0, 0), (0, 7), (1, 3), (1, 9)]
        .iter()
        .map(|&(episode, frame)| SampleRef { episode, frame })
        .collect();
    let trained = tr.predict_eval(&samples).unwrap();
    let worst = largest_gap(policy.as_mut(), &eps, &samples, &trained, max_len);
    assert!(
        worst <= 1e-5,
        "{what}: training graph and deployed checkpoint differ by {worst:e}"
    );
}

macro_rules! invariant_tests {
    ($($name:ident: $small:expr, $pact:expr, $cams:expr;)*) => {
        $(
            #[test]
            fn $name() {
                for start in [Start::Fresh, Start::BackboneInit, Start::Resume] {
                    check($small, $pact, $cams, start);
                }
            }
        )*
    };
}

invariant_tests! {
    small_act_one_camera: true, false, 1;
    small_act_two_cameras: true, false, 2;
    small_pact_one_camera: true, true, 1;
    small_pact_two_cameras: true, true, 2;
    resnet18_act_one_camera: false, false, 1;
    resnet18_act_two_cameras: false, false, 2;
    resnet18_pact_one_camera: false, true, 1;
    resnet18_pact_two_cameras: false, true, 2;
}

/// `pact train --image-size`: a model trained on frames shrunk by the loader, deployed on the
/// cameras' full-size frames, predicts what the training graph predicts on the shrunk ones,
/// because the runtime resizes with the loader's filter; the checkpoint records the size.
#[test]
fn image_size_trained_model_runs_on_full_size_frames() {
    use pact::policy::train::data::resize_episode_images;
    let full = episodes(2, 10, 2);
    let mut small = full.clone();
    for ep in &mut small {
        resize_episode_images(ep, (H / 2, W / 2)).unwrap();
    }
    for small_backbone in [true, false] {
        let mut tr = Trainer::new(&small, options(true, small_backbone, 5)).unwrap();
        tr.step().unwrap();
        let dir = tempfile::tempdir().unwrap();
        tr.save(dir.path()).unwrap();
        let cfg = std::fs::read_to_string(dir.path().join("config.json")).unwrap();
        let cfg: serde_json::Value = serde_json::from_str(&cfg).unwrap();
        assert_eq!(
            cfg["input_features"]["observation.images.top"]["shape"],
            serde_json::json!([3, H / 2, W / 2])
        );
        let mut policy = load_policy(dir.path()).unwrap();
        let max_len = tr.cfg.max_episode_length.unwrap();
        let s = SampleRef {
            episode: 1,
            frame: 4,
        };
        let want = tr.predict_eval(&[s]).unwrap();
        let worst = largest_gap(policy.as_mut(), &full, &[s], &want, max_len);
        assert!(worst <= 1e-5, "small_backbone={small_backbone}: {worst:e}");
    }
}
