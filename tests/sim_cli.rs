//! `pact sim` end to end: one JSON line with the documented fields, PNG frames written, and a
//! broken session file reported in one line naming the file and the key, with a failing exit.

use std::process::Command;

fn pact() -> Command {
    Command::new(env!("CARGO_BIN_EXE_pact"))
}

#[test]
fn expert_json_line_has_the_documented_fields() {
    let out = pact()
        .args([
            "sim", "--task", "fetching", "--seed", "1000", "--expert", "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.lines().count(), 1, "{text}");
    let v: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
    for key in [
        "task",
        "seed",
        "success",
        "steps",
        "stages_reached",
        "steps_per_s",
    ] {
        assert!(v.get(key).is_some(), "missing {key}: {text}");
    }
    assert_eq!(v["task"], "fetching");
    assert_eq!(v["seed"], 1000);
    assert_eq!(v["success"], true);
}

#[test]
fn frames_are_written_for_both_cameras_every_k_steps() {
    let dir = tempfile::tempdir().unwrap();
    let out = pact()
        .args([
            "sim", "--task", "feeding", "--seed", "3", "--expert", "--every", "100", "--frames",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        names.contains(&"feeding_3_top_00000.png".to_string()),
        "{names:?}"
    );
    assert!(
        names.contains(&"feeding_3_side_00100.png".to_string()),
        "{names:?}"
    );
    assert!(
        !names.iter().any(|n| n.ends_with("_00050.png")),
        "{names:?}"
    );
    let img = image::open(dir.path().join("feeding_3_top_00000.png")).unwrap();
    assert_eq!((img.width(), img.height()), (128, 96));
}

#[test]
fn broken_session_is_one_line_naming_file_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("broken.toml");
    std::fs::write(
        &path,
        "[session]\nname = \"b\"\nbackend = \"sim\"\n[sim]\ntask = \"feeding\"\n[[cameras]]\nname = \"wrist\"\nwidth = 128\nheight = 96\n",
    )
    .unwrap();
    let out = pact()
        .args(["sim", "--expert", "--session"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("broken.toml") && err.contains("cameras[0].name") && err.contains("top"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn without_expert_it_says_what_to_pass() {
    let out = pact().args(["sim", "--task", "wiping"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--expert"));
}

/// Copy a directory tree.
fn copy_tree(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let dest = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_tree(&entry.path(), &dest);
        } else {
            std::fs::copy(entry.path(), dest).unwrap();
        }
    }
}

#[test]
fn replay_of_a_truncated_data_file_names_the_file_and_fails() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    copy_tree(
        std::path::Path::new("tests/fixtures/lerobot_datasets/image"),
        &root,
    );
    let data = root.join("data/chunk-000/file-000.parquet");
    let len = std::fs::metadata(&data).unwrap().len();
    let f = std::fs::OpenOptions::new().write(true).open(&data).unwrap();
    f.set_len(len / 2).unwrap();
    let out = pact()
        .args(["replay", "--root", root.to_str().unwrap(), "--episode", "1"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("data/chunk-000/file-000.parquet"),
        "names the damaged file: {stderr}"
    );
    assert!(
        !stderr.contains("no episode selected"),
        "says what is wrong instead: {stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
}
