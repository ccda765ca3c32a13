//! LeRobotDataset v3.0 writer/reader/validator: round trips (image and video), appending,
//! compatibility checks, crash leftovers, bad input and the `pact dataset` CLI.

#[path = "common/ffmpeg.rs"]
mod ffmpeg;

use std::path::Path;
use std::process::Command;
use std::sync::Arc;

use pact::camera::Frame;
use pact::dataset::{
    validate, DatasetReader, DatasetSpec, DatasetWriter, EpisodeSink, FrameRecord,
};

fn spec(video: bool) -> DatasetSpec {
    DatasetSpec {
        fps: 30,
        robot_type: "so101_follower".into(),
        joint_names: [
            "shoulder_pan",
            "shoulder_lift",
            "elbow_flex",
            "wrist_flex",
            "wrist_roll",
            "gripper",
        ]
        .iter()
        .map(|j| format!("{j}.pos"))
        .collect(),
        cameras: vec![("top".into(), 24, 32), ("wrist".into(), 16, 20)],
        video,
        record_stage: true,
    }
}

fn image(ep: usize, i: usize, cam: usize, h: u32, w: u32) -> Frame {
    // smooth content so lossy video stays close to the source
    let mut rgb = Vec::with_capacity((h * w * 3) as usize);
    for y in 0..h {
        for x in 0..w {
            rgb.push((x * 255 / w) as u8);
            rgb.push((y * 255 / h) as u8);
            rgb.push(((ep * 40 + i * 3 + cam * 70) % 256) as u8);
        }
    }
    Frame {
        width: w,
        height: h,
        rgb: Arc::new(rgb),
        captured_at: i as f64 / 30.0,
        seq: i as u64,
    }
}

fn frame(spec: &DatasetSpec, ep: usize, i: usize) -> FrameRecord {
    let v = |k: f32| {
        (0..6)
            .map(|j| ep as f32 * 10.0 + i as f32 + j as f32 * 0.5 + k)
            .collect::<Vec<f32>>()
    };
    FrameRecord {
        state: v(0.0),
        action: v(0.25),
        leader_action: v(0.5),
        images: spec
            .cameras
            .iter()
            .enumerate()
            .map(|(c, (n, h, w))| (n.clone(), image(ep, i, c, *h, *w)))
            .collect(),
        wall_time: 1.7e9 + i as f64 * 0.0333,
        stage: Some(i / 4),
    }
}

fn record(w: &mut DatasetWriter, spec: &DatasetSpec, ep: usize, len: usize, task: &str) -> usize {
    w.begin_episode(task).unwrap();
    for i in 0..len {
        w.push_frame(frame(spec, ep, i)).unwrap();
    }
    w.save_episode().unwrap()
}

fn assert_valid(root: &Path) {
    let v = validate(root);
    assert!(
        v.is_empty(),
        "violations:\n{}",
        v.iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join("\n")
    );
}

#[test]
fn image_dataset_round_trips_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let s = spec(false);
    let mut w = DatasetWriter::create(&root, "local/test", s.clone()).unwrap();
    assert_eq!(record(&mut w, &s, 0, 9, "feed the patient"), 0);
    assert_eq!(record(&mut w, &s, 1, 5, "wipe the spill"), 1);
    assert_eq!(record(&mut w, &s, 2, 3, "feed the patient"), 2);
    w.finish().unwrap();
    assert_eq!(w.totals(), (3, 17));
    drop(w);
    assert_valid(&root);
    assert!(!root.join(".pact-staging").exists());

    let r = DatasetReader::open(&root).unwrap();
    assert_eq!((r.num_episodes(), r.num_frames(), r.fps()), (3, 17, 30));
    assert_eq!(r.tasks(), ["feed the patient", "wipe the spill"]);
    assert_eq!(r.cameras(), ["top", "wrist"]);
    let e = r.load_episode(1).unwrap();
    assert_eq!(e.len(), 5);
    assert_eq!(e.task, "wipe the spill");
    assert_eq!(e.states[3], frame(&s, 1, 3).state);
    assert_eq!(e.actions[4], frame(&s, 1, 4).action);
    assert_eq!(e.frame_index, [0, 1, 2, 3, 4]);
    assert!((e.timestamps[3] - 0.1).abs() < 1e-6);
    assert_eq!(e.stages, Some(vec![0, 0, 0, 0, 1]));
    assert_eq!(e.images[0].0, "top");
    assert_eq!(
        e.images[0].1[2].rgb,
        image(1, 2, 0, 24, 32).rgb,
        "PNG is lossless"
    );
    assert_eq!(e.images[1].1[4].rgb, image(1, 4, 1, 16, 20).rgb);
    assert_eq!(r.load_episode(2).unwrap().task, "feed the patient");
    assert!(r
        .load_episode(3)
        .unwrap_err()
        .to_string()
        .contains("does not exist"));

    // info.json as LeRobot expects it
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("meta/info.json")).unwrap())
            .unwrap();
    assert_eq!(info["codebase_version"], "v3.0");
    assert_eq!(info["total_episodes"], 3);
    assert_eq!(info["total_frames"], 17);
    assert_eq!(info["splits"]["train"], "0:3");
    assert_eq!(info["video_path"], serde_json::Value::Null);
    assert_eq!(
        info["features"]["observation.images.top"]["shape"],
        serde_json::json!([24, 32, 3])
    );
    assert_eq!(info["features"]["action"]["names"][0], "shoulder_pan.pos");
    assert_eq!(info["features"]["observation.stage"]["dtype"], "int64");
    // global stats: action min is episode 0 frame 0 joint 0 + 0.25
    let st: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("meta/stats.json")).unwrap())
            .unwrap();
    assert_eq!(st["action"]["min"][0], 0.25);
    assert_eq!(st["action"]["count"], serde_json::json!([17]));
    assert_eq!(st["index"]["max"], serde_json::json!([16.0]));
    assert_eq!(
        st["observation.images.top"]["max"]
            .as_array()
            .unwrap()
            .len(),
        3
    );
    // one closed parquet per episode
    for k in 0..3 {
        assert!(root
            .join(format!("data/chunk-000/file-{k:03}.parquet"))
            .exists());
        assert!(root
            .join(format!("meta/episodes/chunk-000/file-{k:03}.parquet"))
            .exists());
    }
}

#[test]
fn video_dataset_round_trips_through_ffmpeg() {
    if !ffmpeg::required("video_dataset_round_trips_through_ffmpeg") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut s = spec(true);
    // top uses LeRobot's libsvtav1 (>= 64 px), wrist the libx264 fallback for small frames
    s.cameras[0] = ("top".into(), 64, 80);
    let mut w = DatasetWriter::create(&root, "local/video", s.clone()).unwrap();
    record(&mut w, &s, 0, 6, "fetch the medicine");
    record(&mut w, &s, 1, 4, "fetch the medicine");
    w.finish().unwrap();
    drop(w);
    assert_valid(&root);
    assert!(root
        .join("videos/observation.images.top/chunk-000/file-001.mp4")
        .exists());
    let r = DatasetReader::open(&root).unwrap();
    let e = r.load_episode(1).unwrap();
    assert_eq!(e.images.len(), 2);
    assert_eq!(e.images[0].1.len(), 4);
    for (cam, (h, w)) in [(0usize, (64u32, 80u32)), (1, (16, 20))] {
        for k in [0usize, 3] {
            let (got, want) = (&e.images[cam].1[k].rgb, image(1, k, cam, h, w).rgb);
            assert_eq!(got.len(), want.len());
            let mad: f64 = got
                .iter()
                .zip(want.iter())
                .map(|(a, b)| (*a as f64 - *b as f64).abs())
                .sum::<f64>()
                / got.len() as f64;
            assert!(
                mad < 12.0,
                "camera {cam} frame {k} too far from the source: mean abs diff {mad}"
            );
        }
    }
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("meta/info.json")).unwrap())
            .unwrap();
    assert_eq!(info["features"]["observation.images.top"]["dtype"], "video");
    assert_eq!(
        info["features"]["observation.images.top"]["info"]["video.height"],
        64
    );
    assert_eq!(
        info["features"]["observation.images.top"]["info"]["video.codec"],
        "av1"
    );
    assert_eq!(
        info["features"]["observation.images.wrist"]["info"]["video.codec"],
        "h264"
    );
    assert!(info["video_path"].as_str().unwrap().contains("{video_key}"));
}

#[test]
fn reopening_appends_after_a_compatibility_check() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let s = spec(false);
    {
        let mut w = DatasetWriter::create(&root, "local/a", s.clone()).unwrap();
        record(&mut w, &s, 0, 4, "feed");
        w.finish().unwrap();
    }
    assert!(DatasetWriter::create(&root, "local/a", s.clone())
        .err()
        .unwrap()
        .to_string()
        .contains("already exists"));
    {
        let mut w = DatasetWriter::open_or_create(&root, "local/a", s.clone()).unwrap();
        assert!(w.recovery_log().is_empty());
        assert_eq!(w.totals(), (1, 4));
        assert_eq!(record(&mut w, &s, 1, 3, "wipe"), 1);
        w.finish().unwrap();
    }
    assert_valid(&root);
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!((r.num_episodes(), r.num_frames()), (2, 7));
    assert_eq!(r.episodes()[1].dataset_from_index, 4);
    assert_eq!(r.load_episode(1).unwrap().states[0], frame(&s, 1, 0).state);

    // incompatible sessions are refused and nothing changes
    let before = snapshot(&root);
    let mut other = s.clone();
    other.fps = 60;
    let e = DatasetWriter::open_or_create(&root, "local/a", other)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("fps is 30") && e.contains(root.to_str().unwrap()),
        "{e}"
    );
    let mut other = s.clone();
    other.joint_names.pop();
    assert!(DatasetWriter::open_or_create(&root, "local/a", other).is_err());
    let mut other = s.clone();
    other.robot_type = "koch_follower".into();
    assert!(DatasetWriter::open_or_create(&root, "local/a", other)
        .err()
        .unwrap()
        .to_string()
        .contains("robot_type"));
    assert_eq!(
        snapshot(&root),
        before,
        "a refused open must not modify the dataset"
    );
}

fn snapshot(root: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    fn walk(d: &Path, out: &mut Vec<(String, Vec<u8>)>) {
        for e in std::fs::read_dir(d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, out)
            } else {
                out.push((p.display().to_string(), std::fs::read(&p).unwrap()));
            }
        }
    }
    walk(root, &mut out);
    out.sort();
    out
}

#[test]
fn discarded_and_empty_episodes_leave_no_trace() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let s = spec(false);
    let mut w = DatasetWriter::create(&root, "local/d", s.clone()).unwrap();
    w.begin_episode("feed").unwrap();
    for i in 0..5 {
        w.push_frame(frame(&s, 0, i)).unwrap();
    }
    w.discard_episode().unwrap();
    w.begin_episode("feed").unwrap();
    assert!(w
        .save_episode()
        .unwrap_err()
        .to_string()
        .contains("no frames"));
    assert_eq!(record(&mut w, &s, 0, 2, "feed"), 0);
    // wrong frame shapes are refused with a message
    w.begin_episode("feed").unwrap();
    let mut f = frame(&s, 0, 0);
    f.action.pop();
    assert!(w
        .push_frame(f)
        .unwrap_err()
        .to_string()
        .contains("6 joints"));
    let mut f = frame(&s, 0, 0);
    f.images.pop();
    assert!(w.push_frame(f).unwrap_err().to_string().contains("cameras"));
    w.finish().unwrap();
    drop(w);
    assert_valid(&root);
    assert_eq!(DatasetReader::open(&root).unwrap().num_episodes(), 1);
    assert!(!root.join(".pact-staging").exists());
}

#[test]
fn leftovers_of_a_crash_are_cleaned_on_open() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let s = spec(false);
    {
        let mut w = DatasetWriter::create(&root, "local/c", s.clone()).unwrap();
        record(&mut w, &s, 0, 4, "feed");
        record(&mut w, &s, 1, 4, "wipe");
        w.finish().unwrap();
    }
    // a crash after writing episode 2's data, episodes file and a new task but before info.json
    let info_before = std::fs::read(root.join("meta/info.json")).unwrap();
    {
        let mut w = DatasetWriter::open_or_create(&root, "local/c", s.clone()).unwrap();
        record(&mut w, &s, 2, 4, "a brand new task");
        w.finish().unwrap();
    }
    std::fs::write(root.join("meta/info.json"), info_before).unwrap();
    std::fs::create_dir_all(root.join(".pact-staging/episode-000009/top")).unwrap();
    std::fs::write(
        root.join(".pact-staging/episode-000009/top/frame-000000.png"),
        b"x",
    )
    .unwrap();
    std::fs::write(root.join("meta/stats.json.pact-tmp"), b"{").unwrap();
    assert!(
        !validate(&root).is_empty(),
        "the crashed state must be reported"
    );

    let w = DatasetWriter::open_or_create(&root, "local/c", s.clone()).unwrap();
    let log = w.recovery_log().join("\n");
    assert!(
        log.contains("file-002.parquet")
            && log.contains("a brand new task")
            && log.contains("stats.json"),
        "{log}"
    );
    assert_eq!(w.totals(), (2, 8));
    drop(w);
    assert_valid(&root);
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!(r.tasks(), ["feed", "wipe"]);
    let st: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("meta/stats.json")).unwrap())
            .unwrap();
    assert_eq!(st["action"]["count"], serde_json::json!([8]));
}

#[test]
fn info_json_ahead_of_the_episodes_is_refused_then_rolled_back_by_repair() {
    // LeRobot's own crash mode: info.json counts episodes whose metadata never reached disk
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let s = spec(false);
    {
        let mut w = DatasetWriter::create(&root, "local/c", s.clone()).unwrap();
        for k in 0..3 {
            record(&mut w, &s, k, 3, "feed");
        }
    }
    std::fs::remove_file(root.join("meta/episodes/chunk-000/file-002.parquet")).unwrap();
    let e = DatasetReader::open(&root).unwrap_err().to_string();
    assert!(
        e.contains("info.json") && e.contains("counts 3 episode(s) but meta/episodes holds 2"),
        "{e}"
    );
    assert!(e.contains("pact dataset repair"), "{e}");
    // a saved episode is never dropped silently: reopening refuses, repair says what it drops
    let e = DatasetWriter::open_or_create(&root, "local/c", s.clone())
        .err()
        .expect("reopening must refuse a dataset missing a counted episode")
        .to_string();
    assert!(
        e.contains("counts 3 episode(s) but meta/episodes holds 2")
            && e.contains("keeps the 2 intact episode(s) (6 frames) and drops 1"),
        "{e}"
    );
    let report = pact::dataset::writer::repair(&root).unwrap();
    assert_eq!(report.dropped_episodes, vec![2]);
    assert!(report.to_string().contains("file-002.parquet"), "{report}");
    let w = DatasetWriter::open_or_create(&root, "local/c", s).unwrap();
    assert_eq!(w.totals(), (2, 6));
    drop(w);
    assert_valid(&root);
}

fn pact(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_pact"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

fn small_dataset(root: &Path) {
    let s = spec(false);
    let mut w = DatasetWriter::create(root, "local/cli", s.clone()).unwrap();
    record(&mut w, &s, 0, 4, "feed");
    record(&mut w, &s, 1, 2, "feed");
    w.finish().unwrap();
}

#[test]
fn cli_info_and_validate() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    small_dataset(&root);
    let r = root.to_str().unwrap();
    let (ok, out, _) = pact(&["dataset", "info", r]);
    assert!(ok);
    assert!(
        out.contains("episodes  2") && out.contains("frames    6") && out.contains("fps       30"),
        "{out}"
    );
    assert!(
        out.contains("observation.images.top") && out.contains("[24, 32, 3]"),
        "{out}"
    );
    assert!(out.contains("[0] feed"), "{out}");
    let (ok, out, _) = pact(&["dataset", "info", r, "--json"]);
    assert!(ok);
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(j["episodes"], 2);
    assert_eq!(j["frames"], 6);
    assert_eq!(j["episode_lengths"], serde_json::json!([4, 2]));
    assert!((j["duration_s"].as_f64().unwrap() - 0.2).abs() < 1e-9);
    let (ok, out, _) = pact(&["dataset", "validate", r]);
    assert!(ok, "{out}");
    // break it: an undeclared column is what LeRobot chokes on -> one line, non-zero exit
    let mut info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("meta/info.json")).unwrap())
            .unwrap();
    info["features"]
        .as_object_mut()
        .unwrap()
        .remove("wall_time");
    std::fs::write(
        root.join("meta/info.json"),
        serde_json::to_string(&info).unwrap(),
    )
    .unwrap();
    let (ok, out, err) = pact(&["dataset", "validate", r]);
    assert!(!ok);
    assert!(
        out.contains("data/chunk-000/file-000.parquet: column `wall_time` is not declared"),
        "{out}"
    );
    assert!(err.contains("violation"), "{err}");
}

#[test]
fn bad_input_gives_one_clear_message_and_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    small_dataset(&root);
    let r = root.to_str().unwrap();

    // truncated data parquet
    let data = root.join("data/chunk-000/file-001.parquet");
    let bytes = std::fs::read(&data).unwrap();
    std::fs::write(&data, &bytes[..bytes.len() / 2]).unwrap();
    let reader = DatasetReader::open(&root).unwrap();
    let e = reader.load_episode(1).unwrap_err().to_string();
    assert!(
        e.contains("file-001.parquet") && e.contains("truncated"),
        "{e}"
    );
    assert!(validate(&root)
        .iter()
        .any(|v| v.file == "data/chunk-000/file-001.parquet"));
    let before = snapshot(&root);
    let e = DatasetWriter::open_or_create(&root, "x", spec(false))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("file-001.parquet"), "{e}");
    assert_eq!(snapshot(&root), before, "nothing overwritten");
    std::fs::write(&data, &bytes).unwrap();

    // missing meta file
    let tasks = root.join("meta/tasks.parquet");
    let tb = std::fs::read(&tasks).unwrap();
    std::fs::remove_file(&tasks).unwrap();
    let (ok, _, err) = pact(&["dataset", "info", r]);
    assert!(
        !ok && err.contains("meta/tasks.parquet") && err.contains("missing"),
        "{err}"
    );
    std::fs::write(&tasks, tb).unwrap();

    // newer format
    let ip = root.join("meta/info.json");
    let orig = std::fs::read_to_string(&ip).unwrap();
    std::fs::write(&ip, orig.replace("\"v3.0\"", "\"v4.0\"")).unwrap();
    let (ok, _, err) = pact(&["dataset", "info", r]);
    assert!(
        !ok && err.contains("meta/info.json") && err.contains("newer"),
        "{err}"
    );
    let (ok, out, _) = pact(&["dataset", "validate", r]);
    assert!(
        !ok && out.contains("meta/info.json: codebase_version v4.0 is newer"),
        "{out}"
    );
    let before = snapshot(&root);
    assert!(DatasetWriter::open_or_create(&root, "x", spec(false)).is_err());
    assert_eq!(snapshot(&root), before);
    std::fs::write(&ip, &orig).unwrap();

    // not a dataset at all
    let (ok, _, err) = pact(&["dataset", "info", dir.path().to_str().unwrap()]);
    assert!(!ok && err.contains("not a LeRobot dataset"), "{err}");
    assert_valid(&root);
}
