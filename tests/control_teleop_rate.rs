//! The loop's rate follows the armed mode (issue C): plain Teleop runs at `session.teleop_fps`,
//! every other mode — and idle, and the park after teleop — at `session.fps`. Measured on the
//! real simulated bench with realtime off, so the period is read off the sim clock (each
//! snapshot's `t`), never wall time; the snapshot's nominal and achieved rates report it.

use pact::control::bench::expert::builtin_session;
use pact::control::snapshot::{ArmedMode, Command, SafetyState};
use pact::control::wiring::open_sink;
use pact::control::{ControlLoop, ControlOptions};
use pact::robot::sim::TaskKind;

/// Tick `n + 1` times; the sim-clock period of the last `n` ticks. A snapshot carries the
/// time its tick started, so the first tick after a mode change only closes the previous
/// period and is not counted.
fn periods(lp: &mut ControlLoop, n: usize) -> Vec<f64> {
    let mut out = Vec::with_capacity(n);
    lp.tick();
    let mut prev = lp.snapshot().t;
    for _ in 0..n {
        lp.tick();
        let t = lp.snapshot().t;
        out.push(t - prev);
        prev = t;
    }
    out
}

fn assert_all_near(periods: &[f64], want: f64, what: &str) {
    for (i, p) in periods.iter().enumerate() {
        assert!(
            (p - want).abs() < 1e-6,
            "{what}: tick {i} took {p:.6} s on the sim clock, want {want:.6} s"
        );
    }
}

#[test]
fn plain_teleop_runs_at_teleop_fps_and_record_at_the_session_fps() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = builtin_session(TaskKind::Feeding);
    s.sim.as_mut().unwrap().realtime = false;
    s.session.fps = 30;
    s.session.teleop_fps = 60;
    s.session.episode_time_s = 2.0;
    s.session.reset_time_s = 0.0;
    s.session.episodes = 1;
    s.safety.park_time_s = 0.2;
    let bench = pact::control::bench::sim::build_sim_bench(&s).unwrap();
    let opts = ControlOptions {
        sink: Some(Box::new(
            open_sink(&s, Some(&dir.path().join("ds")), true).unwrap(),
        )),
        trials_path: Some(dir.path().join("t.jsonl")),
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(bench, s, opts).unwrap();

    // Idle: the session rate.
    assert_all_near(&periods(&mut lp, 5), 1.0 / 30.0, "idle");
    assert_eq!(lp.snapshot().stats.nominal_hz, 30.0);

    // Plain teleop: teleop_fps, reported as the nominal rate and reached on the sim clock.
    lp.handle(Command::Arm(ArmedMode::Teleop));
    let snap = lp.snapshot();
    assert_eq!(
        snap.safety,
        SafetyState::Armed(ArmedMode::Teleop),
        "{:?}",
        snap.preflight_failures
    );
    assert_eq!(lp.rate(), 60);
    assert_all_near(&periods(&mut lp, 90), 1.0 / 60.0, "teleop");
    let stats = &lp.snapshot().stats;
    assert_eq!(stats.nominal_hz, 60.0);
    assert!(
        (stats.achieved_hz - 60.0).abs() < 0.5,
        "achieved {:.2} Hz in teleop",
        stats.achieved_hz
    );
    assert!(lp
        .events()
        .iter()
        .any(|e| e.message.contains("armed: Teleop at 60 fps")));

    // Parking after teleop is not teleop: back to the session rate.
    lp.handle(Command::Park);
    assert_eq!(lp.snapshot().safety, SafetyState::Parking);
    assert_eq!(lp.rate(), 30);
    let mut parked = false;
    lp.tick();
    let mut prev = lp.snapshot().t;
    for _ in 0..30 {
        lp.tick();
        let p = lp.snapshot().t - prev;
        prev = lp.snapshot().t;
        assert!((p - 1.0 / 30.0).abs() < 1e-6, "parking tick took {p:.6} s");
        if lp.snapshot().safety == SafetyState::Disarmed {
            parked = true;
            break;
        }
    }
    assert!(parked, "the park ramp should end within 0.2 s");

    // Record: the session rate (the dataset's fps), whatever teleop_fps says.
    lp.handle(Command::Arm(ArmedMode::Record));
    let snap = lp.snapshot();
    assert_eq!(
        snap.safety,
        SafetyState::Armed(ArmedMode::Record),
        "{:?}",
        snap.preflight_failures
    );
    assert_eq!(lp.rate(), 30);
    assert_all_near(&periods(&mut lp, 45), 1.0 / 30.0, "record");
    let stats = &lp.snapshot().stats;
    assert_eq!(stats.nominal_hz, 30.0);
    assert!(
        (stats.achieved_hz - 30.0).abs() < 0.5,
        "achieved {:.2} Hz in record",
        stats.achieved_hz
    );
    // 46 ticks at 30 fps = 46 recorded frames (1.53 s of episode), none doubled by a 60 fps tick.
    assert_eq!(lp.snapshot().episode.frame, 46);
    lp.handle(Command::StopRecording);
    lp.close();
}
