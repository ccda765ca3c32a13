//! `pact experiment table` and `pact experiment curve` front ends: the plan printed and the errors for bad flags.

use std::process::Command;

fn pact(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_pact"))
        .args(args)
        .output()
        .expect("pact runs")
}

#[test]
fn plan_only_prints_the_papers_grid_and_the_quick_one() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("results");
    let o = pact(&[
        "experiment",
        "table",
        "--plan-only",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains(
            "3 tasks × 5 dims × 2 archs = 30 models, 60 cells (50 demos/task, 10 trials/cell)"
        ),
        "{text}"
    );
    assert!(text.contains("dim 512: 200 training steps"), "{text}");
    assert!(
        text.contains("dim  32: 6000 training steps, batch 8, lr 1e-3"),
        "{text}"
    );
    assert!(
        text.contains("already done: 0 datasets, 0 models, 0 cells"),
        "{text}"
    );
    let o = pact(&[
        "experiment",
        "table",
        "--plan-only",
        "--quick",
        "--tasks",
        "wiping",
        "--out",
        out.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains(
            "1 tasks × 2 dims × 2 archs = 4 models, 8 cells (10 demos/task, 10 trials/cell)"
        ),
        "{text}"
    );
}

#[test]
fn bad_flags_are_explained() {
    let o = pact(&["experiment", "table", "--plan-only", "--archs", "act,xact"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("\"xact\" is not act or pact"));
    let o = pact(&["experiment", "table", "--plan-only", "--te", "sometimes"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("use on, off or both"));
    let o = pact(&["experiment", "table", "--plan-only", "--dims", "32,30"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("dim 30"));
}

#[test]
fn curve_without_the_tables_checkpoints_names_them_and_fails() {
    let dir = tempfile::tempdir().unwrap();
    let from = dir.path().to_str().unwrap();
    let o = pact(&[
        "experiment",
        "curve",
        "--from",
        from,
        "--tasks",
        "feeding",
        "--archs",
        "pact",
        "--steps",
        "500",
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("feeding-pact-64") && err.contains("step 500"),
        "{err}"
    );
    let o = pact(&["experiment", "curve", "--from", from, "--te", "maybe"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--te"));
}
