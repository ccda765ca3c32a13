//! Parity against LeRobot 0.4.4: every fixture case (a checkpoint written by LeRobot's
//! `save_pretrained` with processors, an input, and LeRobot's unnormalised chunk) must be
//! reproduced to max |Δ| ≤ 1e-4. Cases live in tests/fixtures/act/<case>/ (made by
//! tools/ scripts with LeRobot); `PACT_PARITY_DIR` adds a directory of locally generated
//! cases (tools/policy_parity_fixture.py), e.g. ones with full-size ResNet18 weights.

use std::path::{Path, PathBuf};

use pact::policy::runtime::{predict_from_safetensors, ActPolicy};

/// (checkpoint dir, [(input file, output file)]) for a case directory: either the committed
/// layout (`inputs_<k>` / `expected_<k>` next to the checkpoint files) or the one
/// tools/policy_parity_fixture.py writes (`checkpoint/`, `input`, `output`).
fn case_files(dir: &Path) -> Option<(PathBuf, Vec<(PathBuf, PathBuf)>)> {
    if dir.join("checkpoint").join("config.json").exists() {
        let pair = (
            dir.join("input.safetensors"),
            dir.join("output.safetensors"),
        );
        return (pair.0.exists() && pair.1.exists()).then(|| (dir.join("checkpoint"), vec![pair]));
    }
    if !dir.join("config.json").exists() {
        return None;
    }
    let pairs: Vec<(PathBuf, PathBuf)> = (0..16)
        .map(|k| {
            (
                dir.join(format!("inputs_{k}.safetensors")),
                dir.join(format!("expected_{k}.safetensors")),
            )
        })
        .filter(|(i, o)| i.exists() && o.exists())
        .collect();
    (!pairs.is_empty()).then(|| (dir.to_path_buf(), pairs))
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
    let (ck, pairs) = case_files(case).expect("case files");
    let mut policy = ActPolicy::from_dir(&ck).unwrap_or_else(|e| panic!("{}: {e}", ck.display()));
    let mut worst = 0f32;
    for (input, output) in pairs {
        let got = predict_from_safetensors(&mut policy, &input).unwrap_or_else(|e| panic!("{e}"));
        let want = candle_core::safetensors::load(&output, &candle_core::Device::Cpu)
            .expect("output file");
        let want = want["action"]
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        let got: Vec<f32> = got.into_iter().flatten().collect();
        assert_eq!(got.len(), want.len(), "{}: chunk size", input.display());
        worst = got
            .iter()
            .zip(&want)
            .map(|(a, b)| (a - b).abs())
            .fold(worst, f32::max);
    }
    worst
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
    // post/pre-norm, relu/gelu, 1 and 2 decoder layers, 1 and 2 cameras, env state, MIN_MAX.
    assert!(
        n >= 8,
        "expected the 8 committed LeRobot cases under {}, found {n}",
        root.display()
    );
}

#[test]
#[ignore = "needs PACT_PARITY_DIR with cases from tools/policy_parity_fixture.py (LeRobot venv)"]
fn local_lerobot_fixtures_match() {
    let root = PathBuf::from(std::env::var("PACT_PARITY_DIR").expect("set PACT_PARITY_DIR"));
    assert!(check_root(&root) > 0, "no cases under {}", root.display());
}
