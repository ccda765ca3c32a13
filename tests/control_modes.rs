//! Record, replay and policy modes on the mock bench: recorded frames carry the clamped sent
//! action and the raw leader action; phases and controls; replay follows the recorded fps
//! through the clamps; a policy trial runs with PACT's phase, ends, is auto-scored and can be
//! overridden by the operator, persisting to the trials file.

mod common;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::*;
use pact::control::modes::replay::{MemoryEpisodes, ReplayEpisode};
use pact::control::snapshot::{ArmedMode, Command, RecordPhase, SafetyState, TrialOutcome};
use pact::control::trials::TrialLog;
use pact::control::{ControlLoop, ControlOptions};

#[test]
fn record_stores_clamped_sent_and_raw_leader_actions_per_episode() {
    let st = shared();
    let sink = MemorySink::default();
    let saved = Arc::clone(&sink.saved);
    let opts = ControlOptions {
        sink: Some(Box::new(sink)),
        ..Default::default()
    };
    // 1 s episodes at 30 fps, 0.2 s reset, 2 episodes.
    let mut lp = ControlLoop::with_options(bench(&st, true), session(""), opts).unwrap();
    lp.handle(Command::Arm(ArmedMode::Record));
    assert!(
        lp.snapshot().safety.is_armed(),
        "{:?}",
        lp.snapshot().preflight_failures
    );
    st.lock().unwrap().leader = [7.0, 0.0, 0.0, 0.0, 0.0, 0.0]; // within arm_distance
    let mut saw_reset = false;
    for _ in 0..200 {
        lp.tick();
        saw_reset |= lp.snapshot().episode.record_phase == Some(RecordPhase::Reset);
        if lp.snapshot().safety == SafetyState::Disarmed {
            break;
        }
    }
    assert!(saw_reset);
    assert_eq!(
        lp.snapshot().safety,
        SafetyState::Disarmed,
        "parked after the last episode"
    );
    let eps = saved.lock().unwrap();
    assert_eq!(eps.len(), 2);
    assert_eq!(eps[0].len(), 30);
    assert_eq!(eps[1].len(), 30);
    // Frame 0: state 0, leader 7 → sent clamped to 7 (within 10); in the mock the arm gets there.
    assert_eq!(eps[0][0].leader_action[0], 7.0);
    assert_eq!(eps[0][0].action[0], 7.0);
    assert_eq!(eps[0][0].images.len(), 2);
    drop(eps);

    // A big leader jump is recorded raw, and the action is the clamped goal.
    let st = shared();
    let sink = MemorySink::default();
    let saved = Arc::clone(&sink.saved);
    let opts = ControlOptions {
        sink: Some(Box::new(sink)),
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(bench(&st, true), session(""), opts).unwrap();
    lp.handle(Command::Arm(ArmedMode::Record));
    lp.tick();
    st.lock().unwrap().leader = [40.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    lp.tick();
    lp.tick();
    lp.handle(Command::StopRecording);
    let eps = saved.lock().unwrap();
    let f = &eps[0];
    assert_eq!(
        (f[1].leader_action[0], f[1].action[0], f[1].state[0]),
        (40.0, 10.0, 0.0)
    );
    assert_eq!(
        (f[2].leader_action[0], f[2].action[0], f[2].state[0]),
        (40.0, 20.0, 10.0)
    );
}

#[test]
fn rerecord_drops_the_buffer_and_mark_failed_keeps_it_tagged() {
    let st = shared();
    let sink = MemorySink::default();
    let saved = Arc::clone(&sink.saved);
    let discarded = Arc::clone(&sink.discarded);
    let failed = Arc::clone(&sink.failed);
    let opts = ControlOptions {
        sink: Some(Box::new(sink)),
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(bench(&st, true), session(""), opts).unwrap();
    lp.handle(Command::Arm(ArmedMode::Record));
    for _ in 0..5 {
        lp.tick();
    }
    lp.handle(Command::ReRecord);
    assert_eq!(lp.snapshot().episode.record_phase, Some(RecordPhase::Reset));
    lp.handle(Command::NextEpisode); // skip the reset
    for _ in 0..5 {
        lp.tick();
    }
    lp.handle(Command::MarkFailed);
    let snap = lp.snapshot();
    assert_eq!((snap.episode.failures, snap.episode.successes), (1, 0));
    assert_eq!(
        snap.episode.record_phase,
        Some(RecordPhase::Reset),
        "a failed demonstration is recorded again after the reset"
    );
    assert_eq!(*failed.lock().unwrap(), vec![0], "kept, tagged");
    lp.handle(Command::NextEpisode); // skip the reset
    for _ in 0..4 {
        lp.tick();
    }
    lp.handle(Command::NextEpisode); // save this one
    assert_eq!(
        *discarded.lock().unwrap(),
        1,
        "only the re-recorded episode"
    );
    let eps = saved.lock().unwrap();
    assert_eq!(eps.len(), 2);
    assert_eq!(
        eps[0].len(),
        5,
        "the failed demonstration's frames are kept"
    );
    assert_eq!(
        eps[1].len(),
        4,
        "restarted between ticks: the scene resets before the next reading"
    );
    assert_eq!(*failed.lock().unwrap(), vec![0]);
}

#[test]
fn replay_follows_the_recorded_fps_through_the_clamps() {
    let st = shared();
    // 10 fps recording (the loop runs at 30): each action is held for 3 ticks.
    let actions: Vec<[f32; 6]> = (0..5)
        .map(|i| [i as f32 * 4.0, 0.0, 0.0, 0.0, 0.0, 0.0])
        .collect();
    let mut src = MemoryEpisodes::default();
    src.0.push(ReplayEpisode {
        index: 3,
        fps: 10,
        actions,
    });
    src.0.push(ReplayEpisode {
        index: 4,
        fps: 10,
        actions: vec![[90.0, 0.0, 0.0, 0.0, 0.0, 0.0]],
    });
    let opts = ControlOptions {
        replay: Some(Box::new(src)),
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(bench(&st, true), session(""), opts).unwrap();
    assert_eq!(lp.snapshot().replay_episodes, vec![(3, 5), (4, 1)]);
    lp.handle(Command::Arm(ArmedMode::Replay));
    assert_eq!(
        lp.snapshot().safety,
        SafetyState::Disarmed,
        "no episode selected yet"
    );
    lp.handle(Command::SelectReplayEpisode(3));
    lp.handle(Command::Arm(ArmedMode::Replay));
    let n = calls(&st).len();
    for _ in 0..15 {
        lp.tick();
    }
    let sent: Vec<f32> = calls(&st)[n..]
        .iter()
        .filter_map(|(_, c)| match c {
            Call::Send(g) => Some(g[0]),
            _ => None,
        })
        .collect();
    assert_eq!(
        &sent[..15],
        &[0., 0., 0., 4., 4., 4., 8., 8., 8., 12., 12., 12., 16., 16., 16.]
    );
    // Then it parks.
    for _ in 0..80 {
        lp.tick();
    }
    assert_eq!(lp.snapshot().safety, SafetyState::Disarmed);
    // Episode 4 jumps to 90: clamped to 10 per tick.
    lp.handle(Command::SelectReplayEpisode(4));
    lp.handle(Command::Arm(ArmedMode::Replay));
    let start = st.lock().unwrap().position[0];
    lp.tick();
    assert_eq!(st.lock().unwrap().position[0], start + 10.0);
}

#[test]
fn policy_trial_runs_with_phase_ends_and_is_scored_and_overridden() {
    let st = shared();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("test.trials.jsonl");
    let policy = ConstPolicy::new(25.0, Duration::from_millis(1));
    let phases = Arc::clone(&policy.phases);
    let opts = ControlOptions {
        policy: Some(Box::new(policy)),
        policy_name: Some("pact-32".into()),
        trials_path: Some(path.clone()),
        ..Default::default()
    };
    // 1 s episodes at 30 fps: 30 frames per trial; simulated unpaced clock (waits on inference).
    let mut lp = ControlLoop::with_options(
        bench(&st, true),
        session("[policy]\ntemporal_ensemble = true\n"),
        opts,
    )
    .unwrap();
    lp.handle(Command::Arm(ArmedMode::Policy));
    assert!(
        lp.snapshot().safety.is_armed(),
        "{:?}",
        lp.snapshot().preflight_failures
    );
    let p = lp.snapshot().policy.clone().unwrap();
    assert!(p.temporal_ensemble && p.n_action_steps == 1 && p.chunk_size == 5);
    for _ in 0..31 {
        lp.tick();
    }
    let snap = lp.snapshot();
    let pending = snap
        .pending_trial
        .clone()
        .expect("trial waiting for a score");
    assert_eq!(pending.trial, 0);
    assert_eq!(
        pending.auto_outcome, None,
        "no success detector on this bench"
    );
    assert_eq!(snap.stats.inference_overruns, 0);
    assert!(snap
        .traces
        .iter()
        .all(|s| s.raw.is_some() && s.smoothed.is_some()));
    let ph = phases.lock().unwrap().clone();
    assert_eq!(ph.len(), 30, "TE: one inference per tick");
    assert_eq!(ph[0], 0.0);
    assert!((ph[15] - 0.5).abs() < 1e-6);
    // The arm approached 25 in clamped steps.
    assert_eq!(st.lock().unwrap().position[0], 25.0);
    lp.handle(Command::ScoreTrial {
        outcome: TrialOutcome::Partial,
        note: "dropped spoon".into(),
    });
    let snap = lp.snapshot();
    assert!(snap.pending_trial.is_none());
    assert_eq!(snap.results.len(), 1);
    assert_eq!(
        (
            snap.results[0].arch.as_str(),
            snap.results[0].dim,
            snap.results[0].te
        ),
        ("pact", 32, true)
    );
    assert_eq!((snap.results[0].trials, snap.results[0].partials), (1, 1));
    let recs = TrialLog::new(path).load().unwrap();
    assert_eq!(recs.len(), 1);
    assert_eq!(recs[0].note, "dropped spoon");
    assert_eq!(recs[0].model, "pact-32");
    let _ = Mutex::new(());
}

#[test]
fn chunked_execution_runs_the_model_every_n_steps() {
    let st = shared();
    let policy = ConstPolicy::new(5.0, Duration::ZERO);
    let phases = Arc::clone(&policy.phases);
    let opts = ControlOptions {
        policy: Some(Box::new(policy)),
        trials_path: Some(tempfile::tempdir().unwrap().keep().join("t.jsonl")),
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(
        bench(&st, true),
        session("[policy]\ntemporal_ensemble = false\n"),
        opts,
    )
    .unwrap();
    lp.handle(Command::Arm(ArmedMode::Policy));
    for _ in 0..20 {
        lp.tick();
    }
    assert_eq!(phases.lock().unwrap().len(), 4, "chunk of 5, 20 ticks");
    let seams = lp.snapshot().traces.iter().filter(|s| s.seam).count();
    assert_eq!(seams, 4);
}
