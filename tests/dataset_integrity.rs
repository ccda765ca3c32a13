//! What a crash or a corruption leaves, and who notices: a dataset appears only with its
//! first saved episode (a kill before it leaves no 0-episode dataset, and `validate` rejects
//! one), reopening for writing refuses inconsistent metadata and names `pact dataset repair`,
//! repair says what it kept and dropped, and `pact dataset info` checks what it reports.

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Command, Stdio};

use pact::dataset::writer::repair;
use pact::dataset::{
    validate, DatasetReader, DatasetSpec, DatasetWriter, EpisodeSink, FrameRecord,
};

const CHILD_VAR: &str = "PACT_FIRST_EPISODE_CHILD_ROOT";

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

fn frame(ep: usize, i: usize) -> FrameRecord {
    FrameRecord {
        state: vec![ep as f32 * 10.0 + i as f32; 6],
        action: vec![ep as f32 * 10.0 + i as f32 + 0.5; 6],
        leader_action: vec![i as f32; 6],
        images: Vec::new(),
        wall_time: i as f64,
        stage: None,
    }
}

fn record(w: &mut DatasetWriter, ep: usize, len: usize) {
    w.begin_episode("feed").unwrap();
    for i in 0..len {
        w.push_frame(frame(ep, i)).unwrap();
    }
    w.save_episode().unwrap();
}

/// Three episodes of 4, 5 and 6 frames.
fn dataset(root: &Path) {
    let mut w = DatasetWriter::create(root, "local/integrity", spec()).unwrap();
    for k in 0..3 {
        record(&mut w, k, 4 + k);
    }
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

fn set_info(root: &Path, key: &str, v: serde_json::Value) {
    let p = root.join("meta/info.json");
    let mut info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    info[key] = v;
    std::fs::write(&p, serde_json::to_string_pretty(&info).unwrap()).unwrap();
}

fn files(root: &Path) -> Vec<(String, Vec<u8>)> {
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

/// Child mode: start the first episode of a new dataset and wait to be killed in it.
#[test]
fn first_episode_child() {
    let Some(root) = std::env::var_os(CHILD_VAR) else {
        return; // only runs as the child of `a_kill_before_the_first_episode_leaves_no_dataset`
    };
    let mut w = DatasetWriter::open_or_create(Path::new(&root), "local/first", spec()).unwrap();
    w.begin_episode("feed").unwrap();
    for i in 0..5 {
        w.push_frame(frame(0, i)).unwrap();
    }
    let mut out = std::io::stdout();
    writeln!(out, "\nrecording").ok();
    out.flush().ok();
    std::thread::sleep(std::time::Duration::from_secs(120));
}

#[test]
fn a_kill_before_the_first_episode_leaves_no_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "first_episode_child",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_VAR, &root)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let up = BufReader::new(child.stdout.take().unwrap())
        .lines()
        .map_while(Result::ok)
        .any(|l| l == "recording");
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(up, "the child never started recording");
    assert!(
        !root.join("meta").exists() && !root.join("data").exists(),
        "nothing but the lock may exist before the first save"
    );
    let v = validate(&root);
    assert!(
        v.iter()
            .any(|x| x.message.contains("not a LeRobot dataset")),
        "{v:?}"
    );
    // reopening starts the dataset afresh
    let mut w = DatasetWriter::open_or_create(&root, "local/first", spec()).unwrap();
    record(&mut w, 0, 3);
    drop(w);
    assert!(validate(&root).is_empty(), "{:?}", validate(&root));
}

#[test]
fn no_dataset_exists_without_a_saved_episode() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut w = DatasetWriter::create(&root, "local/lazy", spec()).unwrap();
    w.begin_episode("feed").unwrap();
    w.push_frame(frame(0, 0)).unwrap();
    assert!(!root.join("meta/info.json").exists());
    w.discard_episode().unwrap();
    w.finish().unwrap();
    drop(w);
    assert!(
        !root.exists(),
        "a writer that saved nothing leaves no folder"
    );

    // an interrupted first save (its marker present, no info.json) is cleared on reopen
    let mut w = DatasetWriter::create(&root, "local/lazy", spec()).unwrap();
    record(&mut w, 0, 3);
    drop(w);
    std::fs::remove_file(root.join("meta/info.json")).unwrap();
    std::fs::write(root.join(".pact-creating"), b"").unwrap();
    let w = DatasetWriter::open_or_create(&root, "local/lazy", spec()).unwrap();
    let log = w.recovery_log().join("\n");
    assert!(
        log.contains("first episode's save was interrupted"),
        "{log}"
    );
    assert_eq!(w.totals(), (0, 0));
    drop(w);
    assert!(!root.join("data").exists() && !root.join("meta").exists());
}

#[test]
fn validate_rejects_a_dataset_without_episodes() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    dataset(&root);
    assert!(validate(&root).is_empty());
    // what older versions left when killed before the first episode
    for d in ["data", "meta/episodes"] {
        std::fs::remove_dir_all(root.join(d)).unwrap();
    }
    set_info(&root, "total_episodes", 0.into());
    set_info(&root, "total_frames", 0.into());
    let v = validate(&root);
    assert!(
        v.iter()
            .any(|x| x.file == "meta/info.json" && x.message.contains("LeRobot cannot load")),
        "{v:?}"
    );
    let (ok, _, _) = pact(&["dataset", "validate", root.to_str().unwrap()]);
    assert!(!ok);
}

#[test]
fn reopening_refuses_wrong_totals_and_repair_corrects_them() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    dataset(&root);
    set_info(&root, "total_frames", 99.into());
    let before = files(&root);
    let e = DatasetWriter::open_or_create(&root, "local/integrity", spec())
        .err()
        .expect("inconsistent totals must be refused")
        .to_string();
    assert!(
        e.contains("total_frames is 99 but the episodes hold 15")
            && e.contains(&format!("pact dataset repair {}", root.display())),
        "{e}"
    );
    assert_eq!(files(&root), before, "a refused open changes nothing");

    let (ok, out, err) = pact(&["dataset", "repair", root.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert!(
        out.contains("kept 3 episode(s) / 15 frame(s)")
            && out.contains("no saved episode dropped")
            && out.contains("corrected to 3 / 15"),
        "{out}"
    );
    assert!(validate(&root).is_empty(), "{:?}", validate(&root));
    let (ok, out, _) = pact(&["dataset", "repair", root.to_str().unwrap()]);
    assert!(ok && out.contains("nothing to repair"), "{out}");
    let mut w = DatasetWriter::open_or_create(&root, "local/integrity", spec()).unwrap();
    assert!(w.recovery_report().is_clean());
    record(&mut w, 3, 2);
    assert_eq!(w.totals(), (4, 17));
}

#[test]
fn a_missing_data_file_is_refused_then_repair_drops_from_there() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    dataset(&root);
    std::fs::remove_file(root.join("data/chunk-000/file-001.parquet")).unwrap();
    let e = DatasetWriter::open_or_create(&root, "local/integrity", spec())
        .err()
        .expect("a counted episode without its data must be refused")
        .to_string();
    assert!(
        e.contains("file-001.parquet") && e.contains("missing") && e.contains("keeps the 1 intact"),
        "{e}"
    );
    let report = repair(&root).unwrap();
    assert_eq!((report.kept_episodes, report.kept_frames), (1, 4));
    assert_eq!(report.dropped_episodes, vec![1, 2]);
    let text = report.to_string();
    assert!(
        text.contains("dropped saved episode(s) 1, 2") && text.contains("file-002.parquet"),
        "{text}"
    );
    assert!(validate(&root).is_empty(), "{:?}", validate(&root));
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!(r.num_episodes(), 1);
    assert_eq!(r.load_episode(0).unwrap().states[3][0], 3.0);
}

#[test]
fn a_kill_after_the_episode_files_is_repaired_on_reopen_with_a_report() {
    // what a kill between an episode's files and info.json leaves: files beyond the count
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    dataset(&root);
    let info3 = std::fs::read(root.join("meta/info.json")).unwrap();
    {
        let mut w = DatasetWriter::open_or_create(&root, "local/integrity", spec()).unwrap();
        record(&mut w, 3, 7);
    }
    std::fs::write(root.join("meta/info.json"), info3).unwrap();
    assert!(!validate(&root).is_empty());
    let (ok, _, err) = pact(&["dataset", "info", root.to_str().unwrap()]);
    assert!(!ok, "info must not call this dataset fine");
    assert!(err.contains("pact dataset repair"), "{err}");
    let w = DatasetWriter::open_or_create(&root, "local/integrity", spec()).unwrap();
    let r = w.recovery_report().clone();
    assert_eq!((r.kept_episodes, r.kept_frames), (3, 15));
    assert!(r.dropped_episodes.is_empty());
    let text = r.to_string();
    assert!(
        text.contains("kept 3 episode(s) / 15 frame(s)")
            && text.contains("metadata of unsaved episode(s) 3")
            && text.contains("data/chunk-000/file-003.parquet"),
        "{text}"
    );
    drop(w);
    assert!(validate(&root).is_empty(), "{:?}", validate(&root));
}

#[test]
fn info_checks_what_it_reports() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    dataset(&root);
    let r = root.to_str().unwrap();
    let (ok, out, err) = pact(&["dataset", "info", r]);
    assert!(ok, "{err}");
    assert!(out.contains("checked   metadata"), "{out}");
    let (ok, out, _) = pact(&["dataset", "info", r, "--json"]);
    assert!(ok);
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(j["problems"], serde_json::json!([]));

    // truncated data parquet
    let data = root.join("data/chunk-000/file-002.parquet");
    let bytes = std::fs::read(&data).unwrap();
    std::fs::write(&data, &bytes[..bytes.len() - 20]).unwrap();
    let (ok, _, err) = pact(&["dataset", "info", r]);
    assert!(
        !ok && err.contains("file-002.parquet") && err.contains("truncated"),
        "{err}"
    );
    let (ok, out, _) = pact(&["dataset", "info", r, "--json"]);
    assert!(!ok);
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(j["problems"].as_array().unwrap().len(), 1, "{j}");
    std::fs::write(&data, &bytes).unwrap();

    // missing data file
    std::fs::remove_file(&data).unwrap();
    let (ok, _, err) = pact(&["dataset", "info", r]);
    assert!(!ok && err.contains("file-002.parquet: missing"), "{err}");
    std::fs::write(&data, &bytes).unwrap();

    // wrong total_frames
    set_info(&root, "total_frames", 14.into());
    let (ok, out, err) = pact(&["dataset", "info", r]);
    assert!(
        !ok && err.contains("total_frames is 14 but the episodes hold 15"),
        "{out}\n{err}"
    );
    set_info(&root, "total_frames", 15.into());
    let (ok, _, err) = pact(&["dataset", "info", r]);
    assert!(ok, "{err}");
}

#[test]
fn repair_keeps_the_counted_rows_of_a_file_shared_with_uncounted_episodes() {
    // LeRobot writes many episodes per data and episodes file: rolling back to the episodes
    // info.json counts rewrites those files without the other episodes' rows
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/lerobot_datasets/image");
    for (name, bytes) in files(&src) {
        let rel = Path::new(&name).strip_prefix(&src).unwrap().to_path_buf();
        let dst = root.join(rel);
        std::fs::create_dir_all(dst.parent().unwrap()).unwrap();
        std::fs::write(dst, bytes).unwrap();
    }
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!(r.num_episodes(), 3);
    let (a, b) = (r.episode_len(0).unwrap(), r.episode_len(1).unwrap());
    let second = r.load_episode_numeric(1).unwrap();
    set_info(&root, "total_episodes", 2.into());
    set_info(&root, "total_frames", ((a + b) as u64).into());
    let report = repair(&root).unwrap();
    assert_eq!(
        (report.kept_episodes, report.kept_frames),
        (2, (a + b) as u64)
    );
    let text = report.to_string();
    assert!(
        text.contains("row(s) of dropped episodes from")
            && text.contains("dropped 1 unsaved episode row(s)"),
        "{text}"
    );
    assert!(validate(&root).is_empty(), "{:?}", validate(&root));
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!((r.num_episodes(), r.num_frames()), (2, a + b));
    assert_eq!(r.load_episode_numeric(1).unwrap().actions, second.actions);
}
