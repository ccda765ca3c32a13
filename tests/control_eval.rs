//! Headless evaluation end to end: record a few sim demonstrations through the control loop,
//! train a tiny PACT on them for a few steps, then evaluate it. A fixed seed reproduces the
//! summary and the saved rollouts exactly; another seed gives other scenes and other rollouts.

use std::path::Path;

use pact::control::eval::{eval_seed, evaluate, EvalOptions};
use pact::control::snapshot::{ArmedMode, Command, SafetyState};
use pact::control::wiring::open_sink;
use pact::control::{ControlLoop, ControlOptions};
use pact::dataset::DatasetReader;
use pact::policy::train::{TrainOptions, Trainer};
use pact::session::{Session, TaskKind};

fn sim_session(episodes: usize) -> Session {
    let text = format!(
        "[session]\nname = \"demo\"\nbackend = \"sim\"\nfps = 30\nepisode_time_s = 1.0\n\
         reset_time_s = 0\nepisodes = {episodes}\n[sim]\ntask = \"feeding\"\nseed = 0\n\
         realtime = false\n[[cameras]]\nname = \"top\"\nwidth = 32\nheight = 24\n"
    );
    Session::parse(&text, Path::new("demo.toml")).unwrap()
}

/// Record `n` one-second demonstrations of the scripted demonstrator into `root`.
fn record(root: &Path, n: usize) {
    let s = sim_session(n);
    let bench = pact::robot::sim::build_bench(&s).unwrap();
    let opts = ControlOptions {
        sink: Some(Box::new(open_sink(&s, Some(root), true).unwrap())),
        trials_path: None,
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(bench, s, opts).unwrap();
    lp.handle(Command::Arm(ArmedMode::Record));
    assert!(
        lp.snapshot().safety.is_armed(),
        "{:?}",
        lp.snapshot().preflight_failures
    );
    for _ in 0..2000 {
        lp.tick();
        if lp.snapshot().safety == SafetyState::Disarmed {
            break;
        }
    }
    lp.close();
    assert_eq!(lp.snapshot().episode.dataset_episodes, n);
}

fn train(data: &Path, out: &Path) {
    let reader = DatasetReader::open(data).unwrap();
    let eps: Vec<_> = (0..reader.num_episodes())
        .map(|k| reader.load_episode(k).unwrap())
        .collect();
    let opts = TrainOptions {
        pact: true,
        dim: 32,
        batch: 4,
        chunk: 5,
        lr: 1e-3,
        seed: 7,
        small_backbone: true,
        small_channels: vec![8, 16],
        val_frac: 0.0,
        dropout: 0.0,
        n_encoder_layers: 1,
        n_vae_encoder_layers: 1,
        ffn_mult: 2,
        val_samples: 8,
        ..TrainOptions::default()
    };
    let mut tr = Trainer::new(&eps, opts).unwrap();
    for _ in 0..3 {
        tr.step().unwrap();
    }
    tr.save(out).unwrap();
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
