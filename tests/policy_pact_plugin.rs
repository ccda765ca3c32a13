//! PACT checkpoints that cross between pact and LeRobot 0.4.4 + the `lerobot_policy_pact`
//! plugin (python/lerobot_policy_pact). `lerobot_small_1cam` was trained by
//! `lerobot-train --policy.type=pact` on a `pact record` dataset: pact must load LeRobot's files
//! as they are and reproduce the plugin's chunks to max |Δ| ≤ 1e-4, the phase token included.
//! `pact_small_1cam` was trained by `pact train`; its expected chunks are pact's own (the
//! plugin's pytest checks LeRobot reproduces them), so here they guard against drift.
//! Fixtures: tests/fixtures/pact_plugin/README.md (tools/interop/make_pact_plugin_fixtures.py).

use std::path::{Path, PathBuf};

use pact::policy::runtime::{predict_from_safetensors, ActPolicy};

fn case_dir(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/pact_plugin")
        .join(name)
}

fn action_of(path: &Path) -> Vec<f32> {
    let t = candle_core::safetensors::load(path, &candle_core::Device::Cpu)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    t["action"].flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len(), "chunk sizes differ");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max)
}

/// pact's flattened chunk for one input file, and the committed one it must match.
type ChunkPair = (Vec<f32>, Vec<f32>);

/// pact's chunks for every `inputs_<k>` of a case, next to the committed `expected_<k>`.
fn run_case(name: &str) -> (ActPolicy, Vec<ChunkPair>) {
    let dir = case_dir(name);
    let mut policy = ActPolicy::from_dir(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    let mut pairs = Vec::new();
    for k in 0.. {
        let input = dir.join(format!("inputs_{k}.safetensors"));
        if !input.exists() {
            break;
        }
        let got = predict_from_safetensors(&mut policy, &input)
            .unwrap_or_else(|e| panic!("{}: {e}", input.display()));
        let got: Vec<f32> = got.into_iter().flatten().collect();
        pairs.push((
            got,
            action_of(&dir.join(format!("expected_{k}.safetensors"))),
        ));
    }
    (policy, pairs)
}

fn check(name: &str) {
    let (policy, pairs) = run_case(name);
    let cfg = policy.config();
    assert!(cfg.pact, "{name}: config.json type must be \"pact\"");
    assert_eq!(cfg.cameras().len(), 1, "{name}: one camera");
    assert_eq!(pairs.len(), 5, "{name}: inputs_0..4 with expected_0..4");
    let worst = pairs
        .iter()
        .map(|(got, want)| max_abs(got, want))
        .fold(0.0, f32::max);
    eprintln!("{name}: max |Δ| = {worst:e}");
    assert!(worst <= 1e-4, "{name}: max |Δ| = {worst} > 1e-4");
    // inputs_3 / inputs_4 are one observation at phase 0 and phase 1: a model that dropped the
    // phase token would give one chunk for both and fail the comparison above.
    let moved = max_abs(&pairs[3].0, &pairs[4].0);
    assert!(
        moved > 1e-2,
        "{name}: the phase moves the chunk by only {moved}"
    );
}

#[test]
fn lerobot_trained_pact_checkpoint_gives_the_plugins_actions_in_pact() {
    check("lerobot_small_1cam");
    let (policy, _) = run_case("lerobot_small_1cam");
    // The plugin sets the phase denominator to the dataset's longest episode (3 s at 30 fps),
    // as `pact train` does, and writes it where pact reads it.
    assert_eq!(policy.config().max_episode_length, Some(90));
    assert_eq!(policy.config().fps, Some(30));
}

#[test]
fn pact_trained_pact_checkpoint_still_gives_its_committed_actions() {
    check("pact_small_1cam");
}
