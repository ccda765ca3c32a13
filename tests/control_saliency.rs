//! The live phase-saliency worker: it never blocks the loop (offers are rate-limited and
//! non-blocking), a PACT run in the sim fills `Snapshot::phase_saliency` with non-zero
//! gradients at the frames the policy saw, an ACT checkpoint reports "no phase input", and a
//! new trial starts an empty trace.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::sim_demos;
use pact::control::saliency_probe::{PhaseProbe, PROBE_INTERVAL};
use pact::control::snapshot::{ArmedMode, Command};
use pact::control::{ControlLoop, ControlOptions};
use pact::session::Session;

fn sim_session(episode_time: f64) -> Session {
    sim_demos::session("live", "feeding", 5, episode_time, 2)
}

fn record(root: &Path) {
    sim_demos::record(&sim_session(1.0), root);
}

/// A tiny model, one step.
fn train(data: &Path, out: &Path, pact: bool) {
    sim_demos::train(data, out, sim_demos::tiny_options(pact, 9), 1);
}

fn wait_for(mut f: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(20) {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    false
}

#[test]
fn live_phase_saliency_runs_off_the_loop() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("demos");
    record(&data);
    let (pact_dir, act_dir) = (dir.path().join("pact"), dir.path().join("act"));
    train(&data, &pact_dir, true);
    train(&data, &act_dir, false);

    // ACT: the worker says there is no phase input and never takes offers.
    let mut act = PhaseProbe::spawn(&act_dir).unwrap();
    assert!(wait_for(|| {
        act.poll();
        act.view().no_phase_input
    }));
    assert!(!act.due(Instant::now()));

    // PACT in the sim loop. Its phase is frame / the episode length it was trained with (the
    // session's 300 frames only when the checkpoint does not say).
    let phase_len = pact::policy::load_policy(&pact_dir)
        .unwrap()
        .spec()
        .max_episode_length
        .unwrap_or(300) as f32;
    let s = sim_session(10.0);
    let bench = pact::control::bench::sim::build_sim_bench(&s).unwrap();
    let opts = ControlOptions {
        policy: Some(pact::policy::load_policy(&pact_dir).unwrap()),
        policy_dir: Some(pact_dir.clone()),
        live_saliency: true,
        trials_path: None,
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(bench, s, opts).unwrap();
    assert!(lp.snapshot().phase_saliency.is_some());
    lp.handle(Command::Arm(ArmedMode::Policy));
    assert!(
        lp.snapshot().safety.is_armed(),
        "{:?}",
        lp.snapshot().preflight_failures
    );
    let got = wait_for(|| {
        lp.tick();
        std::thread::sleep(Duration::from_millis(20));
        lp.snapshot()
            .phase_saliency
            .as_ref()
            .is_some_and(|v| v.points.len() >= 2)
    });
    let snap = lp.snapshot();
    let v = snap.phase_saliency.as_ref().unwrap();
    assert!(got, "no live points: {v:?}");
    assert!(v.error.is_none() && !v.no_phase_input, "{v:?}");
    let frame_now = snap.phase.frame;
    for p in &v.points {
        assert!(p.gradient.is_finite() && p.gradient != 0.0, "{p:?}");
        assert!(p.frame < frame_now, "{p:?} at frame {frame_now}");
        assert!(
            (p.phase - (p.frame as f32 / phase_len).min(1.0)).abs() < 1e-6,
            "{p:?}: phase should be frame / {phase_len}"
        );
    }
    // Offers are at least PROBE_INTERVAL apart in wall time: frames differ accordingly.
    assert!(v.points[1].frame > v.points[0].frame);
    assert!(PROBE_INTERVAL >= Duration::from_millis(100));
    lp.close();
}

#[test]
fn offers_never_block_and_are_rate_limited() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("demos");
    record(&data);
    let pact_dir = dir.path().join("pact");
    train(&data, &pact_dir, true);
    let episodes = sim_demos::episodes(&data);
    let ep = &episodes[0];
    let input = |t: usize| pact::policy::PolicyInput {
        state: ep.states[t].clone(),
        images: vec![("top".into(), ep.images[0].1[t].clone())],
        phase: t as f32 / 30.0,
        env_state: None,
    };
    let mut probe = PhaseProbe::spawn(&pact_dir).unwrap();
    let now = Instant::now();
    let t0 = Instant::now();
    probe.offer(3, input(3), now);
    // A second offer inside the interval is dropped.
    assert!(!probe.due(now + PROBE_INTERVAL / 2));
    probe.offer(4, input(4), now + PROBE_INTERVAL / 2);
    assert!(t0.elapsed() < Duration::from_millis(50), "offer blocked");
    assert!(wait_for(|| {
        probe.poll();
        !probe.view().points.is_empty()
    }));
    std::thread::sleep(Duration::from_millis(200));
    probe.poll();
    let v = probe.view();
    assert_eq!(v.points.len(), 1, "{v:?}");
    assert_eq!(v.points[0].frame, 3);
    assert!(probe.due(now + PROBE_INTERVAL));
    // A new trial clears the trace.
    probe.reset();
    assert!(probe.view().points.is_empty());
}
