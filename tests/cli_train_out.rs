//! `pact train --out` over a directory that already holds a model: refused with the fix
//! named, replaced cleanly with `--force`, continued with `--resume`; and Ctrl-C during
//! training exits 130 naming the last saved checkpoint.

mod common;

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::cli::{pact, short_sim_session, TINY_MODEL};

/// A two-episode dataset recorded on the unpaced sim (2 s episodes).
fn dataset(dir: &Path) -> String {
    let s = short_sim_session(dir);
    let root = dir.join("ds");
    let o = pact(&[
        "record",
        "--session",
        s.to_str().unwrap(),
        "--episodes",
        "2",
        "--root",
        root.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    root.to_str().unwrap().to_string()
}

/// A tiny, fast training run's arguments.
fn train_args<'a>(root: &'a str, out: &'a str, arch: &'a str, steps: &'a str) -> Vec<&'a str> {
    [
        &[
            "train", "--root", root, "--arch", arch, "--dim", "32", "--steps", steps,
        ],
        TINY_MODEL,
        &["--out", out],
    ]
    .concat()
}

fn config_type(out: &Path) -> String {
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    cfg["type"].as_str().unwrap().to_string()
}

#[test]
fn out_over_a_model_is_refused_replaced_with_force_and_continued_with_resume() {
    let dir = tempfile::tempdir().unwrap();
    let root = dataset(dir.path());
    let out = dir.path().join("model");
    let out_s = out.to_str().unwrap();
    let mut a = train_args(&root, out_s, "act", "4");
    a.extend(["--save-every", "2"]);
    let o = pact(&a);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    // The periodic checkpoint is named where it is written.
    assert!(
        err.contains("checkpoint saved to") && err.contains("000002"),
        "{err}"
    );
    assert!(out.join("checkpoints/000002/config.json").is_file());
    assert_eq!(config_type(&out), "act");

    // A PACT run over the ACT model is refused, naming the model and the three ways on.
    let o = pact(&train_args(&root, out_s, "pact", "3"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains(&format!(
            "{out_s} holds an ACT model trained 4 steps on {root}"
        )) && err.contains("--resume")
            && err.contains("--force")
            && err.contains("another --out"),
        "{err}"
    );
    assert_eq!(
        config_type(&out),
        "act",
        "the refused run must not touch it"
    );
    assert!(out.join("checkpoints/000002").is_dir());

    // --force replaces it and leaves nothing of the old run.
    let mut a = train_args(&root, out_s, "pact", "3");
    a.extend(["--save-every", "0", "--force"]);
    let o = pact(&a);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert_eq!(config_type(&out), "pact");
    assert!(
        !out.join("checkpoints").exists(),
        "the ACT run's checkpoints remain"
    );
    let log = std::fs::read_to_string(out.join("train_log.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 3, "{log}");
    assert!(out.join("training_state.safetensors").is_file());

    // --resume still continues the model in --out.
    let mut a = train_args(&root, out_s, "pact", "5");
    a.extend(["--save-every", "0", "--resume"]);
    let o = pact(&a);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("resumed at step 3"), "{err}");
    let log = std::fs::read_to_string(out.join("train_log.jsonl")).unwrap();
    assert_eq!(log.lines().count(), 5, "{log}");

    // --force and --resume contradict each other.
    let mut a = train_args(&root, out_s, "pact", "5");
    a.extend(["--force", "--resume"]);
    assert!(!pact(&a).status.success());
}

#[test]
fn sigint_during_training_exits_130_naming_the_last_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let root = dataset(dir.path());
    let out = dir.path().join("model");
    let mut a = train_args(&root, out.to_str().unwrap(), "act", "1000000");
    a.extend(["--save-every", "2"]);
    let mut child = Command::new(env!("CARGO_BIN_EXE_pact"))
        .args(&a)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let stderr = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let mut err = String::new();
    let deadline = Instant::now() + Duration::from_secs(240);
    while !err.contains("checkpoint saved to") {
        assert!(Instant::now() < deadline, "no checkpoint in time: {err}");
        if let Ok(l) = rx.recv_timeout(Duration::from_millis(100)) {
            err.push_str(&l);
            err.push('\n');
        }
    }
    // SAFETY: kill(2) on our own child's pid, which has not been waited for yet.
    let rc = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    assert_eq!(rc, 0);
    let status = child.wait().unwrap();
    err.extend(rx.iter().map(|l| l + "\n"));
    assert_eq!(status.code(), Some(130), "{status:?}: {err}");
    assert!(
        err.contains("training interrupted by SIGINT at step")
            && err.contains("kept the last saved checkpoint")
            && err.contains("checkpoints/0000")
            && err.contains("--resume"),
        "{err}"
    );
    assert!(out.join("config.json").is_file());
}
