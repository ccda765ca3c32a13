//! The writer lock: a second writer of a dataset root is refused at once with the holder's
//! pid, command and start time, from the library and from the CLI; a SIGKILLed holder leaves
//! no stale lock.

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use pact::dataset::{DatasetError, DatasetSpec, DatasetWriter, EpisodeSink, FrameRecord};

const HOLDER_VAR: &str = "PACT_LOCK_CHILD_ROOT";

fn spec() -> DatasetSpec {
    DatasetSpec {
        fps: 30,
        robot_type: "so101_follower".into(),
        joint_names: (0..6).map(|j| format!("j{j}.pos")).collect(),
        cameras: Vec::new(),
        video: false,
        record_stage: false,
    }
}

fn frame(i: usize) -> FrameRecord {
    FrameRecord {
        state: vec![i as f32; 6],
        action: vec![i as f32 + 0.5; 6],
        leader_action: vec![i as f32; 6],
        images: Vec::new(),
        wall_time: i as f64,
        stage: None,
    }
}

fn save_one(w: &mut DatasetWriter) {
    w.begin_episode("feed").unwrap();
    for i in 0..3 {
        w.push_frame(frame(i)).unwrap();
    }
    w.save_episode().unwrap();
}

/// Holder mode: take the lock, say so, and wait to be killed.
#[test]
fn lock_holder_child() {
    let Some(root) = std::env::var_os(HOLDER_VAR) else {
        return; // only runs as the child of `a_killed_holder_leaves_no_stale_lock`
    };
    let _w = DatasetWriter::open_or_create(Path::new(&root), "local/lock", spec()).expect("open");
    let mut out = std::io::stdout();
    writeln!(out, "\nlocked").ok();
    out.flush().ok();
    std::thread::sleep(Duration::from_secs(120));
}

#[test]
fn a_second_writer_is_refused_with_the_holder_named() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut a = DatasetWriter::open_or_create(&root, "local/lock", spec()).unwrap();
    save_one(&mut a);
    let t = Instant::now();
    let e = DatasetWriter::open_or_create(&root, "local/lock", spec())
        .err()
        .expect("a second writer must be refused");
    assert!(t.elapsed() < Duration::from_secs(2), "refused at once");
    assert!(matches!(e, DatasetError::Locked { .. }), "{e}");
    let msg = e.to_string();
    let pid = format!("pid {}", std::process::id());
    assert!(
        msg.contains(&pid) && msg.contains("command `") && msg.contains("started 20"),
        "{msg}"
    );
    // `create` and `pact dataset repair` are writers too
    assert!(matches!(
        DatasetWriter::create(&dir.path().join("ds"), "x", spec()),
        Err(DatasetError::Locked { .. })
    ));
    let out = Command::new(env!("CARGO_BIN_EXE_pact"))
        .args(["dataset", "repair", root.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("another writer") && err.contains(&pid),
        "{err}"
    );
    // the first writer is unaffected and the lock is free once it is gone
    save_one(&mut a);
    drop(a);
    let b = DatasetWriter::open_or_create(&root, "local/lock", spec()).unwrap();
    assert_eq!(b.totals(), (2, 6));
}

#[test]
fn a_killed_holder_leaves_no_stale_lock() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "lock_holder_child",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(HOLDER_VAR, &root)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut locked = false;
    for line in BufReader::new(stdout).lines().map_while(Result::ok) {
        if line == "locked" {
            locked = true;
            break;
        }
    }
    if !locked {
        child.kill().ok();
        panic!("the holder child never took the lock");
    }
    let e = DatasetWriter::open_or_create(&root, "local/lock", spec())
        .err()
        .expect("the child holds the lock")
        .to_string();
    assert!(e.contains(&format!("pid {}", child.id())), "{e}");
    child.kill().unwrap(); // SIGKILL: no destructor runs, the lock file stays behind
    child.wait().unwrap();
    assert!(root.join(pact::dataset::lock::LOCK_FILE).exists());
    let mut w = DatasetWriter::open_or_create(&root, "local/lock", spec())
        .expect("the kernel released the dead holder's lock");
    save_one(&mut w);
    assert_eq!(w.totals(), (1, 3));
}
