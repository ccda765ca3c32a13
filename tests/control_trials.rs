//! Policy trials cut short on the mock bench: an e-stop still latches and cuts torque at once,
//! and the trial is written to the trials log as an intervention with the e-stop's cause (the
//! operator adds a note, the outcome stays); the abort command parks (a controlled stop) and
//! logs an aborted failure. Both are counted apart in the results.

mod common;

use std::time::Duration;

use common::*;
use pact::control::snapshot::{ArmedMode, Command, SafetyState, TrialOutcome};
use pact::control::trials::TrialLog;
use pact::control::{ControlLoop, ControlOptions};

fn policy_loop(path: &std::path::Path, st: &Shared) -> ControlLoop {
    let opts = ControlOptions {
        policy: Some(Box::new(ConstPolicy::new(25.0, Duration::ZERO))),
        policy_name: Some("pact-32".into()),
        trials_path: Some(path.to_path_buf()),
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(bench(st, true), session(""), opts).unwrap();
    lp.handle(Command::Arm(ArmedMode::Policy));
    assert!(
        lp.snapshot().safety.is_armed(),
        "{:?}",
        lp.snapshot().preflight_failures
    );
    for _ in 0..10 {
        lp.tick();
    }
    assert!(
        lp.snapshot().pending_trial.is_none(),
        "the trial is still running"
    );
    lp
}

#[test]
fn an_estopped_trial_is_an_intervention_in_the_log_and_the_results() {
    let st = shared();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.trials.jsonl");
    let mut lp = policy_loop(&path, &st);
    lp.handle(Command::EStop { at: None });
    let snap = lp.snapshot();
    assert!(snap.safety.is_estopped());
    assert!(!st.lock().unwrap().torque, "torque is cut at once");
    let pending = snap
        .pending_trial
        .clone()
        .expect("the trial waits for a note");
    assert_eq!(
        pending.stopped,
        Some((TrialOutcome::Intervention, "operator e-stop".to_string()))
    );
    // written at once, before the operator does anything
    let recs = TrialLog::new(path.clone()).load().unwrap();
    assert_eq!(recs.len(), 1);
    let r = &recs[0];
    assert_eq!(r.outcome, TrialOutcome::Intervention);
    assert_eq!(r.reason.as_deref(), Some("operator e-stop"));
    assert_eq!(
        (r.scored_by.as_str(), r.frames, r.aborted),
        ("e-stop", 10, false)
    );
    let c = &snap.results[0];
    assert_eq!(
        (c.trials, c.successes, c.interventions, c.aborted),
        (1, 0, 1, 0)
    );

    // the operator's score adds the note; the outcome of an intervention is fixed
    lp.handle(Command::ScoreTrial {
        outcome: TrialOutcome::Success,
        note: "hand in the way".into(),
    });
    let snap = lp.snapshot();
    assert!(snap.pending_trial.is_none());
    assert!(
        snap.safety.is_estopped(),
        "scoring does not leave the e-stop"
    );
    let recs = TrialLog::new(path).load().unwrap();
    assert_eq!(recs.len(), 1);
    assert_eq!(recs[0].outcome, TrialOutcome::Intervention);
    assert_eq!(recs[0].note, "hand in the way");
    assert_eq!(recs[0].reason.as_deref(), Some("operator e-stop"));
    assert_eq!(
        (snap.results[0].interventions, snap.results[0].successes),
        (1, 0)
    );
}

#[test]
fn aborting_a_trial_parks_and_logs_an_aborted_failure() {
    let st = shared();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.trials.jsonl");
    let mut lp = policy_loop(&path, &st);
    lp.handle(Command::AbortTrial);
    let snap = lp.snapshot();
    assert_eq!(
        snap.safety,
        SafetyState::Parking,
        "a controlled stop, not an e-stop"
    );
    assert!(
        st.lock().unwrap().torque,
        "parking keeps torque on until the rest pose"
    );
    assert_eq!(
        snap.pending_trial.as_ref().and_then(|p| p.stopped.clone()),
        Some((TrialOutcome::Fail, "aborted by the operator".to_string()))
    );
    let recs = TrialLog::new(path.clone()).load().unwrap();
    assert_eq!(recs.len(), 1);
    assert_eq!(recs[0].outcome, TrialOutcome::Fail);
    assert!(recs[0].aborted);
    let c = &snap.results[0];
    assert_eq!(
        (c.trials, c.successes, c.interventions, c.aborted),
        (1, 0, 0, 1)
    );
    for _ in 0..300 {
        if lp.snapshot().safety == SafetyState::Disarmed {
            break;
        }
        lp.tick();
    }
    assert_eq!(lp.snapshot().safety, SafetyState::Disarmed, "parked");
    assert!(!st.lock().unwrap().torque, "torque off once parked");
    // nothing is running now: nothing more is logged
    lp.handle(Command::AbortTrial);
    assert_eq!(TrialLog::new(path).load().unwrap().len(), 1);
}
