//! `pact replay` off a terminal prints a progress line every 10 % of the episode, and Ctrl-C
//! exits 130 saying where the replay stopped.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

/// A session of 2 s sim episodes; `realtime` paces the replay at the recorded fps.
fn session(dir: &Path, name: &str, realtime: bool) -> String {
    let mut text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/sessions/sim-feeding.toml"
    ))
    .unwrap()
    .replace("episode_time_s = 30.0", "episode_time_s = 2.0");
    if !realtime {
        text = text.replace("realtime = true", "realtime = false");
    }
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}

fn recorded(dir: &Path) -> String {
    let root = dir.join("ds");
    let o = Command::new(env!("CARGO_BIN_EXE_pact"))
        .args(["record", "--session", &session(dir, "rec.toml", false)])
        .args(["--episodes", "1", "--root", root.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    root.to_str().unwrap().to_string()
}

fn replay(dir: &Path, root: &str) -> std::process::Child {
    replay_paced(dir, root, true)
}

fn replay_paced(dir: &Path, root: &str, realtime: bool) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_pact"))
        .args(["replay", "--root", root, "--episode", "0"])
        .args(["--session", &session(dir, "play.toml", realtime)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

#[test]
fn replay_off_a_terminal_prints_progress_every_tenth() {
    let dir = tempfile::tempdir().unwrap();
    let root = recorded(dir.path());
    let o = replay(dir.path(), &root).wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let pcts: Vec<usize> = err
        .lines()
        .filter_map(|l| l.strip_prefix("replay: frame "))
        .map(|l| {
            let (_, pct) = l.split_once('(').unwrap();
            pct.trim_end_matches(" %)").parse().unwrap()
        })
        .collect();
    // Polled, so a tenth may be skipped, but most are seen, in order.
    assert!(pcts.len() >= 5, "{err}");
    assert!(pcts.windows(2).all(|w| w[0] < w[1]), "{err}");
    assert!(err.contains(" of 60 ("), "{err}");
}

#[test]
fn sigint_during_replay_exits_130_saying_where_it_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let root = recorded(dir.path());
    let mut child = replay(dir.path(), &root);
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let first = lines.next().unwrap().unwrap();
    assert!(first.starts_with("replay: frame "), "{first}");
    // SAFETY: kill(2) on our own child's pid, which has not been waited for yet.
    assert_eq!(
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) },
        0
    );
    let err: String = lines.map_while(Result::ok).collect::<Vec<_>>().join("\n");
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "{err}");
    assert!(
        err.contains("replay of episode 0 interrupted by SIGINT at frame"),
        "{err}"
    );
}

/// An unpaced sim replays the episode faster than the command polls: it still ends.
#[test]
fn an_unpaced_replay_ends() {
    let dir = tempfile::tempdir().unwrap();
    let root = recorded(dir.path());
    let mut child = replay_paced(dir.path(), &root, false);
    let t0 = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > std::time::Duration::from_secs(60) {
            let _ = child.kill();
            panic!("an unpaced replay of a 2 s episode did not end within 60 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    let out = child.wait_with_output().unwrap();
    assert!(status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("replayed episode 0"));
}
