//! `pact train` from the command line on a `pact record` dataset, off a terminal: progress
//! lines instead of the hidden bar, every step's loss terms in `train_log.jsonl`, and
//! `--image-size` recorded in the checkpoint's config, and PACT's phase denominator taken from
//! the maximum episode length the recording noted.

mod common;

use std::path::Path;

use common::cli::{pact, short_sim_session, TINY_MODEL};

fn session(dir: &Path) -> String {
    short_sim_session(dir).to_str().unwrap().to_string()
}

#[test]
fn headless_training_logs_progress_and_every_step_and_records_the_image_size() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let root_s = root.to_str().unwrap();
    let s = session(dir.path());
    let o = pact(&[
        "record",
        "--session",
        &s,
        "--episodes",
        "2",
        "--root",
        root_s,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The recording notes the session's maximum episode length (2 s × 30 fps); training takes
    // it as PACT's phase denominator, not the longest episode: the note is raised to 90 here
    // to tell the two apart.
    let info_path = root.join("meta/info.json");
    let mut info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&info_path).unwrap()).unwrap();
    assert_eq!(info["max_episode_frames"], 60);
    info["max_episode_frames"] = serde_json::json!(90);
    std::fs::write(&info_path, serde_json::to_string_pretty(&info).unwrap()).unwrap();
    let out = dir.path().join("model");
    let o = pact(
        &[
            &[
                "train", "--root", root_s, "--arch", "pact", "--dim", "32", "--steps", "20",
            ],
            TINY_MODEL,
            &["--save-every", "0", "--out", out.to_str().unwrap()],
        ]
        .concat(),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("step 1/20: loss") && err.contains("step 20/20: loss"),
        "{err}"
    );
    assert!(err.contains("camera frames resized to 48x64"), "{err}");
    assert!(
        err.contains("PACT phase denominator: 90 frames (the maximum episode length of the session it was recorded with"),
        "{err}"
    );
    let log = std::fs::read_to_string(out.join("train_log.jsonl")).unwrap();
    let rows: Vec<serde_json::Value> = log
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(rows.len(), 20);
    assert_eq!(rows[19]["step"], 20);
    assert!(rows
        .iter()
        .all(|r| r["loss"].as_f64().unwrap().is_finite() && r["kl"].as_f64().unwrap() >= 0.0));
    let cfg: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(
        cfg["input_features"]["observation.images.top"]["shape"],
        serde_json::json!([3, 48, 64])
    );
    assert_eq!(cfg["max_episode_length"], 90);
    // An interrupted run logged steps past its last checkpoint (here the model at step 20);
    // a resumed run redoes them, so the log keeps each step once.
    let mut log = std::fs::OpenOptions::new()
        .append(true)
        .open(out.join("train_log.jsonl"))
        .unwrap();
    for step in 21..=23 {
        use std::io::Write;
        writeln!(
            log,
            "{{\"step\": {step}, \"loss\": 9.0, \"l1\": 1.0, \"kl\": 0.5}}"
        )
        .unwrap();
    }
    drop(log);
    let o = pact(
        &[
            &[
                "train", "--root", root_s, "--arch", "pact", "--dim", "32", "--steps", "25",
            ],
            TINY_MODEL,
            &[
                "--save-every",
                "0",
                "--resume",
                "--out",
                out.to_str().unwrap(),
            ],
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let steps: Vec<u64> = std::fs::read_to_string(out.join("train_log.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["step"]
                .as_u64()
                .unwrap()
        })
        .collect();
    assert_eq!(steps, (1..=25).collect::<Vec<u64>>());
    // A misspelled size is refused before anything is loaded.
    let o = pact(&[
        "train",
        "--root",
        root_s,
        "--image-size",
        "48",
        "--out",
        "x",
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("HEIGHTxWIDTH"));
}
