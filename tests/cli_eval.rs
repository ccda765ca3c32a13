//! `pact eval` for a person: a per-trial table, a summary line and where the rollouts and the
//! trials log went (`--json` keeps the JSON); Ctrl-C exits 130 saying what was kept. By
//! default the rollouts go under `data/eval/` of the working directory, never inside the
//! checkpoint, with their trials log beside them.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::cli::{pact, short_sim_session, TINY_MODEL};

/// A tiny PACT trained 3 steps on two 2 s sim demonstrations.
fn model(dir: &Path) -> String {
    let s = short_sim_session(dir);
    let root = dir.join("ds");
    let root = root.to_str().unwrap();
    let o = pact(&[
        "record",
        "--session",
        s.to_str().unwrap(),
        "--episodes",
        "2",
        "--root",
        root,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = dir.join("model");
    let out = out.to_str().unwrap();
    let o = pact(
        &[
            &["train", "--root", root, "--dim", "32", "--steps", "3"],
            TINY_MODEL,
            &["--save-every", "0", "--out", out],
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out.to_string()
}

#[test]
fn eval_prints_a_trial_table_and_where_its_outputs_went_and_json_on_request() {
    let dir = tempfile::tempdir().unwrap();
    let m = model(dir.path());
    let base = [
        "eval",
        "--policy",
        &m,
        "--task",
        "feeding",
        "--trials",
        "2",
        "--episode-time",
        "2",
    ];
    // From the temp dir, so the default `data/eval/...` lands there.
    let o = Command::new(env!("CARGO_BIN_EXE_pact"))
        .args(base)
        .current_dir(dir.path())
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        serde_json::from_str::<serde_json::Value>(&out).is_err(),
        "{out}"
    );
    let lines: Vec<&str> = out.lines().collect();
    assert!(
        lines[0].contains("trial")
            && lines[0].contains("seed")
            && lines[0].contains("success")
            && lines[0].contains("duration")
            && lines[0].contains("stages reached"),
        "{out}"
    );
    // One row per trial: index, sim seed, outcome, the trial's length in sim seconds.
    for (i, seed) in [(0, 1_000_000), (1, 1_000_001)] {
        let row: Vec<&str> = lines[1 + i].split_whitespace().collect();
        assert_eq!(row[0], i.to_string(), "{out}");
        assert_eq!(row[1], seed.to_string(), "{out}");
        assert!(["yes", "no", "partial"].contains(&row[2]), "{out}");
        assert!(
            row[4] == "s" && row[3].parse::<f64>().unwrap() > 0.0,
            "{out}"
        );
    }
    assert!(
        lines[3].contains("/2 successes") && lines[3].contains("95 % CI"),
        "{out}"
    );
    let rollouts = "data/eval/model-feeding-te";
    assert!(out.contains(&format!("rollouts: {rollouts}")), "{out}");
    assert!(
        out.contains(&format!("trials log: {rollouts}.trials.jsonl")),
        "{out}"
    );
    assert!(dir.path().join(rollouts).join("meta/info.json").is_file());
    assert!(dir
        .path()
        .join(format!("{rollouts}.trials.jsonl"))
        .is_file());
    let inside: Vec<_> = std::fs::read_dir(&m)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("eval"))
        .collect();
    assert!(
        inside.is_empty(),
        "rollouts inside the checkpoint: {inside:?}"
    );

    let mut json = base.to_vec();
    let json_out = dir.path().join("json-rollouts");
    json.extend(["--json", "--out", json_out.to_str().unwrap()]);
    let o = pact(&json);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["trials"], 2);
}

#[test]
fn sigint_during_eval_exits_130_with_the_trials_done() {
    let dir = tempfile::tempdir().unwrap();
    let m = model(dir.path());
    let child = Command::new(env!("CARGO_BIN_EXE_pact"))
        .args([
            "eval",
            "--policy",
            &m,
            "--task",
            "feeding",
            "--trials",
            "200",
            "--episode-time",
            "30",
        ])
        .current_dir(dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the first finished trial in the trials log.
    let log = dir.path().join("data/eval/model-feeding-te.trials.jsonl");
    let deadline = Instant::now() + Duration::from_secs(120);
    while std::fs::read_to_string(&log)
        .map(|t| t.lines().count())
        .unwrap_or(0)
        == 0
    {
        assert!(Instant::now() < deadline, "no trial finished in time");
        std::thread::sleep(Duration::from_millis(20));
    }
    // SAFETY: kill(2) on our own child's pid, which has not been waited for yet.
    assert_eq!(
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) },
        0
    );
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(
        err.contains("evaluation interrupted by SIGINT during trial")
            && err.contains("trial(s) done")
            && err.contains("data/eval/model-feeding-te.trials.jsonl"),
        "{err}"
    );
}
