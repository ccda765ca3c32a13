//! Issue D's end-to-end check: a tiny policy trained here on sim demonstrations drives the sim
//! arm through the task's first stage. Two fetching demonstrations are recorded through the
//! control loop (scripted demonstrator as the leader), a small PACT is trained on them, and a
//! scored trial on the first demonstration's scene must reach the `reach` stage — which an
//! untrained model of the same shape does not.

use std::path::Path;

use pact::control::eval::{evaluate, EvalOptions};
use pact::control::snapshot::{ArmedMode, Command, SafetyState};
use pact::control::wiring::open_sink;
use pact::control::{ControlLoop, ControlOptions};
use pact::dataset::DatasetReader;
use pact::policy::train::{TrainOptions, Trainer};
use pact::session::{Session, TaskKind};

const SEED: u64 = 40;
const SECONDS: f64 = 4.0;

fn session(episodes: usize) -> Session {
    let text = format!(
        "[session]\nname = \"first-stage\"\nbackend = \"sim\"\nfps = 30\nepisode_time_s = {SECONDS}\n\
         reset_time_s = 0\nepisodes = {episodes}\n[sim]\ntask = \"fetching\"\nseed = {SEED}\n\
         realtime = false\n[[cameras]]\nname = \"top\"\nwidth = 32\nheight = 24\n"
    );
    Session::parse(&text, Path::new("first-stage.toml")).unwrap()
}

fn record(root: &Path, n: usize) {
    let s = session(n);
    let bench = pact::robot::sim::build_bench(&s).unwrap();
    let opts = ControlOptions {
        sink: Some(Box::new(open_sink(&s, Some(root), true).unwrap())),
        trials_path: None,
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(bench, s, opts).unwrap();
    lp.handle(Command::Arm(ArmedMode::Record));
    for _ in 0..5000 {
        lp.tick();
        if lp.snapshot().safety == SafetyState::Disarmed {
            break;
        }
    }
    lp.close();
    assert_eq!(lp.snapshot().episode.dataset_episodes, n);
}

fn train(data: &Path, out: &Path, steps: usize) -> (f32, f32) {
    let reader = DatasetReader::open(data).unwrap();
    let eps: Vec<_> = (0..reader.num_episodes())
        .map(|k| reader.load_episode(k).unwrap())
        .collect();
    let opts = TrainOptions {
        pact: true,
        dim: 32,
        batch: 8,
        chunk: 10,
        lr: 1e-3,
        seed: 3,
        small_backbone: true,
        small_channels: vec![8, 16],
        val_frac: 0.0,
        dropout: 0.0,
        kl_weight: 1.0,
        n_encoder_layers: 1,
        n_vae_encoder_layers: 1,
        ffn_mult: 2,
        val_samples: 32,
        ..TrainOptions::default()
    };
    let mut tr = Trainer::new(&eps, opts).unwrap();
    let before = tr.validate().unwrap();
    for _ in 0..steps {
        tr.step().unwrap();
    }
    let after = tr.validate().unwrap();
    tr.save(out).unwrap();
    (before, after)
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
