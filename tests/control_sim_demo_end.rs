//! Simulated demonstrations end a short settle after the task is done, as an operator ends an
//! episode (LeRobot's early-exit key), instead of padding to `episode_time_s` with the arm at
//! rest: a start and an end at the same pose made ACT unable to tell "start" from "finished".
//! `pad_episodes = true` keeps the padded recording for ablations.

use pact::control::snapshot::{ArmedMode, Command, SafetyState};
use pact::control::wiring::open_sink;
use pact::control::{ControlLoop, ControlOptions};
use pact::dataset::DatasetReader;
use pact::robot::sim::expert::builtin_session;
use pact::session::TaskKind;

/// Record `episodes` feeding demonstrations; returns each episode's actions.
fn record(pad: bool, episodes: usize) -> (Vec<Vec<Vec<f32>>>, f64, u32) {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut s = builtin_session(TaskKind::Feeding);
    let sim = s.sim.as_mut().unwrap();
    sim.realtime = false;
    sim.pad_episodes = pad;
    let settle = sim.settle_s;
    s.session.episodes = episodes;
    s.session.reset_time_s = 0.0;
    let fps = s.session.fps;
    let bench = pact::robot::sim::build_bench(&s).unwrap();
    let opts = ControlOptions {
        sink: Some(Box::new(open_sink(&s, Some(&root), true).unwrap())),
        trials_path: Some(dir.path().join("t.jsonl")),
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(bench, s.clone(), opts).unwrap();
    lp.handle(Command::Arm(ArmedMode::Record));
    assert!(lp.snapshot().safety.is_armed());
    let limit = (s.session.episode_time_s * fps as f64) as usize * episodes + 100;
    for _ in 0..limit {
        lp.tick();
        if lp.snapshot().safety == SafetyState::Disarmed {
            break;
        }
    }
    assert_eq!(
        lp.snapshot().safety,
        SafetyState::Disarmed,
        "recording did not finish"
    );
    lp.close();
    drop(lp);
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!(r.num_episodes(), episodes);
    let actions = (0..episodes)
        .map(|k| r.load_episode(k).unwrap().actions)
        .collect();
    (actions, settle, fps)
}

/// Frames at the end of an episode within 0.5° of its last action on every joint.
fn trailing_rest(actions: &[Vec<f32>]) -> usize {
    let last = actions.last().unwrap();
    actions
        .iter()
        .rev()
        .take_while(|a| a.iter().zip(last).all(|(x, y)| (x - y).abs() <= 0.5))
        .count()
}

#[test]
fn sim_demonstrations_end_shortly_after_the_task_is_done() {
    let (episodes, settle, fps) = record(false, 2);
    let max_frames =
        (builtin_session(TaskKind::Feeding).session.episode_time_s * fps as f64) as usize;
    for (k, actions) in episodes.iter().enumerate() {
        assert!(
            actions.len() < max_frames && actions.len() > fps as usize,
            "episode {k}: {} frames (session maximum {max_frames})",
            actions.len()
        );
        // The rest after the task: the oracle's 0.3 s hold at rest plus the settle, not the
        // ~12 s of rest a padded 30 s recording has.
        let rest = trailing_rest(actions);
        let allowed = ((0.3 + settle) * fps as f64).ceil() as usize + 3;
        assert!(
            rest <= allowed,
            "episode {k}: {rest} frames of rest at the end (at most {allowed})"
        );
    }
}

#[test]
fn padded_demonstrations_run_the_full_episode_time() {
    let (episodes, _, fps) = record(true, 1);
    let max_frames =
        (builtin_session(TaskKind::Feeding).session.episode_time_s * fps as f64) as usize;
    assert_eq!(episodes[0].len(), max_frames);
    assert!(
        trailing_rest(&episodes[0]) > 5 * fps as usize,
        "a padded demonstration ends in a long rest"
    );
}
