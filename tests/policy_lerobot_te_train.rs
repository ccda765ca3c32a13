//! The two LeRobot 0.4.4 fixtures beyond single-chunk parity (tests/fixtures/act/README.md):
//! - `te_trace.safetensors`: 14 successive `select_action` outputs of LeRobot's ACT with its
//!   temporal ensembler (coeff 0.01); our policy + [`TemporalEnsembler`] must give the same
//!   actions step by step.
//! - `train_0.safetensors`: LeRobot's training forward (VAE encoder on, latent = mu, dropout
//!   off): the normalised targets, μ, log σ², the predicted chunk, the L1 (LeRobot ≥ 0.6
//!   denominator) and KL losses must match ours.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use pact::policy::act::layers::Ctx;
use pact::policy::act::model::{ActModel, ModelInput, VaeTargets};
use pact::policy::act::normalize::Normalizer;
use pact::policy::checkpoint::read_checkpoint;
use pact::policy::ensemble::TemporalEnsembler;
use pact::policy::runtime::{normalize_chw, ActPolicy};
use pact::policy::train::loss::{kl_divergence, masked_l1};

fn case(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/act")
        .join(name)
}

fn load(path: &Path) -> HashMap<String, Tensor> {
    candle_core::safetensors::load(path, &Device::Cpu)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn rows(t: &Tensor) -> Vec<Vec<f32>> {
    t.to_dtype(DType::F32).unwrap().to_vec2::<f32>().unwrap()
}

fn flat(t: &Tensor) -> Vec<f32> {
    t.to_dtype(DType::F32)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap()
}

fn max_abs_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

#[test]
fn temporal_ensembling_matches_lerobot_select_action_step_by_step() {
    let dir = case("env_post_te");
    let mut policy = ActPolicy::from_dir(&dir).unwrap();
    let coeff = policy.config().temporal_ensemble_coeff.expect("TE case");
    let chunk = policy.config().chunk_size;
    let trace = load(&dir.join("te_trace.safetensors"));
    let states = rows(&trace["observation.state"]);
    let envs = rows(&trace["observation.environment_state"]);
    let want = rows(&trace["action"]);
    assert_eq!(states.len(), 14);
    let mut te = TemporalEnsembler::new(coeff, chunk);
    let mut worst = 0f32;
    for (t, ((s, e), w)) in states.iter().zip(&envs).zip(&want).enumerate() {
        let chunk = policy.predict_raw(Some(s), Some(e), &[], 0.0).unwrap();
        let got = te.update(&chunk);
        let d = max_abs_diff(&got, w);
        assert!(
            d <= 1e-4,
            "step {t}: max |Δ| {d} (ours {got:?}, LeRobot {w:?})"
        );
        worst = worst.max(d);
    }
    // The ensemble really averages: the last action differs from the newest chunk's first.
    let last_chunk = policy
        .predict_raw(Some(&states[13]), Some(&envs[13]), &[], 0.0)
        .unwrap();
    assert!(max_abs_diff(&last_chunk[0], &want[13]) > 1e-3);
    eprintln!("te_trace: 14 steps, max |Δ| {worst:e}");
}

/// Our training forward on the fixture's batch: (normalised actions, actions_hat, mu, logvar,
/// l1, kl).
fn training_forward(
    name: &str,
    skip_padded: bool,
) -> (HashMap<String, Tensor>, [Tensor; 5], f32, f32) {
    let dir = case(name);
    let ck = read_checkpoint(&dir).unwrap();
    let dev = Device::Cpu;
    let vb = VarBuilder::from_tensors(ck.tensors.clone(), DType::F32, &dev);
    let model = ActModel::new(vb, &ck.cfg, true).unwrap();
    let norm = Normalizer::from_stats(&ck.cfg, &ck.stats, name).unwrap();
    let batch = load(&dir.join("train_0.safetensors"));
    let action = &batch["action"];
    let (b, c, a) = action.dims3().unwrap();
    let norm_rows = |t: &Tensor, f: &dyn Fn(&[f32]) -> Vec<f32>| -> Tensor {
        let v: Vec<f32> = rows(t).iter().flat_map(|r| f(r)).collect();
        Tensor::from_vec(v, t.dims(), &dev).unwrap()
    };
    let state = batch
        .get("observation.state")
        .map(|t| norm_rows(t, &|r| norm.state.as_ref().unwrap().normalize(r)));
    let env = batch
        .get("observation.environment_state")
        .map(|t| norm_rows(t, &|r| norm.env.as_ref().unwrap().normalize(r)));
    let mut images = Vec::new();
    for (i, cam) in ck.cfg.cameras().iter().enumerate() {
        let t = &batch[&cam.key];
        let mut v = flat(t);
        let per = v.len() / b;
        for k in 0..b {
            normalize_chw(&mut v[k * per..(k + 1) * per], &norm.cameras[i]);
        }
        images.push(Tensor::from_vec(v, t.dims(), &dev).unwrap());
    }
    let actions: Vec<f32> = flat(action)
        .chunks(a)
        .flat_map(|r| norm.action.normalize(r))
        .collect();
    let actions = Tensor::from_vec(actions, (b, c, a), &dev).unwrap();
    let pad_u8 = flat(&batch["action_is_pad"].to_dtype(DType::F32).unwrap());
    let pad: Vec<Vec<bool>> = pad_u8
        .chunks(c)
        .map(|r| r.iter().map(|x| *x != 0.0).collect())
        .collect();
    let valid: Vec<f32> = pad_u8
        .iter()
        .flat_map(|p| std::iter::repeat_n(if *p != 0.0 { 0.0 } else { 1.0 }, a))
        .collect();
    let valid = Tensor::from_vec(valid, (b, c, a), &dev).unwrap();
    let input = ModelInput {
        state,
        env,
        images,
        phase: Vec::new(),
    };
    let mut ctx = Ctx::training(0.0, 1);
    ctx.sample_latent = false;
    let (pred, ml) = model
        .forward(
            &input,
            Some(VaeTargets {
                actions: &actions,
                pad: &pad,
                skip_padded,
            }),
            &mut ctx,
        )
        .unwrap();
    let (mu, logvar) = ml.expect("the VAE branch runs in training");
    let l1 = masked_l1(&pred, &actions, &valid)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    let kl = kl_divergence(&mu, &logvar)
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    (batch, [actions, pred, mu, logvar, valid], l1, kl)
}

fn check_training_case(name: &str) {
    let (fx, [actions, pred, mu, logvar, _], l1, kl) = training_forward(name, false);
    let close = |what: &str, ours: &Tensor, key: &str| {
        let d = max_abs_diff(&flat(ours), &flat(&fx[key]));
        assert!(d <= 1e-4, "{name}: {what} max |Δ| {d}");
        d
    };
    close("normalised action", &actions, "expected.action_normalized");
    let d_mu = close("mu", &mu, "expected.mu");
    close("log sigma²", &logvar, "expected.log_sigma_x2");
    let d_hat = close("actions_hat", &pred, "expected.actions_hat");
    let scalar = |k: &str| {
        fx[k]
            .to_dtype(DType::F32)
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
    };
    let (l1_v06, l1_v044, kld) = (
        scalar("expected.l1_loss_v06"),
        scalar("expected.l1_loss_v044"),
        scalar("expected.kld_loss"),
    );
    let check_losses = |label: &str, l1: f32, kl: f32| {
        assert!(
            (l1 - l1_v06).abs() <= 1e-5 * (1.0 + l1_v06),
            "{label}: l1 {l1} vs {l1_v06}"
        );
        assert!(
            (kl - kld).abs() <= 1e-4 * (1.0 + kld),
            "{label}: kl {kl} vs {kld}"
        );
    };
    check_losses(name, l1, kl);
    // The two denominators differ once there is padding: the fixture pads, so they must.
    assert!(
        (l1_v06 - l1_v044).abs() > 1e-6,
        "{name}: fixture without padding"
    );
    let total = scalar("expected.loss");
    assert!(
        (l1_v044 + 10.0 * kld - total).abs() <= 1e-4 * (1.0 + total),
        "{name}: the fixture's own loss is l1_v044 + 10·kld"
    );
    eprintln!(
        "{name}: actions_hat |Δ| {d_hat:e}, mu |Δ| {d_mu:e}, l1 {l1} / {l1_v06}, kl {kl} / {kld}"
    );
    // The trainer's forward leaves the padded queries out of the decoder's last parts: its
    // kept predictions and its loss are still LeRobot's.
    let (_, [_, pred_kept, _, _, valid], l1_kept, kl_kept) = training_forward(name, true);
    let kept = |t: &Tensor| (t.to_dtype(DType::F32).unwrap() * &valid).unwrap();
    let d_kept = max_abs_diff(
        &flat(&kept(&pred_kept)),
        &flat(&kept(&fx["expected.actions_hat"])),
    );
    assert!(
        d_kept <= 1e-4,
        "{name}, padded queries skipped: kept actions_hat max |Δ| {d_kept}"
    );
    check_losses(&format!("{name}, padded queries skipped"), l1_kept, kl_kept);
}

#[test]
fn training_forward_matches_lerobot_prenorm_env_state() {
    check_training_case("env_pre_norm");
}

#[test]
fn training_forward_matches_lerobot_resnet18_two_cameras() {
    check_training_case("r18_post_2cam");
}
