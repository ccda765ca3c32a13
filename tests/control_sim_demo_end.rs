//! Simulated demonstrations end a short settle after the task is done, as an operator ends an
//! episode (LeRobot's early-exit key), instead of padding to `episode_time_s` with the arm at
//! rest: a start and an end at the same pose made ACT unable to tell "start" from "finished".
//! `pad_episodes = true` keeps the padded recording for ablations.

mod common;

use common::sim_demos;
use pact::control::bench::expert::builtin_session;
use pact::robot::sim::TaskKind;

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
    sim_demos::record(&s, &root);
    let actions = sim_demos::episodes(&root)
        .into_iter()
        .map(|e| e.actions)
        .collect();
    (actions, settle, s.session.fps)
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
