//! Issue D's end-to-end check: a tiny policy trained here on a sim demonstration drives the sim
//! arm through the task's first stage. A fetching demonstration is recorded through the control
//! loop (scripted demonstrator as the leader), a small PACT is trained on it, and a scored trial
//! on the demonstration's scene must reach the `reach` stage — which an untrained model of the
//! same shape does not.
//!
//! One demonstration, not several: with two, the tiny model sometimes confuses the scenes (from
//! 32×24 images) and leaves the demonstrated path, or stops above the bottle. Which runs miss
//! changed with rounding-level changes to training (7 of 48 seed × step-count runs missed), so
//! the check said more about floating-point noise than about training. With one
//! demonstration, 24 of 24 such runs reach the bottle (docs/performance-policy.md § Session
//! 17; the ignored test below runs them).

mod common;

use std::path::Path;

use common::sim_demos;
use pact::control::eval::{evaluate, EvalOptions};
use pact::policy::train::TrainOptions;
use pact::robot::sim::TaskKind;

const SEED: u64 = 40;
const SECONDS: f64 = 4.0;

fn record(root: &Path) {
    let s = sim_demos::session("first-stage", "fetching", SEED, SECONDS, 1);
    sim_demos::record(&s, root);
}

/// The training seed of the main test.
const TRAIN_SEED: u64 = 3;

fn train(data: &Path, out: &Path, seed: u64, steps: usize) -> (f32, f32) {
    let opts = TrainOptions {
        batch: 8,
        chunk: 10,
        lr: 1e-3,
        dropout: 0.0,
        kl_weight: 1.0,
        val_samples: 32,
        ..sim_demos::tiny_options(true, seed)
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
    record(&data);

    let untrained = dir.path().join("untrained");
    train(&data, &untrained, TRAIN_SEED, 0);
    let reached = stages_reached(&untrained, &dir.path().join("eval-untrained"));
    assert!(
        !reached.iter().any(|s| s == "reach"),
        "an untrained model already reaches the bottle: {reached:?} (the check would prove nothing)"
    );

    let trained = dir.path().join("trained");
    let (before, after) = train(&data, &trained, TRAIN_SEED, 400);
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

/// The main test's outcome is not an accident of one seed: every training seed 1–8 at 300, 400
/// and 600 steps reaches the bottle. Slow (two to three minutes):
/// `cargo test --test policy_first_stage -- --ignored --nocapture`.
#[test]
#[ignore = "slow (two to three minutes): 24 trainings; the seed-robustness check of the main test"]
fn the_first_stage_is_reached_for_every_training_seed_and_step_count() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("demos");
    record(&data);
    let mut misses = Vec::new();
    for seed in 1..=8 {
        for steps in [300, 400, 600] {
            let name = format!("seed{seed}-steps{steps}");
            let model = dir.path().join(&name);
            let (before, after) = train(&data, &model, seed, steps);
            let reached = stages_reached(&model, &dir.path().join(format!("eval-{name}")));
            eprintln!("{name}: validation loss {before:.3} → {after:.4}, stages {reached:?}");
            if reached.first().map(String::as_str) != Some("reach") {
                misses.push(name);
            }
        }
    }
    assert!(
        misses.is_empty(),
        "the first stage was missed by {misses:?}"
    );
}
