//! `pact saliency` end to end on a tiny sim recording: per-frame heatmaps, the contact sheet,
//! the phase curve and `summary.json` with the documented keys; object masks from replaying
//! the episode in a sim of the same seed (the replay reproduces the recorded frames exactly);
//! ACT's phase saliency is exactly 0; `--compare` writes one figure; bad input names the file.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::sim_demos;
use pact::session::Session;

const SESSION: &str = "[session]\nname = \"sal\"\nbackend = \"sim\"\nfps = 30\n\
    episode_time_s = 1.0\nreset_time_s = 0\nepisodes = 2\n[sim]\ntask = \"feeding\"\n\
    seed = 40\nrealtime = false\n[[cameras]]\nname = \"top\"\nwidth = 32\nheight = 24\n";

struct Fixture {
    _dir: tempfile::TempDir,
    root: PathBuf,
    session: PathBuf,
    data: PathBuf,
    pact: PathBuf,
    act: PathBuf,
}

fn record(session: &Path, data: &Path) {
    sim_demos::record(&Session::load(session).unwrap(), data);
}

/// A tiny model, one step.
fn train(data: &Path, out: &Path, pact: bool) {
    sim_demos::train(data, out, sim_demos::tiny_options(pact, 3), 1);
}

fn fixture() -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().to_path_buf();
    let session = root.join("sal.toml");
    std::fs::write(&session, SESSION).unwrap();
    let data = root.join("demos");
    record(&session, &data);
    let (pact, act) = (root.join("pact-32"), root.join("act-32"));
    train(&data, &pact, true);
    train(&data, &act, false);
    Fixture {
        _dir: dir,
        root,
        session,
        data,
        pact,
        act,
    }
}

fn pact_cmd(args: &[&str], paths: &[(&str, &Path)]) -> std::process::Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pact"));
    c.env("CANDLE_NUM_THREADS", "1");
    c.args(args);
    for (flag, p) in paths {
        c.arg(flag).arg(p);
    }
    c.output().unwrap()
}

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

fn assert_png(path: &Path, min_w: u32) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    assert!(img.width() >= min_w, "{}: {}", path.display(), img.width());
}

#[test]
fn reports_masks_compare_and_errors() {
    let f = fixture();
    // PACT with object masks from the replayed scene.
    let out = f.root.join("out-pact");
    let o = pact_cmd(
        &["saliency", "--episode", "1", "--every", "10"],
        &[
            ("--session", &f.session),
            ("--policy", &f.pact),
            ("--root", &f.data),
            ("--out", &out),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("of the saliency mass on task objects"),
        "{stdout}"
    );
    for p in [
        "frames/frame_0000_top.png",
        "frames/frame_0020_top.png",
        "frames/frame_0029_top.png",
        "contact_sheet.png",
        "phase_saliency.png",
    ] {
        assert_png(&out.join(p), 300);
    }
    let s = summary(&out);
    for key in [
        "header",
        "model",
        "target",
        "image_saliency",
        "phase_saliency",
        "sampled_frames",
        "phase",
        "cameras",
        "masks",
        "files",
    ] {
        assert!(s.get(key).is_some(), "summary.json lacks {key}: {s}");
    }
    assert_eq!(s["sampled_frames"], serde_json::json!([0, 10, 20, 29]));
    assert_eq!(s["phase"]["exactly_zero"], false);
    assert_eq!(s["phase"]["values"].as_array().unwrap().len(), 30);
    assert!(!s["phase"]["peaks"].as_array().unwrap().is_empty());
    assert!(
        s["phase"]["peaks"][0]["stage"].is_string(),
        "{}",
        s["phase"]
    );
    let top = &s["cameras"]["top"];
    let share = top["object_mass_share"].as_f64().unwrap();
    assert!(share > 0.0 && share < 1.0, "{top}");
    assert_eq!(top["frames_with_masks"], 4);
    // The replay re-creates the recorded episode: same pixels, same scene seed (40 + 1).
    assert_eq!(s["masks"]["scene_seed"], 41);
    assert_eq!(s["masks"]["pixel_agreement_mean"], 1.0, "{}", s["masks"]);

    // ACT, one joint: phase saliency exactly 0; no session, so no masks.
    let out_act = f.root.join("out-act");
    let o = pact_cmd(
        &[
            "saliency",
            "--episode",
            "0",
            "--every",
            "15",
            "--joint",
            "gripper",
        ],
        &[
            ("--policy", &f.act),
            ("--root", &f.data),
            ("--out", &out_act),
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&out_act);
    assert_eq!(s["phase"]["exactly_zero"], true);
    assert!(s["phase"]["values"]
        .as_array()
        .unwrap()
        .iter()
        .all(|v| v.as_f64() == Some(0.0)));
    assert!(s["target"].as_str().unwrap().contains("gripper.pos"));
    assert!(s["masks"].is_null() && s["cameras"]["top"]["object_mass_share"].is_null());

    // Two models side by side on the same frames.
    let out_cmp = f.root.join("out-cmp");
    let mut c = Command::new(env!("CARGO_BIN_EXE_pact"));
    let o = c
        .args(["saliency", "--episode", "0", "--every", "10", "--compare"])
        .arg(&f.pact)
        .arg(&f.act)
        .arg("--root")
        .arg(&f.data)
        .arg("--out")
        .arg(&out_cmp)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_png(&out_cmp.join("compare.png"), 600);
    assert!(out_cmp.join("model-0/summary.json").exists());
    assert!(out_cmp.join("model-1/summary.json").exists());

    // Bad input: a missing episode names the dataset; a wrong checkpoint names its file.
    let bad = f.root.join("bad");
    let o = pact_cmd(
        &["saliency", "--episode", "7"],
        &[("--policy", &f.pact), ("--root", &f.data), ("--out", &bad)],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains(&f.data.display().to_string()) && err.contains("episode 7 does not exist"),
        "{err}"
    );
    let o = pact_cmd(
        &["saliency", "--episode", "0"],
        &[("--policy", &f.data), ("--root", &f.data), ("--out", &bad)],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("config.json"), "{err}");
    let o = pact_cmd(
        &["saliency", "--episode", "0", "--joint", "elbow"],
        &[("--policy", &f.pact), ("--root", &f.data), ("--out", &bad)],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("unknown joint") && err.contains("elbow_flex"),
        "{err}"
    );
}
