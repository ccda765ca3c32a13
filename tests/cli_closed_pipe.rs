//! A command whose output pipe is closed (`pact dataset info --json | head -0`) ends quietly:
//! no panic report, not exit 101, but 141 (128 + SIGPIPE, what a shell shows for a tool the
//! closed pipe stopped). The pipe's reading end is closed before the command starts, so its
//! first write fails every time, whatever the command prints and however fast.

use std::process::{Command, Stdio};

const DATASET: &str = "tests/fixtures/lerobot_datasets/image";

fn run_into_closed_pipe(args: &[&str]) {
    let (reader, writer) = std::io::pipe().expect("pipe");
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_pact"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .expect("run pact");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("panicked"),
        "pact {}: panic report on stderr:\n{stderr}",
        args.join(" ")
    );
    assert_eq!(
        out.status.code(),
        Some(141),
        "pact {}: {:?}\n{stderr}",
        args.join(" "),
        out.status
    );
}

#[test]
fn closed_stdout_ends_each_command_quietly() {
    let models = tempfile::tempdir().unwrap();
    let models = models.path().to_str().unwrap().to_string();
    for args in [
        vec!["dataset", "info", DATASET, "--json"],
        vec!["dataset", "info", DATASET],
        vec!["dataset", "validate", DATASET],
        vec!["models", "--json", "--root", &models],
        vec!["models", "--root", &models],
        vec!["ports", "--port", "/dev/does-not-exist"],
        vec!["emulate", "--bus", "feetech", "--ids", "1-6"],
        vec![
            "sim", "--task", "feeding", "--seed", "1000", "--expert", "--json",
        ],
    ] {
        run_into_closed_pipe(&args);
    }
}
