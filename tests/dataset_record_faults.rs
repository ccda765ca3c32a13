//! A failed save is never reported as success: the recorder's event log and `pact record`'s
//! exit status give a true count ("saved 1 of 3 episodes; 2 lost: <reason>") when the
//! dataset folder disappears mid-run or the sink's save fails.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};

use common::*;
use pact::control::snapshot::{ArmedMode, Command as LoopCommand, SafetyState};
use pact::control::{ControlLoop, ControlOptions};
use pact::dataset::{DatasetError, DatasetSpec, DatasetWriter, EpisodeSink, FrameRecord};

fn mock_spec() -> DatasetSpec {
    DatasetSpec {
        fps: 30,
        robot_type: "so101_follower".into(),
        joint_names: pact::robot::JOINT_NAMES
            .iter()
            .map(|s| s.to_string())
            .collect(),
        cameras: vec![("top".into(), 4, 6), ("side".into(), 4, 6)],
        video: false,
        record_stage: false,
    }
}

/// Record `episodes` one-second episodes on the mock bench; `between` runs after every tick.
fn run_recording(
    sink: Box<dyn EpisodeSink>,
    episodes: usize,
    mut between: impl FnMut(&ControlLoop),
) -> Vec<String> {
    let st = shared();
    let mut s = session("");
    s.session.episodes = episodes;
    let opts = ControlOptions {
        sink: Some(sink),
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(bench(&st, true), s, opts).unwrap();
    lp.handle(LoopCommand::Arm(ArmedMode::Record));
    st.lock().unwrap().leader = [7.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    for _ in 0..(episodes * 60 + 100) {
        lp.tick();
        between(&lp);
        if lp.snapshot().safety == SafetyState::Disarmed {
            break;
        }
    }
    assert_eq!(lp.snapshot().safety, SafetyState::Disarmed);
    lp.snapshot()
        .events
        .iter()
        .map(|e| e.message.clone())
        .collect()
}

#[test]
fn the_folder_removed_mid_run_is_a_counted_loss_not_a_recreated_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let w = DatasetWriter::create(&root, "local/faults", mock_spec()).unwrap();
    let mut removed = false;
    let events = run_recording(Box::new(w), 3, |lp| {
        if !removed && lp.snapshot().episode.dataset_episodes == 1 {
            std::fs::remove_dir_all(&root).unwrap();
            removed = true;
        }
    });
    assert!(removed, "the first episode was never saved: {events:?}");
    let summary = events
        .iter()
        .find(|m| m.contains("saved 1 of 3 episodes; 2 lost:"))
        .unwrap_or_else(|| panic!("no true count in the event log: {events:?}"));
    assert!(summary.contains("removed or replaced"), "{summary}");
    assert!(
        !root.join("meta/info.json").exists(),
        "the writer must not rebuild a partial dataset in the removed folder"
    );
}

/// A sink whose `fail_at`-th save (0-based) and every later one fail.
struct FailingSink {
    saved: usize,
    fail_at: usize,
    frames: Arc<Mutex<usize>>,
}

impl EpisodeSink for FailingSink {
    fn begin_episode(&mut self, _task: &str) -> Result<(), DatasetError> {
        Ok(())
    }
    fn push_frame(&mut self, _frame: FrameRecord) -> Result<(), DatasetError> {
        *self.frames.lock().unwrap() += 1;
        Ok(())
    }
    fn save_episode(&mut self) -> Result<usize, DatasetError> {
        if self.saved >= self.fail_at {
            return Err(DatasetError::invalid(
                std::path::Path::new("injected"),
                "disk full (injected)",
            ));
        }
        self.saved += 1;
        Ok(self.saved - 1)
    }
    fn discard_episode(&mut self) -> Result<(), DatasetError> {
        Ok(())
    }
    fn totals(&self) -> (usize, usize) {
        (self.saved, 0)
    }
    fn finish(&mut self) -> Result<(), DatasetError> {
        Ok(())
    }
}

#[test]
fn an_injected_save_failure_stops_with_a_true_count() {
    let sink = FailingSink {
        saved: 0,
        fail_at: 2,
        frames: Arc::default(),
    };
    let events = run_recording(Box::new(sink), 5, |_| {});
    assert!(
        events
            .iter()
            .any(|m| m.contains("saved 2 of 5 episodes; 3 lost:")
                && m.contains("disk full (injected)")),
        "{events:?}"
    );
    assert!(
        !events.iter().any(|m| m.contains("saved episode 2")),
        "the failed episode must not be reported saved: {events:?}"
    );
}

/// A sim session with short episodes and small cameras, for the real `pact record`.
fn quick_session(dir: &std::path::Path, episodes: usize) -> std::path::PathBuf {
    let text = format!(
        "[session]\nname = \"quick\"\nbackend = \"sim\"\nfps = 30\nepisode_time_s = 0.5\nreset_time_s = 0.0\nepisodes = {episodes}\n\
         [sim]\ntask = \"feeding\"\nseed = 0\nrealtime = false\n\
         [[cameras]]\nname = \"top\"\nwidth = 32\nheight = 24\n\
         [[cameras]]\nname = \"side\"\nwidth = 32\nheight = 24\n\
         [safety]\nmax_relative_target = 10.0\narm_distance = 8.0\n\
         [dataset]\nroot = \"unused\"\nrepo_id = \"local/quick\"\n"
    );
    let p = dir.join("quick.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn pact_record_exits_non_zero_when_the_folder_is_removed_mid_run() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let session = quick_session(dir.path(), 10);
    let mut child = Command::new(env!("CARGO_BIN_EXE_pact"))
        .args(["--session", session.to_str().unwrap(), "record"])
        .args(["--root", root.to_str().unwrap()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = BufReader::new(child.stdout.take().unwrap());
    let mut saved_lines = 0;
    for line in stdout.lines().map_while(Result::ok) {
        if line.starts_with("saved episode ") {
            saved_lines += 1;
            if saved_lines == 1 {
                // Renamed away in one step, then deleted: a remove_dir_all racing the writer's
                // next file can fail with "directory not empty"; to the writer both are the
                // folder gone.
                let gone = dir.path().join("ds-removed");
                std::fs::rename(&root, &gone).unwrap();
                let _ = std::fs::remove_dir_all(&gone);
            }
        }
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "a lost episode must fail the run: {err}"
    );
    let want = format!(
        "saved {saved_lines} of 10 episodes; {} lost:",
        10 - saved_lines
    );
    assert!(err.contains(&want), "expected `{want}` in:\n{err}");
    // removed between saves the writer names it; removed during a save, the write fails
    assert!(
        err.contains("removed or replaced") || err.contains("No such file"),
        "{err}"
    );
    assert!(
        !root.join("meta/info.json").exists(),
        "no dataset may be committed in a removed folder"
    );
}

#[test]
fn pact_record_reports_what_reopening_repaired() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let session = quick_session(dir.path(), 1);
    let run = || {
        Command::new(env!("CARGO_BIN_EXE_pact"))
            .args(["--session", session.to_str().unwrap(), "record"])
            .args(["--root", root.to_str().unwrap()])
            .output()
            .unwrap()
    };
    let out = run();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("saved episode 0"));
    // leftovers of a killed save: a staged episode and a half-written file
    std::fs::create_dir_all(root.join(".pact-staging/episode-000001/top")).unwrap();
    std::fs::write(root.join("meta/stats.json.pact-tmp"), b"{").unwrap();
    let out = run();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("kept 1 episode(s)") && err.contains("stats.json.pact-tmp"),
        "{err}"
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("saved episode 1"));
}
