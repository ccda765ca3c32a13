//! Saliency gradients on tiny random-weight checkpoints: image and phase gradients equal
//! central finite differences (small CNN and ResNet18 backbones), the differentiable build
//! predicts what the inference policy predicts, ACT's phase saliency is exactly 0, and a PACT
//! model's phase saliency is non-zero and differs across frames.

use std::path::Path;
use std::sync::Arc;

use pact::camera::Frame;
use pact::dataset::EpisodeData;
use pact::policy::saliency::{SaliencyModel, Target};
use pact::policy::train::{TrainOptions, Trainer};
use pact::policy::{load_policy, PolicyInput};

const SIDE: u32 = 16;

/// Episodes with a textured image (so ReLU kinks are rare) and a state that drifts.
fn episodes(n: usize, len: usize) -> Vec<EpisodeData> {
    (0..n)
        .map(|e| {
            let frames: Vec<Frame> = (0..len)
                .map(|t| {
                    let rgb: Vec<u8> = (0..SIDE * SIDE * 3)
                        .map(|k| ((k as usize * 37 + e * 11 + t * 5) % 251) as u8)
                        .collect();
                    Frame {
                        width: SIDE,
                        height: SIDE,
                        rgb: Arc::new(rgb),
                        captured_at: t as f64 / 30.0,
                        seq: t as u64,
                    }
                })
                .collect();
            let states: Vec<Vec<f32>> = (0..len)
                .map(|t| vec![t as f32 + e as f32, -(t as f32), 0.5 * e as f32])
                .collect();
            let actions = states
                .iter()
                .map(|s| s.iter().map(|x| x + 1.0).collect())
                .collect();
            EpisodeData {
                episode_index: e,
                task: "reach".into(),
                fps: 30,
                states,
                actions,
                images: vec![("top".into(), frames)],
                frame_index: (0..len).collect(),
                timestamps: (0..len).map(|t| t as f64 / 30.0).collect(),
                stages: None,
            }
        })
        .collect()
}

fn checkpoint(dir: &Path, pact: bool, small: bool, eps: &[EpisodeData]) {
    let opts = TrainOptions {
        pact,
        dim: 32,
        steps: 0,
        batch: 4,
        chunk: 4,
        seed: 11,
        small_backbone: small,
        small_channels: vec![8, 16],
        val_frac: 0.25,
        dropout: 0.1,
        n_encoder_layers: 1,
        n_vae_encoder_layers: 1,
        ffn_mult: 2,
        val_samples: 4,
        ..TrainOptions::default()
    };
    let mut tr = Trainer::new(eps, opts).unwrap();
    // A few steps so no weight is at a symmetric initial value.
    for _ in 0..2 {
        tr.step().unwrap();
    }
    tr.save(dir).unwrap();
}

fn input(eps: &[EpisodeData], t: usize, phase: f32) -> PolicyInput {
    PolicyInput {
        state: eps[0].states[t].clone(),
        images: vec![("top".into(), eps[0].images[0].1[t].clone())],
        phase,
        env_state: None,
    }
}

fn chw01(f: &Frame) -> Vec<f32> {
    let plane = (f.width * f.height) as usize;
    let mut out = vec![0f32; 3 * plane];
    for (i, px) in f.rgb.chunks_exact(3).enumerate() {
        for c in 0..3 {
            out[c * plane + i] = px[c] as f32 / 255.0;
        }
    }
    out
}

/// Single-pixel gradients against central differences (step `h_px`): the three largest and
/// 16 pixels spread over the image, so the whole map is checked, not only its peaks. A ReLU
/// switch within one step spoils that step's difference, so each pixel is tried at h, h/2
/// and h/4 (central and one-sided); a wrong gradient matches none of them. (A difference along a direction moving every
/// pixel at once crosses many switches and sums gradients of both signs: too fragile.)
fn check_image_gradient(m: &SaliencyModel, eps: &[EpisodeData], target: Target, h_px: f32) {
    let inp = input(eps, 3, 0.3);
    let sal = m.gradients(&inp, target).unwrap();
    let x = chw01(&inp.images[0].1);
    let g = &sal.cameras[0].grad;
    assert_eq!(g.len(), x.len());
    assert!(
        g.iter().any(|v| *v != 0.0),
        "the image gradient is all zero"
    );
    let st = &inp.state;
    let mut idx: Vec<usize> = (0..g.len()).collect();
    idx.sort_by(|a, b| g[*b].abs().total_cmp(&g[*a].abs()));
    let spread = (0..16).map(|i| (i * 7919 + 13) % g.len());
    let f0 = m
        .value_raw(st, std::slice::from_ref(&x), 0.3, target)
        .unwrap();
    for k in idx.iter().take(3).copied().chain(spread) {
        // Central, left and right differences: at a switch exactly under the input, the
        // gradient is one of the one-sided derivatives.
        let fd_at = |h: f32| {
            let mut p = x.clone();
            let mut q = x.clone();
            p[k] += h;
            q[k] -= h;
            let up = m.value_raw(st, &[p], 0.3, target).unwrap();
            let down = m.value_raw(st, &[q], 0.3, target).unwrap();
            [(up - down) / (2.0 * h), (f0 - down) / h, (up - f0) / h]
        };
        let fds: Vec<[f32; 3]> = [h_px, h_px / 2.0, h_px / 4.0].map(fd_at).to_vec();
        assert!(
            fds.iter()
                .flatten()
                .any(|fd| (fd - g[k]).abs() <= 0.05 * g[k].abs() + 1e-4),
            "pixel {k}: finite differences (central, left, right) {fds:?}, gradient {}",
            g[k]
        );
    }
    // The per-pixel map is max over RGB of |grad|.
    let plane = (SIDE * SIDE) as usize;
    for i in [0usize, 17, plane - 1] {
        let want = (0..3).map(|c| g[c * plane + i].abs()).fold(0.0, f32::max);
        assert_eq!(sal.cameras[0].map[i], want);
    }
}

#[test]
fn image_and_phase_gradients_equal_finite_differences() {
    let eps = episodes(3, 10);
    let dir = tempfile::tempdir().unwrap();
    checkpoint(dir.path(), true, true, &eps);
    let m = SaliencyModel::load(dir.path()).unwrap();
    for target in [Target::ChunkNorm, Target::Joint(1)] {
        check_image_gradient(&m, &eps, target, 1e-2);
        let x = chw01(&eps[0].images[0].1[3]);
        let st = &eps[0].states[3];
        for phase in [0.2f32, 0.55] {
            let an = m
                .gradients_raw(st, std::slice::from_ref(&x), phase, target)
                .unwrap()
                .phase;
            // h, h/2, h/4, central and one-sided, as for the pixels: the phase reaches
            // ReLUs too.
            let at = |p: f32| {
                m.value_raw(st, std::slice::from_ref(&x), p, target)
                    .unwrap()
            };
            let f0 = at(phase);
            let fds: Vec<[f32; 3]> = [1e-3f32, 5e-4, 2.5e-4]
                .map(|h| {
                    let (up, down) = (at(phase + h), at(phase - h));
                    [(up - down) / (2.0 * h), (f0 - down) / h, (up - f0) / h]
                })
                .to_vec();
            assert!(
                an != 0.0
                    && fds
                        .iter()
                        .flatten()
                        .any(|fd| (fd - an).abs() <= 0.03 * an.abs() + 1e-4),
                "phase {phase}: finite differences (central, left, right) {fds:?}, gradient {an}"
            );
            // The batched path gives the same gradient.
            let mut inp = input(&eps, 3, phase);
            inp.images[0].1 = eps[0].images[0].1[3].clone();
            let batched = m.phase_saliency(&[inp], target).unwrap()[0];
            assert!(
                (batched - an).abs() <= 1e-5 * an.abs().max(1.0),
                "{batched} vs {an}"
            );
        }
    }
}

#[test]
fn resnet18_image_gradients_equal_finite_differences() {
    let eps = episodes(2, 6);
    let dir = tempfile::tempdir().unwrap();
    checkpoint(dir.path(), false, false, &eps);
    let m = SaliencyModel::load(dir.path()).unwrap();
    check_image_gradient(&m, &eps, Target::ChunkNorm, 1e-3);
}

#[test]
fn differentiable_build_predicts_what_the_policy_predicts() {
    let eps = episodes(3, 10);
    let dir = tempfile::tempdir().unwrap();
    checkpoint(dir.path(), true, true, &eps);
    let m = SaliencyModel::load(dir.path()).unwrap();
    let mut p = load_policy(dir.path()).unwrap();
    let inp = input(&eps, 5, 0.4);
    let want = p.predict_chunk(&inp).unwrap();
    let got = m.gradients(&inp, Target::ChunkNorm).unwrap();
    assert_eq!(got.chunk.len(), want.len());
    for (a, b) in got.chunk.iter().flatten().zip(want.iter().flatten()) {
        assert!((a - b).abs() <= 1e-4 * b.abs().max(1.0), "{a} vs {b}");
    }
    assert_eq!(got.value, m.value(&inp, Target::ChunkNorm).unwrap());
    let norm: f32 = want.iter().flatten().map(|v| v * v).sum::<f32>().sqrt();
    assert!(
        (got.value - norm).abs() <= 1e-4 * norm,
        "{} vs {norm}",
        got.value
    );
}

#[test]
fn act_phase_saliency_is_exactly_zero_and_pact_varies_over_frames() {
    let eps = episodes(3, 10);
    let dir = tempfile::tempdir().unwrap();
    let (act, pact) = (dir.path().join("act"), dir.path().join("pact"));
    checkpoint(&act, false, true, &eps);
    checkpoint(&pact, true, true, &eps);
    let inputs: Vec<PolicyInput> = (0..10).map(|t| input(&eps, t, t as f32 / 10.0)).collect();
    let a = SaliencyModel::load(&act).unwrap();
    let za = a.phase_saliency(&inputs, Target::ChunkNorm).unwrap();
    assert_eq!(za, vec![0.0; 10]);
    assert_eq!(
        a.gradients(&inputs[4], Target::Joint(0)).unwrap().phase,
        0.0
    );
    let p = SaliencyModel::load(&pact).unwrap();
    let zp = p.phase_saliency(&inputs, Target::ChunkNorm).unwrap();
    assert!(zp.iter().all(|v| v.is_finite() && *v != 0.0), "{zp:?}");
    let (lo, hi) = zp
        .iter()
        .fold((f32::MAX, f32::MIN), |(l, h), v| (l.min(*v), h.max(*v)));
    assert!(hi - lo > 1e-3 * hi.abs().max(lo.abs()), "{zp:?}");
}

#[test]
fn bad_inputs_name_the_problem() {
    let eps = episodes(3, 10);
    let dir = tempfile::tempdir().unwrap();
    let e = SaliencyModel::load(&dir.path().join("nope")).err().unwrap();
    assert!(e.to_string().contains("config.json"), "{e}");
    checkpoint(dir.path(), true, true, &eps);
    let m = SaliencyModel::load(dir.path()).unwrap();
    let mut bad = input(&eps, 0, 0.0);
    bad.images.clear();
    let e = m
        .gradients(&bad, Target::ChunkNorm)
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing camera observation.images.top"), "{e}");
    let e = m
        .gradients(&input(&eps, 0, 0.0), Target::Joint(9))
        .unwrap_err()
        .to_string();
    assert!(e.contains("joint index 9"), "{e}");
}
