//! The candle path behind the kernel seam (`PolicyDevice::CpuCandle`: candle's ops with
//! candle's autograd, what every non-CPU device runs) against the fast CPU kernels, on the
//! CPU, for the small backbone and ResNet18, ACT and PACT: the per-parameter gradient norms
//! of the first batch, the losses and gradient norms of three training steps, the weights
//! they leave, and the deployed inference (folded backbone, frozen layers) of the saved
//! checkpoint loaded both ways.
//!
//! Tolerances: both paths compute the same f32 arithmetic in a different order (gemm blocking
//! against candle's matmul, fused against composed layer norm, softmax and attention), and
//! the fast softmax's exponential is within 1 ulp of `expf`. Each op then agrees to a few
//! ulps, ~1e-6 relative, and a forward and backward through a dozen layers to ~1e-5
//! (measured here: losses and gradient norms to ~1e-6, each tensor's update to ≤ 3.4e-4,
//! ResNet18's deepest). The bounds below are 10–100× that: far below what a wrong op gives
//! (a missing bias, norm or mask, or a wrong gradient changes these values by 1e-1 or more),
//! and far above rounding.

use std::collections::HashMap;
use std::sync::Arc;

use pact::camera::Frame;
use pact::dataset::EpisodeData;
use pact::policy::runtime::synthetic_input;
use pact::policy::train::{TrainOptions, Trainer};
use pact::policy::{load_policy_on, PolicyDevice};

const H: u32 = 24;
const W: u32 = 32;

/// Two-camera episodes whose images and actions vary per frame.
fn episodes(n: usize, len: usize) -> Vec<EpisodeData> {
    (0..n)
        .map(|e| {
            let frame_at = |t: usize, cam: usize| {
                let rgb: Vec<u8> = (0..H * W * 3)
                    .map(|i| ((i as usize * 7 + t * 13 + e * 29 + cam * 61) % 251) as u8)
                    .collect();
                Frame {
                    width: W,
                    height: H,
                    rgb: Arc::new(rgb),
                    captured_at: t as f64 / 30.0,
                    seq: t as u64,
                }
            };
            let images = ["top", "side"]
                .iter()
                .enumerate()
                .map(|(c, name)| (name.to_string(), (0..len).map(|t| frame_at(t, c)).collect()))
                .collect();
            let joint = |t: usize| {
                let x = (t as f32 * 0.2 + e as f32).sin();
                vec![x, 0.5 * x, e as f32 * 0.1, 1.0 - x, 0.3, x * x]
            };
            EpisodeData {
                episode_index: e,
                task: "reach".into(),
                fps: 30,
                states: (0..len).map(joint).collect(),
                actions: (0..len).map(|t| joint(t + 1)).collect(),
                images,
                frame_index: (0..len).collect(),
                timestamps: (0..len).map(|t| t as f64 / 30.0).collect(),
                stages: None,
            }
        })
        .collect()
}

fn options(pact: bool, small_backbone: bool, device: PolicyDevice) -> TrainOptions {
    TrainOptions {
        pact,
        dim: 32,
        batch: 3,
        chunk: 6,
        lr: 1e-3,
        seed: 11,
        small_backbone,
        small_channels: vec![8, 16],
        val_frac: 0.0,
        dropout: 0.2,
        n_encoder_layers: 2,
        n_vae_encoder_layers: 1,
        n_decoder_layers: 1,
        val_samples: 4,
        device,
        ..TrainOptions::default()
    }
}

fn flat(t: &candle_core::Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

/// `|a − b| / max(|a|, |b|, floor)`.
fn rel(a: f64, b: f64, floor: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(floor)
}

#[test]
fn the_candle_path_trains_and_infers_as_the_fast_kernels_do() {
    let eps = episodes(3, 20);
    let scratch = tempfile::tempdir().unwrap();
    for small in [true, false] {
        for pact in [false, true] {
            let label = format!(
                "{} {}",
                if small { "small" } else { "resnet18" },
                if pact { "PACT" } else { "ACT" }
            );
            let mut fast = Trainer::new(&eps, options(pact, small, PolicyDevice::Cpu)).unwrap();
            let mut candle =
                Trainer::new(&eps, options(pact, small, PolicyDevice::CpuCandle)).unwrap();
            // Copied out: the fast optimizer updates the variables' storage in place.
            let start: HashMap<String, Vec<f32>> = fast
                .state_dict()
                .unwrap()
                .iter()
                .map(|(k, t)| (k.clone(), flat(t)))
                .collect();
            for (name, t) in candle.state_dict().unwrap() {
                assert_eq!(flat(&t), start[&name], "{label}: initial {name}");
            }

            // The first batch's gradient, parameter by parameter (dropout and VAE noise on).
            let (gf, gc) = (
                fast.gradient_norms().unwrap(),
                candle.gradient_norms().unwrap(),
            );
            assert_eq!(gf.len(), gc.len(), "{label}");
            let mut nonzero = 0;
            for ((name, a), (name_c, b)) in gf.iter().zip(&gc) {
                assert_eq!(name, name_c, "{label}");
                let r = rel(f64::from(*a), f64::from(*b), 1e-6);
                assert!(
                    r < 1e-3,
                    "{label}: |d {name}| fast {a}, candle {b} (rel {r:.2e})"
                );
                nonzero += usize::from(*a > 0.0);
            }
            assert!(
                nonzero * 10 > gf.len() * 9,
                "{label}: {nonzero} non-zero gradients"
            );

            for step in 0..3 {
                let (a, b) = (fast.step().unwrap(), candle.step().unwrap());
                let loss = rel(f64::from(a.loss), f64::from(b.loss), 1e-6);
                let norm = rel(a.grad_norm, b.grad_norm, 1e-6);
                assert!(
                    loss < 1e-4 && norm < 1e-4,
                    "{label}, step {step}: loss {} vs {}, gradient norm {} vs {}",
                    a.loss,
                    b.loss,
                    a.grad_norm,
                    b.grad_norm
                );
            }
            // What the three steps did to each tensor, as a whole: Adam's first steps move
            // every weight by about ±lr whatever its gradient's size, so a weight whose
            // gradient is rounding-sized (a few backbone weights) moves either way on either
            // path; the update of a tensor as a vector still agrees. The key block of each
            // `in_proj_bias` is left out: its gradient is zero in exact arithmetic (softmax
            // ignores a constant added to a row of scores), so all of it is such noise.
            let (wf, wc) = (fast.state_dict().unwrap(), candle.state_dict().unwrap());
            let mut worst = (0f64, String::new());
            for (name, t) in &wf {
                let (a, b) = (flat(t), flat(&wc[name]));
                let (mut diff, mut moved) = (0f64, 0f64);
                let keys = if name.ends_with("in_proj_bias") {
                    32..64
                } else {
                    0..0
                };
                let entries = a.iter().zip(&b).zip(&start[name]).enumerate();
                for (_, ((x, y), s)) in entries.filter(|(i, _)| !keys.contains(i)) {
                    diff += f64::from(x - y).powi(2);
                    moved += f64::from(x - s).powi(2);
                }
                if moved > 0.0 && (diff / moved).sqrt() > worst.0 {
                    worst = ((diff / moved).sqrt(), name.clone());
                }
            }
            eprintln!(
                "{label}: worst update difference {:.2e} in {}",
                worst.0, worst.1
            );
            assert!(
                worst.0 < 1e-2,
                "{label}: updates differ by {:.2e} in {}",
                worst.0,
                worst.1
            );

            // The deployed model (folded norms, frozen layers) from the same checkpoint.
            let dir = scratch.path().join(label.replace(' ', "_"));
            fast.save(&dir).unwrap();
            let mut on_cpu = load_policy_on(&dir, PolicyDevice::Cpu).unwrap();
            let mut on_candle = load_policy_on(&dir, PolicyDevice::CpuCandle).unwrap();
            for seed in 0..3 {
                let mut input = synthetic_input(on_cpu.spec(), seed);
                input.phase = 0.3 * seed as f32;
                let a = on_cpu.predict_chunk(&input).unwrap();
                let b = on_candle.predict_chunk(&input).unwrap();
                assert_eq!(a.len(), 6, "{label}");
                for (ra, rb) in a.iter().zip(&b) {
                    for (x, y) in ra.iter().zip(rb) {
                        let r = rel(f64::from(*x), f64::from(*y), 1e-2);
                        assert!(r < 1e-4, "{label}, input {seed}: action {x} vs {y}");
                    }
                }
            }
        }
    }
}
