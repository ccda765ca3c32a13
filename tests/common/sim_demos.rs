//! Shared set-up of the tests that need a trained policy: a headless sim session, demonstrations
//! recorded through the real control loop (the scripted demonstrator as the leader), their
//! episodes loaded back, and a tiny ACT/PACT trained on them for a few steps.

use std::path::Path;

use pact::control::snapshot::{ArmedMode, Command, SafetyState};
use pact::control::wiring::open_sink;
use pact::control::{ControlLoop, ControlOptions};
use pact::dataset::DatasetReader;
use pact::dataset::EpisodeData;
use pact::policy::train::{TrainOptions, Trainer};
use pact::session::Session;

/// The TOML of a non-realtime sim session with one 32×24 `top` camera at 30 fps.
pub fn session_toml(name: &str, task: &str, seed: u64, seconds: f64, episodes: usize) -> String {
    format!(
        "[session]\nname = \"{name}\"\nbackend = \"sim\"\nfps = 30\nepisode_time_s = {seconds:?}\n\
         reset_time_s = 0\nepisodes = {episodes}\n[sim]\ntask = \"{task}\"\nseed = {seed}\n\
         realtime = false\n[[cameras]]\nname = \"top\"\nwidth = 32\nheight = 24\n"
    )
}

/// [`session_toml`], parsed.
pub fn session(name: &str, task: &str, seed: u64, seconds: f64, episodes: usize) -> Session {
    let text = session_toml(name, task, seed, seconds, episodes);
    Session::parse(&text, Path::new(&format!("{name}.toml"))).unwrap()
}

/// Record the session's episodes into `root` by arming Record and ticking until the loop
/// disarms; asserts that every episode was saved.
pub fn record(s: &Session, root: &Path) {
    let n = s.session.episodes;
    let bench = pact::control::bench::sim::build_sim_bench(s).unwrap();
    let opts = ControlOptions {
        sink: Some(Box::new(open_sink(s, Some(root), true).unwrap())),
        trials_path: None,
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(bench, s.clone(), opts).unwrap();
    lp.handle(Command::Arm(ArmedMode::Record));
    assert!(
        lp.snapshot().safety.is_armed(),
        "{:?}",
        lp.snapshot().preflight_failures
    );
    let max_ticks = (s.session.episode_time_s * 30.0 * n as f64) as usize * 2 + 100;
    for _ in 0..max_ticks {
        lp.tick();
        if lp.snapshot().safety == SafetyState::Disarmed {
            break;
        }
    }
    lp.close();
    assert_eq!(lp.snapshot().episode.dataset_episodes, n);
}

/// Every episode of the dataset at `root`.
pub fn episodes(root: &Path) -> Vec<EpisodeData> {
    let reader = DatasetReader::open(root).unwrap();
    (0..reader.num_episodes())
        .map(|k| reader.load_episode(k).unwrap())
        .collect()
}

/// A model small enough to train in seconds: dim 32, one encoder / VAE layer, an 8-16 small
/// backbone, no validation split.
pub fn tiny_options(pact: bool, seed: u64) -> TrainOptions {
    TrainOptions {
        pact,
        dim: 32,
        batch: 4,
        chunk: 5,
        seed,
        small_backbone: true,
        small_channels: vec![8, 16],
        val_frac: 0.0,
        n_encoder_layers: 1,
        n_vae_encoder_layers: 1,
        ffn_mult: 2,
        val_samples: 8,
        ..TrainOptions::default()
    }
}

/// Train on the dataset at `data` for `steps` steps and save the checkpoint to `out`;
/// returns the validation loss before and after.
pub fn train(data: &Path, out: &Path, opts: TrainOptions, steps: usize) -> (f32, f32) {
    let eps = episodes(data);
    let mut tr = Trainer::new(&eps, opts).unwrap();
    let before = tr.validate().unwrap();
    for _ in 0..steps {
        tr.step().unwrap();
    }
    let after = tr.validate().unwrap();
    tr.save(out).unwrap();
    (before, after)
}
