//! Crash safety: a writer child process (this test binary re-executed in "writer mode") is
//! SIGKILLed at random moments, again and again; after every kill the dataset reopens
//! consistent, validates, and every episode the child reported saved is intact; before the
//! first save there is no dataset at all.

#[path = "common/ffmpeg.rs"]
mod ffmpeg;

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pact::camera::Frame;
use pact::dataset::{
    validate, DatasetReader, DatasetSpec, DatasetWriter, EpisodeSink, FrameRecord,
};
use rand::{Rng, SeedableRng};

const ROOT_VAR: &str = "PACT_CRASH_CHILD_ROOT";
const VIDEO_VAR: &str = "PACT_CRASH_CHILD_VIDEO";

fn spec(video: bool) -> DatasetSpec {
    DatasetSpec {
        fps: 30,
        robot_type: "so101_follower".into(),
        joint_names: (0..6).map(|j| format!("j{j}.pos")).collect(),
        cameras: vec![("top".into(), 64, 64), ("wrist".into(), 16, 24)],
        video,
        record_stage: false,
    }
}

/// Length and content of episode `k` are a pure function of `k`.
fn episode_len(k: usize) -> usize {
    3 + (k * 7) % 11
}

fn frame(s: &DatasetSpec, k: usize, i: usize) -> FrameRecord {
    let v = |o: f32| {
        (0..6)
            .map(|j| k as f32 * 100.0 + i as f32 + j as f32 * 0.1 + o)
            .collect::<Vec<f32>>()
    };
    FrameRecord {
        state: v(0.0),
        action: v(0.5),
        leader_action: v(0.7),
        images: s
            .cameras
            .iter()
            .map(|(n, h, w)| {
                let px = (h * w * 3) as usize;
                let rgb: Vec<u8> = (0..px)
                    .map(|p| ((p / 3 + k * 13 + i) % 251) as u8)
                    .collect();
                (
                    n.clone(),
                    Frame {
                        width: *w,
                        height: *h,
                        rgb: Arc::new(rgb),
                        captured_at: 0.0,
                        seq: i as u64,
                    },
                )
            })
            .collect(),
        wall_time: k as f64 + i as f64 / 30.0,
        stage: None,
    }
}

/// Writer mode: record episodes until killed, reporting each one saved on stdout. Not a test
/// of its own: `kill_loop` runs it in a child process (`--ignored --exact crash_writer_child`)
/// with `PACT_CRASH_CHILD_ROOT` set; run any other way it fails rather than pass vacuously.
#[test]
#[ignore = "child process of the sigkill_* crash tests, run by kill_loop with --ignored --exact"]
fn crash_writer_child() {
    let root = std::env::var_os(ROOT_VAR).unwrap_or_else(|| {
        panic!(
            "crash_writer_child is the writer child of the sigkill_* tests in this file and runs \
             only as their child process ({ROOT_VAR} unset): run those tests instead"
        )
    });
    let s = spec(std::env::var_os(VIDEO_VAR).is_some());
    let mut w =
        DatasetWriter::open_or_create(Path::new(&root), "local/crash", s.clone()).expect("open");
    let mut out = std::io::stdout();
    // On a line of its own: the test harness has already printed "test … " without one.
    writeln!(out, "\nready").ok();
    out.flush().ok();
    loop {
        let k = w.totals().0;
        w.begin_episode(if k.is_multiple_of(3) { "feed" } else { "wipe" })
            .expect("begin");
        for i in 0..episode_len(k) {
            w.push_frame(frame(&s, k, i)).expect("push");
        }
        let saved = w.save_episode().expect("save");
        writeln!(out, "saved {saved}").ok();
        out.flush().ok();
    }
}

fn check_intact(root: &Path, s: &DatasetSpec, reported: usize) -> usize {
    // reopening recovers; then the dataset must be valid as it stands
    // A video writer killed while it was starting an ffmpeg child can leave that child
    // between fork and exec, sharing the lock until its exec closes it: the lock must come
    // free within moments, not stay held.
    let t0 = std::time::Instant::now();
    let w = loop {
        match DatasetWriter::open_or_create(root, "local/crash", s.clone()) {
            Err(pact::dataset::DatasetError::Locked { .. })
                if t0.elapsed() < Duration::from_secs(5) =>
            {
                std::thread::sleep(Duration::from_millis(50))
            }
            other => break other.expect("reopen after kill"),
        }
    };
    drop(w);
    let v = validate(root);
    if !root.join("meta/info.json").exists() {
        // killed before its first save: a dataset exists only once an episode is saved
        assert_eq!(
            reported, 0,
            "{reported} episodes were reported saved but no dataset exists"
        );
        assert!(
            v.iter()
                .any(|x| x.message.contains("not a LeRobot dataset")),
            "{v:?}"
        );
        return 0;
    }
    assert!(
        v.is_empty(),
        "invalid after kill:\n{}",
        v.iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join("\n")
    );
    let r = DatasetReader::open(root).unwrap();
    let n = r.num_episodes();
    assert!(
        n >= reported,
        "{reported} episodes were reported saved but only {n} survived"
    );
    for k in 0..n {
        // decoding video is slow: frames of the newest episodes only, numbers of all
        let e = if s.video && k + 2 < n {
            r.load_episode_numeric(k)
        } else {
            r.load_episode(k)
        }
        .unwrap();
        assert_eq!(e.len(), episode_len(k), "episode {k} length");
        for i in [0, e.len() - 1] {
            let want = frame(s, k, i);
            assert_eq!(e.states[i], want.state, "episode {k} frame {i}");
            assert_eq!(e.actions[i], want.action);
            if !s.video {
                assert_eq!(
                    e.images[0].1[i].rgb, want.images[0].1.rgb,
                    "episode {k} frame {i} image"
                );
                assert_eq!(e.images[1].1[i].rgb, want.images[1].1.rgb);
            } else if k + 2 >= n {
                assert_eq!(e.images[0].1.len(), e.len());
                assert_eq!(e.images[1].1.len(), e.len());
            }
        }
        assert_eq!(e.task, if k % 3 == 0 { "feed" } else { "wipe" });
    }
    n
}

fn kill_loop(video: bool, rounds: usize) {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let s = spec(video);
    let seed: u64 = std::env::var("PACT_CRASH_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos() as u64
        });
    eprintln!("crash test seed {seed} (PACT_CRASH_SEED={seed} reproduces the kill times)");
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut total_reported = 0usize;
    // Each round kills the child at a random moment: a quarter of the rounds while it starts
    // and recovers (before it reports ready, within the start-up time seen so far), the rest
    // within `window` of its being ready: mid-episode or mid-save (video episodes take
    // longer: two ffmpeg children start per episode). Timing from "ready" keeps the kills
    // where the writing happens however slow the machine's start-up is; on a slow machine the
    // window doubles after each such round that saw no episode saved.
    let mut window_ms: u64 = if video { 2000 } else { 400 };
    let mut startup = Duration::from_millis(100);
    for round in 0..rounds {
        let mut cmd = Command::new(std::env::current_exe().unwrap());
        cmd.args([
            "--ignored",
            "--exact",
            "crash_writer_child",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(ROOT_VAR, &root)
        .stdout(Stdio::piped())
        .stderr(Stdio::null());
        if video {
            cmd.env(VIDEO_VAR, "1");
        }
        let t0 = Instant::now();
        let mut child = cmd.spawn().unwrap();
        let saved = Arc::new(Mutex::new(None::<usize>));
        let stdout = child.stdout.take().unwrap();
        let seen = saved.clone();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let reader = std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if line == "ready" {
                    ready_tx.send(()).ok();
                } else if let Some(k) = line.strip_prefix("saved ").and_then(|k| k.parse().ok()) {
                    *seen.lock().unwrap() = Some(k);
                }
            }
        });
        let early = rng.random_range(0..4) == 0;
        let when = if early {
            let at = rng.random_range(0..startup.as_millis().max(1) as u64);
            std::thread::sleep(Duration::from_millis(at));
            format!("{at} ms after the start")
        } else {
            if ready_rx.recv_timeout(Duration::from_secs(120)).is_err() {
                child.kill().ok(); // it writes forever: never leave it behind
                panic!("the writer child never reported ready");
            }
            startup = startup.max(t0.elapsed());
            let at = rng.random_range(0..window_ms);
            std::thread::sleep(Duration::from_millis(at));
            format!("{at} ms after ready")
        };
        child.kill().unwrap(); // SIGKILL
        child.wait().unwrap();
        reader.join().unwrap();
        let saved_one = saved.lock().unwrap().is_some();
        if !early && !saved_one {
            window_ms = (window_ms * 2).min(8_000);
        }
        let reported = saved.lock().unwrap().map_or(total_reported, |k| k + 1);
        total_reported = total_reported.max(reported);
        let n = check_intact(&root, &s, total_reported);
        eprintln!(
            "round {round}: killed {when}, {n} episode(s) intact (reported {total_reported})"
        );
        total_reported = n;
    }
    assert!(
        total_reported >= 3,
        "the child barely wrote anything ({total_reported} episodes)"
    );
}

#[test]
fn sigkill_during_image_recording_never_loses_saved_episodes() {
    kill_loop(false, 12);
}

#[test]
fn sigkill_during_video_recording_never_loses_saved_episodes() {
    if !ffmpeg::required("sigkill_during_video_recording_never_loses_saved_episodes") {
        return;
    }
    kill_loop(true, 10);
}
