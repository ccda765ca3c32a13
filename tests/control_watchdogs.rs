//! One test per watchdog with the fault injected into the mock bench, each ending in the
//! response `[safety]` specifies: hold (the goal is the observed position, or nothing when the
//! bus is down), park, or torque off (latched e-stop).

mod common;

use std::time::Duration;

use common::*;
use pact::control::snapshot::{ArmedMode, Command, SafetyState};
use pact::control::{ControlLoop, ControlOptions};
use pact::robot::ServoErrorBits;

fn sends(st: &Shared, from: usize) -> Vec<[f32; 6]> {
    calls(st)[from..]
        .iter()
        .filter_map(|(_, c)| match c {
            Call::Send(g) => Some(*g),
            _ => None,
        })
        .collect()
}

fn armed_teleop(st: &Shared, extra: &str) -> ControlLoop {
    let mut lp = ControlLoop::new(bench(st, true), session(extra)).unwrap();
    lp.handle(Command::Arm(ArmedMode::Teleop));
    assert!(lp.snapshot().safety.is_armed());
    st.lock().unwrap().leader = [5.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    lp.tick();
    lp
}

fn has_event(lp: &ControlLoop, needle: &str) -> bool {
    lp.snapshot()
        .events
        .iter()
        .any(|e| e.message.contains(needle))
}

#[test]
fn bus_failures_hold_then_cut_torque() {
    let st = shared();
    let mut lp = armed_teleop(
        &st,
        "[safety]\nbus_failures_to_hold = 2\nbus_failures_to_torque_off = 4\n",
    );
    st.lock().unwrap().fail_reads = u32::MAX;
    let n = calls(&st).len();
    for _ in 0..3 {
        lp.tick();
    }
    // Holding with no reading: nothing is sent.
    assert!(sends(&st, n).is_empty());
    assert!(lp.snapshot().safety.is_armed());
    assert!(has_event(&lp, "2 consecutive bus failures"));
    lp.tick();
    let snap = lp.snapshot();
    assert!(snap.safety.is_estopped(), "{:?}", snap.safety);
    assert!(!st.lock().unwrap().torque);
    assert_eq!(snap.stats.bus_errors, 4);
    assert!(has_event(&lp, "4 consecutive bus failures"));
}

#[test]
fn missed_deadline_holds_and_a_streak_estops() {
    let st = shared();
    let mut lp = armed_teleop(&st, "[safety]\ndeadline_misses_to_estop = 3\n");
    st.lock().unwrap().read_delay = Duration::from_millis(60); // period 33 ms × 1.5 = 50 ms
    lp.tick();
    assert!(lp.snapshot().safety.is_armed());
    assert!(has_event(&lp, "Deadline"));
    // The next tick holds: the goal is the observed position, not the leader.
    st.lock().unwrap().leader = [9.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let n = calls(&st).len();
    let before = st.lock().unwrap().position;
    lp.tick();
    assert_eq!(sends(&st, n), vec![before]);
    lp.tick();
    assert!(lp.snapshot().safety.is_estopped());
    assert_eq!(lp.snapshot().stats.missed_deadlines, 3);
    assert!(!st.lock().unwrap().torque);
}

#[test]
fn stale_camera_frame_holds_while_recording() {
    let st = shared();
    let opts = ControlOptions {
        sink: Some(Box::new(MemorySink::default())),
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(
        bench(&st, true),
        session("[safety]\nmax_frame_age_ms = 100\n"),
        opts,
    )
    .unwrap();
    lp.handle(Command::Arm(ArmedMode::Record));
    st.lock().unwrap().leader = [3.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    for _ in 0..3 {
        lp.tick();
    }
    assert_eq!(st.lock().unwrap().position[0], 3.0);
    let stall = st.lock().unwrap().time;
    st.lock().unwrap().camera_stall_after = Some(stall);
    for _ in 0..5 {
        lp.tick(); // 5 × 33 ms > 100 ms
    }
    st.lock().unwrap().leader = [8.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    lp.tick();
    let pos = st.lock().unwrap().position;
    assert_eq!(pos[0], 3.0, "arm kept following a stale scene: {pos:?}");
    assert!(has_event(&lp, "StaleFrame"), "{:?}", lp.snapshot().events);
    assert!(
        lp.snapshot().safety.is_armed(),
        "a stale frame holds, it does not stop"
    );
}

#[test]
fn overheating_servo_parks_the_arm() {
    let st = shared();
    let mut lp = armed_teleop(&st, "[safety]\nmax_temperature_c = 60\npark_time_s = 0.2\n");
    st.lock().unwrap().health[3].temperature_c = 66.0;
    lp.tick();
    assert_eq!(lp.snapshot().safety, SafetyState::Parking);
    assert!(has_event(&lp, "wrist_flex: temperature 66"));
    for _ in 0..10 {
        lp.tick();
    }
    assert_eq!(lp.snapshot().safety, SafetyState::Disarmed);
    assert!(!st.lock().unwrap().torque);
}

#[test]
fn overload_bit_cuts_torque() {
    let st = shared();
    let mut lp = armed_teleop(&st, "");
    st.lock().unwrap().health[1].error_bits = ServoErrorBits::OVERLOAD;
    lp.tick();
    let snap = lp.snapshot();
    match &snap.safety {
        SafetyState::EStopped { reason, .. } => {
            assert!(reason.contains("shoulder_lift"), "{reason}")
        }
        other => panic!("expected e-stop, got {other:?}"),
    }
    assert!(!st.lock().unwrap().torque);
}

#[test]
fn sustained_load_cuts_torque() {
    let st = shared();
    let mut lp = armed_teleop(&st, "[safety]\noverload_ticks = 4\nmax_load_pct = 80\n");
    st.lock().unwrap().health[0].load_pct = 95.0;
    for _ in 0..3 {
        lp.tick();
        assert!(lp.snapshot().safety.is_armed());
    }
    lp.tick();
    assert!(lp.snapshot().safety.is_estopped());
}

#[test]
fn inference_overrun_reuses_the_ensemble_or_holds_and_is_counted() {
    let st = shared();
    // A wall-paced bench (not simulated): the loop never waits for the 40 ms model.
    let opts = ControlOptions {
        policy: Some(Box::new(ConstPolicy::new(30.0, Duration::from_millis(40)))),
        trials_path: Some(tempfile::tempdir().unwrap().keep().join("t.jsonl")),
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(bench(&st, false), session(""), opts).unwrap();
    lp.handle(Command::Arm(ArmedMode::Policy));
    assert!(
        lp.snapshot().safety.is_armed(),
        "{:?}",
        lp.snapshot().preflight_failures
    );
    let mut ticks = 0;
    while lp.snapshot().stats.inference_overruns == 0 && ticks < 200 {
        lp.tick();
        ticks += 1;
        std::thread::sleep(Duration::from_millis(2));
    }
    let snap = lp.snapshot();
    assert!(snap.stats.inference_overruns > 0);
    assert!(snap
        .events
        .iter()
        .any(|e| e.message.contains("InferenceOverrun")));
    assert!(
        snap.safety.is_armed(),
        "an overrun holds or reuses, it does not stop"
    );
    // Chunks did arrive and were executed, clamped.
    let p = st.lock().unwrap().position;
    assert!(p[0] > 0.0 && p[0] <= 30.0, "{p:?}");
}
