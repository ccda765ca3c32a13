//! Datasets written by LeRobot 0.4.4 itself (tests/fixtures/lerobot_datasets, made by
//! tools/interop/make_lerobot_datasets.py) are read here with LeRobot's own counts, indices,
//! vectors and decoded pixels (`<kind>.lerobot.json`, `<kind>.frames.safetensors`).

#[path = "common/ffmpeg.rs"]
mod ffmpeg;

use std::path::{Path, PathBuf};
use std::process::Command;

use pact::dataset::{validate, DatasetReader};
use serde_json::Value;

fn fixture(kind: &str) -> (PathBuf, Value) {
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/lerobot_datasets");
    let json = std::fs::read_to_string(base.join(format!("{kind}.lerobot.json"))).unwrap();
    (base.join(kind), serde_json::from_str(&json).unwrap())
}

fn check_counts(kind: &str) {
    let (root, lr) = fixture(kind);
    let r = DatasetReader::open(&root).unwrap_or_else(|e| panic!("{kind}: {e}"));
    assert_eq!(
        r.num_episodes() as u64,
        lr["num_episodes"].as_u64().unwrap(),
        "{kind}"
    );
    assert_eq!(
        r.num_frames() as u64,
        lr["num_frames"].as_u64().unwrap(),
        "{kind}"
    );
    assert_eq!(r.fps() as u64, lr["fps"].as_u64().unwrap());
    assert_eq!(r.info().robot_type.as_deref(), lr["robot_type"].as_str());
    for (k, t) in lr["tasks"].as_object().unwrap() {
        assert_eq!(r.tasks()[k.parse::<usize>().unwrap()], t.as_str().unwrap());
    }
    for (ours, theirs) in r.episodes().iter().zip(lr["episodes"].as_array().unwrap()) {
        assert_eq!(ours.length, theirs["length"].as_u64().unwrap());
        assert_eq!(
            ours.dataset_from_index,
            theirs["dataset_from_index"].as_u64().unwrap()
        );
        assert_eq!(
            ours.dataset_to_index,
            theirs["dataset_to_index"].as_u64().unwrap()
        );
        assert_eq!(
            ours.data_chunk,
            theirs["data/chunk_index"].as_u64().unwrap()
        );
        assert_eq!(ours.data_file, theirs["data/file_index"].as_u64().unwrap());
        for v in &ours.videos {
            let from = theirs[format!("videos/{}/from_timestamp", v.key)]
                .as_f64()
                .unwrap();
            assert!((v.from_timestamp - from).abs() < 1e-9);
            assert_eq!(
                v.file,
                theirs[format!("videos/{}/file_index", v.key)]
                    .as_u64()
                    .unwrap()
            );
        }
    }
    let cams: Vec<String> = lr["camera_keys"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap().replace("observation.images.", ""))
        .collect();
    assert_eq!(r.cameras(), cams);
    for (name, f) in lr["features"].as_object().unwrap() {
        let ours = r
            .info()
            .feature(name)
            .unwrap_or_else(|| panic!("{kind}: feature {name}"));
        assert_eq!(ours.dtype, f["dtype"].as_str().unwrap());
    }
    let v = validate(&root);
    assert!(
        v.is_empty(),
        "{kind}: {:?}",
        v.iter().map(|x| x.to_string()).collect::<Vec<_>>()
    );
}

fn frames(kind: &str) -> Vec<(String, Vec<u8>, Vec<usize>)> {
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/lerobot_datasets");
    let bytes = std::fs::read(base.join(format!("{kind}.frames.safetensors"))).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    st.tensors()
        .into_iter()
        .map(|(n, t)| (n, t.data().to_vec(), t.shape().to_vec()))
        .collect()
}

/// Items decoded here equal LeRobot's: vectors exactly, pixels exactly (PNG) or within the
/// given max abs difference (video decoded by ffmpeg).
fn check_items(kind: &str, max_pixel_diff: u8) {
    let (root, lr) = fixture(kind);
    let r = DatasetReader::open(&root).unwrap();
    let pixels = frames(kind);
    for item in lr["items"].as_array().unwrap() {
        let ep = item["episode_index"].as_u64().unwrap() as usize;
        let fi = item["frame_index"].as_u64().unwrap() as usize;
        let e = r.load_episode(ep).unwrap();
        assert_eq!(e.task, item["task"].as_str().unwrap());
        let want: Vec<f32> = item["observation.state"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(e.states[fi], want);
        let want: Vec<f32> = item["action"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(e.actions[fi], want);
        assert!((e.timestamps[fi] - item["timestamp"].as_f64().unwrap()).abs() < 1e-6);
        let index = item["index"].as_u64().unwrap();
        for (cam, frames) in &e.images {
            let key = format!("{index}/observation.images.{cam}");
            let (_, chw, shape) = pixels
                .iter()
                .find(|(n, _, _)| *n == key)
                .unwrap_or_else(|| panic!("{key}"));
            let f = &frames[fi];
            assert_eq!(
                [3, f.height as usize, f.width as usize],
                shape[..],
                "{kind} {key} size"
            );
            let (h, w) = (f.height as usize, f.width as usize);
            let mut worst = 0u8;
            for c in 0..3 {
                for y in 0..h {
                    for x in 0..w {
                        let a = f.rgb[(y * w + x) * 3 + c];
                        let b = chw[c * h * w + y * w + x];
                        worst = worst.max(a.abs_diff(b));
                    }
                }
            }
            assert!(
                worst <= max_pixel_diff,
                "{kind} {key}: max pixel difference {worst}"
            );
        }
    }
}

#[test]
fn lerobot_image_dataset_reads_with_lerobots_counts_and_pixels() {
    check_counts("image");
    check_items("image", 0);
}

#[test]
fn lerobot_video_dataset_reads_with_lerobots_counts_and_pixels() {
    check_counts("video");
    if ffmpeg::required("lerobot_video_dataset_reads_with_lerobots_counts_and_pixels") {
        check_items("video", 0);
    }
}

#[test]
fn lerobot_multifile_video_dataset_over_chunk_dirs() {
    check_counts("video_multifile");
    if ffmpeg::required("lerobot_multifile_video_dataset_over_chunk_dirs") {
        check_items("video_multifile", 0);
    }
}

#[test]
fn pact_dataset_info_matches_lerobot() {
    for kind in ["image", "video", "video_multifile"] {
        let (root, lr) = fixture(kind);
        let out = Command::new(env!("CARGO_BIN_EXE_pact"))
            .args(["dataset", "info", "--json"])
            .arg(&root)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let j: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(j["episodes"], lr["num_episodes"], "{kind}");
        assert_eq!(j["frames"], lr["num_frames"], "{kind}");
        assert_eq!(j["fps"], lr["fps"]);
        let lens: Vec<Value> = lr["episodes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|e| e["length"].clone())
            .collect();
        assert_eq!(j["episode_lengths"], Value::Array(lens));
        let out = Command::new(env!("CARGO_BIN_EXE_pact"))
            .args(["dataset", "validate"])
            .arg(&root)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{kind}: {}",
            String::from_utf8_lossy(&out.stdout)
        );
    }
}
