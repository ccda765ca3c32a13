//! Ctrl-C during `pact record` exits 130 (not 0) and says what was kept.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use common::cli::short_sim_session;

#[test]
fn sigint_during_record_exits_130_saying_what_was_kept() {
    let dir = tempfile::tempdir().unwrap();
    let s = short_sim_session(dir.path());
    let root = dir.path().join("ds");
    let mut child = Command::new(env!("CARGO_BIN_EXE_pact"))
        .args([
            "record",
            "--session",
            s.to_str().unwrap(),
            "--episodes",
            "100000",
        ])
        .args(["--root", root.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Each committed episode is a line on stdout; wait for the first.
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let first = lines.next().unwrap().unwrap();
    assert!(first.starts_with("saved episode 0"), "{first}");
    // SAFETY: kill(2) on our own child's pid, which has not been waited for yet.
    assert_eq!(
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) },
        0
    );
    // Keep reading stdout (a closed pipe would end the command another way).
    let out: Vec<String> = lines.map_while(Result::ok).collect();
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(
        err.contains(
            "interrupted by SIGINT: recording stopped; the episodes finished before it are saved"
        ),
        "{err}"
    );
    assert!(
        out.iter().all(|l| l.starts_with("saved episode")),
        "{out:?}"
    );
}
