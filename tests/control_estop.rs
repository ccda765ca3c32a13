//! E-stop key sequences on the control loop with a recording mock follower: arm → run →
//! e-stop → EStopped, torque off within one control period, no goal after it, latched until
//! the two-step reset, which lands in Disarmed without motion. Pre-flight refusal with a diff.

mod common;

use std::time::{Duration, Instant};

use common::*;
use pact::control::snapshot::{ArmedMode, Command, SafetyState};
use pact::control::{spawn, ControlLoop};

fn wait_until(
    rx: &mut tokio::sync::watch::Receiver<std::sync::Arc<pact::control::Snapshot>>,
    what: impl Fn(&pact::control::Snapshot) -> bool,
) -> bool {
    let deadline = Instant::now() + Duration::from_secs(5);
    while Instant::now() < deadline {
        if what(&rx.borrow_and_update()) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    false
}

#[test]
fn estop_in_the_threaded_loop_cuts_torque_within_one_period_and_latches() {
    let st = shared();
    let mut b = bench(&st, false);
    b.clock = Box::new(Wall(Instant::now()));
    let handle = spawn(b, session("")).unwrap();
    let mut rx = handle.snapshots.clone();
    handle
        .commands
        .send(Command::Arm(ArmedMode::Teleop))
        .unwrap();
    assert!(wait_until(&mut rx, |s| s.safety
        == SafetyState::Armed(ArmedMode::Teleop)));
    // Let it run: the leader moves, goals flow.
    st.lock().unwrap().leader = [5.0, 0.0, 0.0, 0.0, 0.0, 50.0];
    std::thread::sleep(Duration::from_millis(150));
    // Press e-stop at an arbitrary point mid-period.
    std::thread::sleep(Duration::from_millis(7));
    let pressed = Instant::now();
    handle
        .commands
        .send(Command::EStop { at: Some(pressed) })
        .unwrap();
    assert!(wait_until(&mut rx, |s| s.safety.is_estopped()));
    let period = Duration::from_secs_f64(1.0 / 30.0);
    let calls = calls(&st);
    let (off_at, _) = calls
        .iter()
        .find(|(t, c)| *t >= pressed && *c == Call::Torque(false))
        .expect("torque-off write after the e-stop");
    let latency = off_at.duration_since(pressed);
    assert!(
        latency < period,
        "torque off after {latency:?}, period {period:?}"
    );
    let snap = rx.borrow().clone();
    let shown = snap.stats.estop_latency_ms.expect("latency shown");
    assert!(shown < period.as_secs_f64() * 1000.0, "{shown} ms");
    assert!(snap
        .events
        .iter()
        .any(|e| e.message.contains("E-STOP") && e.message.contains("ms")));

    // Latched: arming, a one-step reset and parking are refused; no goal is ever sent again.
    for cmd in [
        Command::Arm(ArmedMode::Teleop),
        Command::ResetEStop,
        Command::Park,
    ] {
        handle.commands.send(cmd).unwrap();
    }
    std::thread::sleep(Duration::from_millis(120));
    assert!(rx.borrow().safety.is_estopped());
    handle.commands.send(Command::AcknowledgeEStop).unwrap();
    handle.commands.send(Command::ResetEStop).unwrap();
    assert!(wait_until(&mut rx, |s| s.safety == SafetyState::Disarmed));
    std::thread::sleep(Duration::from_millis(100));
    handle.commands.send(Command::Shutdown).unwrap();
    handle.join().unwrap();
    let calls = common::calls(&st);
    let sends_after: Vec<_> = calls
        .iter()
        .filter(|(t, c)| *t >= *off_at && matches!(c, Call::Send(_) | Call::Torque(true)))
        .collect();
    assert!(
        sends_after.is_empty(),
        "goal or torque-on after the e-stop: {sends_after:?}"
    );
    assert!(!st.lock().unwrap().torque);
}

#[test]
fn estop_is_handled_before_other_queued_commands() {
    let st = shared();
    let mut lp = ControlLoop::new(bench(&st, true), session("")).unwrap();
    lp.handle(Command::Arm(ArmedMode::Teleop));
    lp.tick();
    let before = calls(&st).len();
    lp.handle_all(vec![
        Command::Park,
        Command::NextEpisode,
        Command::EStop { at: None },
    ]);
    let after = calls(&st);
    assert_eq!(
        after[before].1,
        Call::Torque(false),
        "{:?}",
        &after[before..]
    );
    assert!(lp.snapshot().safety.is_estopped());
}

#[test]
fn estop_from_every_armed_mode_and_parking_cuts_torque_and_stops_goals() {
    for mode in [ArmedMode::Teleop, ArmedMode::Policy, ArmedMode::Record] {
        let st = shared();
        let opts = pact::control::ControlOptions {
            policy: Some(Box::new(ConstPolicy::new(20.0, Duration::ZERO))),
            sink: Some(Box::new(MemorySink::default())),
            trials_path: Some(tempfile::tempdir().unwrap().keep().join("t.jsonl")),
            ..Default::default()
        };
        let mut lp = ControlLoop::with_options(bench(&st, true), session(""), opts).unwrap();
        lp.handle(Command::Arm(mode));
        assert_eq!(
            lp.snapshot().safety,
            SafetyState::Armed(mode),
            "{:?}",
            lp.snapshot().preflight_failures
        );
        for _ in 0..5 {
            lp.tick();
        }
        lp.handle(Command::EStop { at: None });
        let n = calls(&st).len();
        for _ in 0..10 {
            lp.tick();
        }
        let later = &calls(&st)[n..];
        assert!(
            later.iter().all(|(_, c)| matches!(c, Call::Read)),
            "{mode:?}: {later:?}"
        );
        assert!(!st.lock().unwrap().torque);
    }
    // Parking too.
    let st = shared();
    let mut lp = ControlLoop::new(bench(&st, true), session("")).unwrap();
    lp.handle(Command::Arm(ArmedMode::Teleop));
    lp.tick();
    lp.handle(Command::Park);
    lp.tick();
    assert_eq!(lp.snapshot().safety, SafetyState::Parking);
    lp.handle(Command::EStop { at: None });
    assert!(lp.snapshot().safety.is_estopped());
    assert!(!st.lock().unwrap().torque);
}

#[test]
fn parking_ramps_to_rest_then_cuts_torque() {
    let st = shared();
    st.lock().unwrap().position = [0.0; 6];
    let mut lp =
        ControlLoop::new(bench(&st, true), session("[safety]\npark_time_s = 0.5\n")).unwrap();
    lp.handle(Command::Arm(ArmedMode::Teleop));
    st.lock().unwrap().leader = [6.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    for _ in 0..5 {
        lp.tick();
    }
    assert_eq!(st.lock().unwrap().position[0], 6.0);
    lp.handle(Command::Park);
    for _ in 0..30 {
        lp.tick();
    }
    assert_eq!(lp.snapshot().safety, SafetyState::Disarmed);
    let s = st.lock().unwrap();
    assert!(
        s.position[0].abs() < 1e-3,
        "parked at the rest pose (where it was armed): {:?}",
        s.position
    );
    assert!(!s.torque);
}

#[test]
fn preflight_mismatch_shows_the_diff_and_refuses_to_arm() {
    let st = shared();
    let mut policy = ConstPolicy::new(0.0, Duration::ZERO);
    policy.spec.cameras = vec![("top".into(), [3, 96, 128]), ("wrist".into(), [3, 4, 6])];
    policy.spec.fps = Some(50);
    let opts = pact::control::ControlOptions {
        policy: Some(Box::new(policy)),
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(bench(&st, true), session(""), opts).unwrap();
    lp.handle(Command::Arm(ArmedMode::Policy));
    let snap = lp.snapshot();
    assert_eq!(snap.safety, SafetyState::Disarmed);
    assert_eq!(
        snap.preflight_failures,
        vec![
            "fps: model 50 | session 30",
            "camera `top`: model 3x96x128 | bench 3x4x6",
            "camera `wrist`: model expects it | bench has no such camera (have: top, side)",
            "camera `side`: model does not use it | bench has it",
        ]
    );
    assert!(snap
        .events
        .iter()
        .any(|e| e.message.starts_with("pre-flight refused to arm Policy")));
    assert!(!st.lock().unwrap().torque);
    assert!(!calls(&st).iter().any(|(_, c)| matches!(c, Call::Send(_))));

    // Teleop with the leader far away is refused too, naming the joint.
    st.lock().unwrap().leader = [0.0, 0.0, 25.0, 0.0, 0.0, 0.0];
    lp.handle(Command::Arm(ArmedMode::Teleop));
    let snap = lp.snapshot();
    assert_eq!(snap.safety, SafetyState::Disarmed);
    assert!(
        snap.preflight_failures[0].starts_with("leader: elbow_flex is 25.0 away"),
        "{:?}",
        snap.preflight_failures
    );
}

#[test]
fn first_teleop_command_is_clamped_from_the_observed_position() {
    let st = shared();
    let mut lp =
        ControlLoop::new(bench(&st, true), session("[safety]\narm_distance = 50.0\n")).unwrap();
    st.lock().unwrap().leader = [40.0, -30.0, 0.0, 0.0, 0.0, 0.0];
    lp.handle(Command::Arm(ArmedMode::Teleop));
    lp.tick();
    let sent: Vec<_> = calls(&st)
        .into_iter()
        .filter_map(|(_, c)| match c {
            Call::Send(g) => Some(g),
            _ => None,
        })
        .collect();
    assert_eq!(sent[0], [10.0, -10.0, 0.0, 0.0, 0.0, 0.0]);
}

#[test]
fn dropping_the_loop_cuts_torque() {
    let st = shared();
    {
        let mut lp = ControlLoop::new(bench(&st, true), session("")).unwrap();
        lp.handle(Command::Arm(ArmedMode::Teleop));
        lp.tick();
        assert!(st.lock().unwrap().torque);
    }
    assert!(!st.lock().unwrap().torque);
    assert_eq!(calls(&st).last().unwrap().1, Call::Torque(false));
}
