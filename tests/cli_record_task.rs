//! `pact record` of one task into a dataset of another is refused, naming the fixes
//! (`--task`, `--force`, another `--root`), and leaves the dataset as it was; `--force` adds
//! the task, `--task` records under the one already there.

mod common;

use common::cli::{pact, short_sim_session};
use pact::dataset::DatasetReader;

#[test]
fn recording_another_task_into_a_dataset_is_refused_with_the_fix() {
    let dir = tempfile::tempdir().unwrap();
    let feeding = short_sim_session(dir.path());
    let wiping = dir.path().join("wiping.toml");
    let text = std::fs::read_to_string(&feeding).unwrap();
    assert!(text.contains("task = \"feeding\""));
    std::fs::write(
        &wiping,
        text.replace("task = \"feeding\"", "task = \"wiping\""),
    )
    .unwrap();
    let root = dir.path().join("ds");
    let record = |session: &std::path::Path, extra: &[&str]| {
        let mut args = vec![
            "record",
            "--session",
            session.to_str().unwrap(),
            "--episodes",
            "1",
            "--root",
            root.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        pact(&args)
    };
    let out = record(&feeding, &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let feeding_task = DatasetReader::open(&root).unwrap().tasks()[0].clone();

    let out = record(&wiping, &[]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "a second task must be refused: {err}"
    );
    for fix in ["--task", "--force", "--root", &feeding_task] {
        assert!(err.contains(fix), "the refusal names {fix}: {err}");
    }
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!(
        (r.num_episodes(), r.tasks().len()),
        (1, 1),
        "nothing was written"
    );

    // the same task under its existing name
    let out = record(&wiping, &["--task", &feeding_task]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!((r.num_episodes(), r.tasks().len()), (2, 1));

    // deliberately a second task
    let out = record(&wiping, &["--force"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!((r.num_episodes(), r.tasks().len()), (3, 2));
}
