//! Failed demonstrations and per-episode deletion on a real v3.0 dataset (PNG cameras): a
//! failed demonstration is saved and tagged in info.json; deleting an episode renumbers the
//! later ones (data rows, images, episode table, stats, tags) into a dataset that validates,
//! reopens for appending and — when the LeRobot 0.4.4 venv is there — loads in LeRobot.
//! Crash safety: a deletion interrupted after its plan was committed is finished by the next
//! open for writing or by `pact dataset repair` (the reader refuses it meanwhile, naming the
//! repair); one interrupted before its plan leaves the dataset as it was.

#[path = "common/ffmpeg.rs"]
mod ffmpeg;

use std::path::Path;
use std::process::Command;
use std::sync::Arc;

use pact::camera::Frame;
use pact::dataset::delete::{self, DELETE_DIR};
use pact::dataset::{
    validate, writer, DatasetReader, DatasetSpec, DatasetWriter, EpisodeSink, FrameRecord,
};

fn spec() -> DatasetSpec {
    DatasetSpec {
        fps: 30,
        robot_type: "so101_follower".into(),
        joint_names: (0..6).map(|j| format!("j{j}.pos")).collect(),
        cameras: vec![("top".into(), 12, 16)],
        video: false,
        record_stage: false,
    }
}

fn video_spec() -> DatasetSpec {
    DatasetSpec {
        video: true,
        ..spec()
    }
}

fn frame(ep: usize, i: usize) -> FrameRecord {
    let v: Vec<f32> = (0..6)
        .map(|j| ep as f32 * 100.0 + i as f32 + j as f32 * 0.5)
        .collect();
    let rgb: Vec<u8> = (0..12 * 16 * 3)
        .map(|p| ((p + ep * 50 + i) % 256) as u8)
        .collect();
    FrameRecord {
        state: v.clone(),
        action: v.clone(),
        leader_action: v,
        images: vec![(
            "top".into(),
            Frame {
                width: 16,
                height: 12,
                rgb: Arc::new(rgb),
                captured_at: i as f64 / 30.0,
                seq: i as u64,
            },
        )],
        wall_time: 1.7e9 + i as f64,
        stage: None,
    }
}

/// Episodes of `lens[k]` frames; those in `failed` saved as failed demonstrations.
fn dataset(root: &Path, lens: &[usize], failed: &[usize]) {
    dataset_with(root, spec(), lens, failed)
}

fn dataset_with(root: &Path, spec: DatasetSpec, lens: &[usize], failed: &[usize]) {
    let mut w = DatasetWriter::open_or_create(root, "local/test", spec).unwrap();
    for (ep, &n) in lens.iter().enumerate() {
        w.begin_episode("feed the patient").unwrap();
        for i in 0..n {
            w.push_frame(frame(ep, i)).unwrap();
        }
        let k = if failed.contains(&ep) {
            w.save_failed_episode().unwrap()
        } else {
            w.save_episode().unwrap()
        };
        assert_eq!(k, ep);
    }
    w.finish().unwrap();
}

fn assert_valid(root: &Path) {
    let v = validate(root);
    assert!(
        v.is_empty(),
        "{}",
        v.iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join("\n")
    );
}

/// Episode `k` of the reader holds the frames recorded as episode `was`.
fn assert_holds(r: &DatasetReader, k: usize, was: usize, len: usize) {
    let e = r.load_episode(k).unwrap();
    assert_eq!(e.episode_index, k);
    assert_eq!(e.len(), len, "episode {k}");
    for i in [0, len - 1] {
        let f = frame(was, i);
        assert_eq!(e.states[i], f.state, "episode {k} frame {i}");
        assert_eq!(
            e.images[0].1[i].rgb, f.images[0].1.rgb,
            "episode {k} image {i}"
        );
    }
}

fn lerobot_loads(root: &Path, episodes: usize, frames: usize) {
    let py = Path::new("/work/venv/bin/python");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/interop/load_with_lerobot.py");
    if !py.exists() {
        eprintln!("skipping the LeRobot load: {} not found", py.display());
        return;
    }
    let out = Command::new(py)
        .arg(&script)
        .arg(root)
        .args([
            "--episodes",
            &episodes.to_string(),
            "--frames",
            &frames.to_string(),
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "LeRobot 0.4.4 must load it:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn failed_demonstrations_are_kept_tagged_and_a_deletion_renumbers_the_rest() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    dataset(&root, &[5, 6, 7, 8], &[1, 3]);
    assert_valid(&root);
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!(r.failed_episodes(), vec![1, 3]);
    assert_eq!(
        r.num_episodes(),
        4,
        "failed demonstrations stay in the dataset"
    );
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("meta/info.json")).unwrap())
            .unwrap();
    assert_eq!(info["failed_episodes"], serde_json::json!([1, 3]));
    lerobot_loads(&root, 4, 26);

    let d = delete::delete_episode(&root, 1).unwrap();
    assert_eq!(
        (
            d.episode,
            d.frames,
            d.failed,
            d.renumbered,
            d.episodes_left,
            d.frames_left
        ),
        (1, 6, true, 2, 3, 20)
    );
    assert!(!root.join(DELETE_DIR).exists());
    assert_valid(&root);
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!((r.num_episodes(), r.num_frames()), (3, 20));
    assert_eq!(
        r.failed_episodes(),
        vec![2],
        "episode 3 moved down to 2, still tagged"
    );
    assert_holds(&r, 0, 0, 5);
    assert_holds(&r, 1, 2, 7);
    assert_holds(&r, 2, 3, 8);
    let e = &r.episodes()[1];
    assert_eq!((e.dataset_from_index, e.dataset_to_index), (5, 12));
    lerobot_loads(&root, 3, 20);

    // appending goes on after the renumbered episodes
    let mut w = DatasetWriter::open_or_create(&root, "local/test", spec()).unwrap();
    assert_eq!(w.totals(), (3, 20));
    assert_eq!(w.episode_list().iter().filter(|e| e.failed).count(), 1);
    w.begin_episode("feed the patient").unwrap();
    for i in 0..4 {
        w.push_frame(frame(9, i)).unwrap();
    }
    assert_eq!(w.save_episode().unwrap(), 3);
    // and the writer deletes through the lock it holds
    let d = w.delete_episode(0).unwrap();
    assert_eq!((d.episodes_left, d.frames_left), (3, 19));
    assert_eq!(
        w.episode_list()
            .iter()
            .map(|e| (e.frames, e.failed))
            .collect::<Vec<_>>(),
        vec![(7, false), (8, true), (4, false)]
    );
    drop(w);
    assert_valid(&root);
    let r = DatasetReader::open(&root).unwrap();
    assert_holds(&r, 2, 9, 4);
}

#[test]
fn an_interrupted_deletion_is_finished_or_undone_never_half_done() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    dataset(&root, &[4, 5, 6], &[2]);

    // killed before the plan: staged files only, the dataset is as it was
    delete::plan_deletion(&root, 0).unwrap();
    std::fs::remove_file(root.join(DELETE_DIR).join("plan.json")).unwrap();
    let w = DatasetWriter::open_or_create(&root, "local/test", spec()).unwrap();
    assert!(
        w.recovery_log()
            .iter()
            .any(|l| l.contains("before it changed anything")),
        "{:?}",
        w.recovery_log()
    );
    drop(w);
    assert!(!root.join(DELETE_DIR).exists());
    assert_eq!(DatasetReader::open(&root).unwrap().num_episodes(), 3);
    assert_valid(&root);

    // killed after the plan, part-way through moving the files in
    delete::plan_deletion(&root, 0).unwrap();
    let staged = root
        .join(DELETE_DIR)
        .join("new/data/chunk-000/file-001.parquet");
    assert!(staged.exists(), "the later episode's data file is staged");
    std::fs::rename(&staged, root.join("data/chunk-000/file-001.parquet")).unwrap();
    let e = DatasetReader::open(&root).unwrap_err().to_string();
    assert!(e.contains("pact dataset repair"), "{e}");
    let report = writer::repair(&root).unwrap();
    assert!(
        report
            .actions
            .iter()
            .any(|l| l.contains("finished deleting episode 0")),
        "{report}"
    );
    assert_valid(&root);
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!((r.num_episodes(), r.num_frames()), (2, 11));
    assert_eq!(r.failed_episodes(), vec![1]);
    assert_holds(&r, 0, 1, 5);
    assert_holds(&r, 1, 2, 6);
}

#[test]
fn deletions_that_cannot_be_done_change_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    dataset(&root, &[4], &[]);
    let e = delete::delete_episode(&root, 0).unwrap_err().to_string();
    assert!(e.contains("only episode"), "{e}");
    let e = delete::delete_episode(&root, 3).unwrap_err().to_string();
    assert!(e.contains("no episode 3") && e.contains("has 1"), "{e}");
    assert_eq!(DatasetReader::open(&root).unwrap().num_episodes(), 1);
    assert!(!root.join(DELETE_DIR).exists());
    assert_valid(&root);
    // while a writer holds the dataset, another deletion is refused
    let _w = DatasetWriter::open_or_create(&root, "local/test", spec()).unwrap();
    let e = delete::delete_episode(&root, 0).unwrap_err().to_string();
    assert!(e.contains("another writer"), "{e}");
}

#[test]
fn pact_dataset_shows_the_tags_and_deletes() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    dataset(&root, &[4, 5, 6], &[1]);
    let pact = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_pact"))
            .args(args)
            .output()
            .unwrap()
    };
    let out = pact(&["dataset", "info", root.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("1 tagged failed demonstration(s): episodes 1"),
        "{text}"
    );
    let out = pact(&["dataset", "delete", root.to_str().unwrap(), "1"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("deleted episode 1 (5 frames, failed demonstration)"),
        "{text}"
    );
    let out = pact(&["dataset", "info", "--json", root.to_str().unwrap()]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["episodes"], 2);
    assert_eq!(v["failed_episodes"], serde_json::json!([]));
}

#[test]
fn deleting_from_a_video_dataset_removes_its_mp4_and_keeps_the_others_aligned() {
    if !ffmpeg::required("deleting_from_a_video_dataset") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    dataset_with(&root, video_spec(), &[6, 7, 8], &[0]);
    let videos = |root: &Path| {
        pact::dataset::episodes::sorted_nested(&root.join("videos/observation.images.top"), "mp4")
            .unwrap()
            .len()
    };
    assert_eq!(videos(&root), 3);
    let d = delete::delete_episode(&root, 0).unwrap();
    assert!(d.failed);
    assert_eq!(videos(&root), 2, "the deleted episode's video is removed");
    assert_valid(&root);
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!((r.num_episodes(), r.num_frames()), (2, 15));
    assert!(r.failed_episodes().is_empty());
    let e = r.load_episode(1).unwrap();
    assert_eq!(e.states[0], frame(2, 0).state);
    assert_eq!(
        e.images[0].1.len(),
        8,
        "every frame of the moved episode decodes"
    );
    lerobot_loads(&root, 2, 15);
}
