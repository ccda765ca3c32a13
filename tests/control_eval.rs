//! Headless evaluation end to end: record a few sim demonstrations through the control loop,
//! train a tiny PACT on them for a few steps, then evaluate it. A fixed seed reproduces the
//! summary and the saved rollouts exactly; another seed gives other scenes and other rollouts.

mod common;

use std::path::Path;

use common::sim_demos;
use pact::control::eval::{eval_seed, evaluate, EvalOptions};
use pact::dataset::DatasetReader;
use pact::policy::train::TrainOptions;
use pact::robot::sim::TaskKind;

/// Two one-second feeding demonstrations, recorded through the control loop.
fn record(root: &Path, n: usize) {
    sim_demos::record(&sim_demos::session("demo", "feeding", 0, 1.0, n), root);
}

/// A tiny PACT, three steps.
fn train(data: &Path, out: &Path) {
    let opts = TrainOptions {
        lr: 1e-3,
        dropout: 0.0,
        ..sim_demos::tiny_options(true, 7)
    };
    sim_demos::train(data, out, opts, 3);
}

fn states(root: &Path) -> Vec<Vec<Vec<f32>>> {
    let r = DatasetReader::open(root).unwrap();
    (0..r.num_episodes())
        .map(|k| r.load_episode_numeric(k).unwrap().states)
        .collect()
}

#[test]
fn evaluation_is_reproducible_for_a_seed_and_differs_across_seeds() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("demos");
    record(&data, 2);
    let model = dir.path().join("tiny-pact");
    train(&data, &model);

    let run = |seed: u64, out: &str| {
        let opts = EvalOptions {
            trials: 2,
            te: true,
            seed,
            first_seed: None,
            out: Some(dir.path().join(out)),
            episode_time_s: 1.0,
            fps: 30,
        };
        let mut ticks = 0;
        let s = evaluate(&model, TaskKind::Feeding, &opts, |_| ticks += 1).unwrap();
        assert!(ticks >= 2 * 30, "progress is reported every tick ({ticks})");
        s
    };
    let a = run(0, "a");
    let b = run(0, "b");
    let c = run(1, "c");

    assert_eq!(a.trials, 2);
    assert_eq!(a.seeds, vec![eval_seed(0, 0), eval_seed(0, 1)]);
    assert_eq!(c.seeds, vec![1_001_000, 1_001_001]);
    assert!(a.ci95[0] <= a.rate && a.rate <= a.ci95[1]);
    assert_eq!(
        (a.successes, &a.outcomes, a.ci95),
        (b.successes, &b.outcomes, b.ci95)
    );

    // Every trial was saved as one episode of at most max_episode_frames frames.
    let (sa, sb, sc) = (
        states(&dir.path().join("a")),
        states(&dir.path().join("b")),
        states(&dir.path().join("c")),
    );
    assert_eq!(sa.len(), 2);
    assert!(sa.iter().all(|e| !e.is_empty() && e.len() <= 30));
    assert_eq!(sa, sb, "same seed, same rollouts");
    assert_ne!(sa, sc, "another seed must give other rollouts");
    // Re-running into a directory that already holds rollouts is refused, not appended to.
    let opts = EvalOptions {
        trials: 1,
        out: Some(dir.path().join("a")),
        episode_time_s: 1.0,
        ..Default::default()
    };
    let e = evaluate(&model, TaskKind::Feeding, &opts, |_| {}).unwrap_err();
    assert!(e.to_string().contains("already holds a dataset"), "{e}");
    // The trial log sits next to the rollouts.
    assert!(dir.path().join("a.trials.jsonl").is_file());
}
