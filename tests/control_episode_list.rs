//! The Record screen's episode list through the control loop, on the mock bench with a real
//! v3.0 writer: the snapshot lists the saved episodes; deleting one is refused while the arm
//! can move and done when disarmed; redo deletes it and records exactly one in its place.
//! Recording a task into a dataset of other tasks is refused with the fix unless allowed.

mod common;

use common::*;
use pact::control::snapshot::{ArmedMode, Command, SafetyState};
use pact::control::{ControlLoop, ControlOptions};
use pact::dataset::{DatasetReader, DatasetSpec, DatasetWriter};

fn run_until_disarmed(lp: &mut ControlLoop) {
    for _ in 0..2000 {
        if lp.snapshot().safety == SafetyState::Disarmed {
            return;
        }
        lp.tick();
    }
    panic!("still {:?}", lp.snapshot().safety);
}

#[test]
fn delete_and_redo_from_the_episode_list() {
    let st = shared();
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let spec = DatasetSpec {
        fps: 30,
        robot_type: "so101_follower".into(),
        joint_names: (0..6).map(|j| format!("j{j}.pos")).collect(),
        cameras: vec![("top".into(), 4, 6), ("side".into(), 4, 6)],
        video: false,
        record_stage: false,
    };
    let w = DatasetWriter::open_or_create(&root, "local/test", spec).unwrap();
    let opts = ControlOptions {
        sink: Some(Box::new(w)),
        ..Default::default()
    };
    // 1 s episodes, 2 of them
    let mut lp = ControlLoop::with_options(bench(&st, true), session(""), opts).unwrap();
    lp.handle(Command::Arm(ArmedMode::Record));
    for _ in 0..5 {
        lp.tick();
    }
    lp.handle(Command::DeleteEpisode(0));
    assert!(
        lp.snapshot().safety.is_armed(),
        "a refused delete does not stop the recording"
    );
    run_until_disarmed(&mut lp);
    let eps = lp.snapshot().recorded_episodes.clone();
    assert_eq!(eps.len(), 2, "{eps:?}");
    assert!(eps.iter().all(|e| !e.failed && e.frames > 0));

    lp.handle(Command::RedoEpisode(0));
    let snap = lp.snapshot();
    assert_eq!(snap.recorded_episodes.len(), 1, "deleted first");
    assert_eq!(snap.safety, SafetyState::Armed(ArmedMode::Record));
    // deleting is refused while recording
    lp.handle(Command::DeleteEpisode(0));
    assert!(lp
        .events()
        .iter()
        .any(|e| e.message.contains("deleted with the arm disarmed")));
    run_until_disarmed(&mut lp);
    assert_eq!(
        lp.snapshot().recorded_episodes.len(),
        2,
        "redo records exactly one episode"
    );
    lp.handle(Command::DeleteEpisode(1));
    assert_eq!(lp.snapshot().recorded_episodes.len(), 1);
    drop(lp);
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!(r.num_episodes(), 1);
    assert!(pact::dataset::validate(&root).is_empty());
}

#[test]
fn recording_another_task_into_a_dataset_is_refused_naming_the_fix() {
    let st = shared();
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let spec = DatasetSpec {
        fps: 30,
        robot_type: "so101_follower".into(),
        joint_names: (0..6).map(|j| format!("j{j}.pos")).collect(),
        cameras: vec![("top".into(), 4, 6), ("side".into(), 4, 6)],
        video: false,
        record_stage: false,
    };
    let open = || DatasetWriter::open_or_create(&root, "local/test", spec.clone()).unwrap();
    let record = |w: DatasetWriter, task: &str| {
        let opts = ControlOptions {
            sink: Some(Box::new(w)),
            ..Default::default()
        };
        let extra = format!("[dataset]\nroot = \"unused\"\ntask = \"{task}\"\n");
        let mut lp = ControlLoop::with_options(bench(&st, true), session(&extra), opts).unwrap();
        lp.handle(Command::Arm(ArmedMode::Record));
        run_until_disarmed(&mut lp);
        lp
    };
    let lp = record(open(), "wipe the table");
    assert_eq!(lp.snapshot().recorded_episodes.len(), 2);
    drop(lp);
    let lp = record(open(), "feed the patient");
    let why = lp
        .events()
        .iter()
        .find(|e| e.message.starts_with("not recording"))
        .map(|e| e.message.clone())
        .expect("refused");
    assert!(
        why.contains("\"wipe the table\"")
            && why.contains("[dataset] task")
            && why.contains("--force"),
        "{why}"
    );
    assert_eq!(
        lp.snapshot().recorded_episodes.len(),
        2,
        "nothing was recorded"
    );
    drop(lp);
    assert_eq!(DatasetReader::open(&root).unwrap().tasks().len(), 1);
    // allowed deliberately, the task is added
    let mut w = open();
    w.allow_new_task();
    drop(record(w, "feed the patient"));
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!((r.num_episodes(), r.tasks().len()), (4, 2));
}
