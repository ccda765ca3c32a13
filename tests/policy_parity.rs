//! Parity against LeRobot 0.4.4: every fixture case (a checkpoint written by LeRobot's
//! `save_pretrained` with processors, an input, and LeRobot's unnormalised chunk) must be
//! reproduced to max |Δ| ≤ 1e-4. Cases live in tests/fixtures/act/<case>/ (made by
//! tools/ scripts with LeRobot); `PACT_PARITY_DIR` adds a directory of locally generated
//! cases (tools/policy_parity_fixture.py), e.g. ones with full-size ResNet18 weights.

use std::path::{Path, PathBuf};

use pact::policy::runtime::{predict_from_safetensors, ActPolicy};

/// (checkpoint dir, input file, output file) for a case directory, in either layout.
fn case_files(dir: &Path) -> Option<(PathBuf, PathBuf, PathBuf)> {
    let ck = if dir.join("checkpoint").join("config.json").exists() {
        dir.join("checkpoint")
    } else if dir.join("config.json").exists() {
        dir.to_path_buf()
    } else {
        return None;
    };
    let input = ["input.safetensors", "inputs.safetensors", "obs.safetensors"]
        .iter()
        .map(|n| dir.join(n))
        .find(|p| p.exists())?;
    let output = [
        "output.safetensors",
        "outputs.safetensors",
        "expected.safetensors",
    ]
    .iter()
    .map(|n| dir.join(n))
    .find(|p| p.exists())?;
    Some((ck, input, output))
}

fn cases(root: &Path) -> Vec<PathBuf> {
    let Ok(rd) = std::fs::read_dir(root) else {
        return Vec::new();
    };
    let mut v: Vec<PathBuf> = rd
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| case_files(p).is_some())
        .collect();
    v.sort();
    v
}

fn max_delta(case: &Path) -> f32 {
    let (ck, input, output) = case_files(case).expect("case files");
    let mut policy = ActPolicy::from_dir(&ck).unwrap_or_else(|e| panic!("{}: {e}", ck.display()));
    let got = predict_from_safetensors(&mut policy, &input).unwrap_or_else(|e| panic!("{e}"));
    let want =
        candle_core::safetensors::load(&output, &candle_core::Device::Cpu).expect("output file");
    let want = want["action"]
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    let got: Vec<f32> = got.into_iter().flatten().collect();
    assert_eq!(got.len(), want.len(), "{}: chunk size", case.display());
    got.iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max)
}

fn check_root(root: &Path) -> usize {
    let cs = cases(root);
    for c in &cs {
        let d = max_delta(c);
        eprintln!("{}: max |Δ| = {d:e}", c.display());
        assert!(d <= 1e-4, "{}: max |Δ| = {d} > 1e-4", c.display());
    }
    cs.len()
}

#[test]
fn committed_lerobot_fixtures_match() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/act");
    let n = check_root(&root);
    eprintln!("{n} committed parity case(s) checked");
}

#[test]
#[ignore = "needs PACT_PARITY_DIR with cases from tools/policy_parity_fixture.py (LeRobot venv)"]
fn local_lerobot_fixtures_match() {
    let root = PathBuf::from(std::env::var("PACT_PARITY_DIR").expect("set PACT_PARITY_DIR"));
    assert!(check_root(&root) > 0, "no cases under {}", root.display());
}
