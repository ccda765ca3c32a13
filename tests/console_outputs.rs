//! Issue K item 6 in the real console (on a pseudo-terminal, the simulated bench): every
//! output path is shown where it is written and printed at quit, and checkpoints are looked
//! for by the one rule `pact models` uses — the session's `[policy] search`, then `--models`.
//! The Models screen names the directories it searched, the Record screen the dataset it
//! saves to, the Run and Results screens the trials log; after `q` the terminal gets both paths.

mod common;

use std::io::Write;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use common::pty::Console;

/// A checkpoint directory: the config and weights of a committed LeRobot fixture.
fn checkpoint(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/act/env_post_te");
    for f in ["config.json", "model.safetensors"] {
        std::fs::copy(fixture.join(f), dir.join(f)).unwrap();
    }
}

#[test]
fn the_console_shows_where_it_writes_and_searches_as_pact_models_does() {
    let dir = tempfile::tempdir().unwrap();
    checkpoint(&dir.path().join("zoo").join("m1"));
    checkpoint(&dir.path().join("other").join("m2"));
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/sessions/sim-feeding.toml"
    ))
    .unwrap()
    .replace("search = [\"models\"]", "search = [\"zoo\"]");
    std::fs::write(dir.path().join("s.toml"), text).unwrap();

    let mut cmd = Command::new(env!("CARGO_BIN_EXE_pact"));
    cmd.args(["--session", "s.toml", "--models", "other"])
        .current_dir(dir.path());
    let mut console = Console::spawn(cmd, 120, 40);
    let t = Duration::from_secs(60);
    console.wait_for("the console to draw DISARMED", t, |c| {
        c.shown().contains("DISARMED")
    });

    console.keys.write_all(b"5").unwrap();
    console.wait_for("both checkpoints and the searched directories", t, |c| {
        let s = c.shown();
        s.contains("m1") && s.contains("m2") && s.contains("searched zoo, other")
    });
    console.keys.write_all(b"3").unwrap();
    console.wait_for("the recording's path", t, |c| {
        c.shown().contains("saving to data/sim-feeding")
    });
    console.keys.write_all(b"6").unwrap();
    console.wait_for("the trials log's path", t, |c| {
        c.shown()
            .contains("scores to data/sim-feeding.trials.jsonl")
    });

    console.keys.write_all(b"7").unwrap();
    console.wait_for("the trials log's path on Results", t, |c| {
        let s = c.shown();
        s.contains("Accuracy") && s.contains("scores to data/sim-feeding.trials.jsonl")
    });

    console.keys.write_all(b"q").unwrap();
    let started = Instant::now();
    let status = loop {
        if let Some(s) = console.child.as_mut().unwrap().try_wait().unwrap() {
            break s;
        }
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "q did not quit"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status:?}");
    // The drain thread reads what the console printed after restoring the terminal.
    console.wait_for("the outputs printed at quit", Duration::from_secs(5), |c| {
        let raw = c.raw();
        raw.contains("recordings: data/sim-feeding (0 episodes, 0 frames)")
            && raw.contains("scored trials (none yet): data/sim-feeding.trials.jsonl")
    });
    // Nothing was scored: no trials log anywhere, and none beside the session file.
    assert!(!dir.path().join("data/sim-feeding.trials.jsonl").exists());
    assert!(!dir.path().join("s.trials.jsonl").exists());
}
