//! Issue D's end-to-end check: a tiny policy trained here on sim demonstrations drives the sim
//! arm through the task's first stage. Two fetching demonstrations are recorded through the
//! control loop (scripted demonstrator as the leader), a small PACT is trained on them, and a
//! scored trial on the first demonstration's scene must reach the `reach` stage — which an
//! untrained model of the same shape does not.

mod common;

use std::path::Path;

use common::sim_demos;
use pact::control::eval::{evaluate, EvalOptions};
use pact::policy::train::TrainOptions;
use pact::session::TaskKind;

const SEED: u64 = 40;
const SECONDS: f64 = 4.0;

fn record(root: &Path, n: usize) {
    let s = sim_demos::session("first-stage", "fetching", SEED, SECONDS, n);
    sim_demos::record(&s, root);
}

fn train(data: &Path, out: &Path, steps: usize) -> (f32, f32) {
    let opts = TrainOptions {
        batch: 8,
        chunk: 10,
        lr: 1e-3,
        dropout: 0.0,
        kl_weight: 1.0,
        val_samples: 32,
        ..sim_demos::tiny_options(true, 3)
    };
    sim_demos::train(data, out, opts, steps)
}

fn stages_reached(model: &Path, out: &Path) -> Vec<String> {
    let opts = EvalOptions {
        trials: 1,
        te: true,
        first_seed: Some(SEED),
        out: Some(out.to_path_buf()),
        episode_time_s: SECONDS,
        fps: 30,
        ..Default::default()
    };
    evaluate(model, TaskKind::Fetching, &opts, |_| {}).unwrap();
    let log = std::fs::read_to_string(out.with_extension("trials.jsonl")).unwrap();
    let trial: serde_json::Value = serde_json::from_str(log.lines().next().unwrap()).unwrap();
    trial["stages_reached"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_str().unwrap().to_string())
        .collect()
}

#[test]
fn a_trained_policy_moves_the_sim_arm_through_the_first_stage() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("demos");
    record(&data, 2);

    let untrained = dir.path().join("untrained");
    train(&data, &untrained, 0);
    let reached = stages_reached(&untrained, &dir.path().join("eval-untrained"));
    assert!(
        !reached.iter().any(|s| s == "reach"),
        "an untrained model already reaches the bottle: {reached:?} (the check would prove nothing)"
    );

    let trained = dir.path().join("trained");
    let (before, after) = train(&data, &trained, 400);
    assert!(
        after < 0.5 * before,
        "training did not lower the loss enough: {before} → {after}"
    );
    let reached = stages_reached(&trained, &dir.path().join("eval-trained"));
    assert!(
        reached.first().map(String::as_str) == Some("reach"),
        "the trained policy did not complete the first stage: {reached:?}"
    );
}
