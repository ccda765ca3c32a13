//! Issue E's must-show on the Feetech emulator: a control loop whose follower is a real
//! `SerialArm` SO-101 driver talking through a pty to the emulated STS3215 bus. Arm teleop,
//! run, e-stop: every servo gets a Torque_Enable = 0 write within one control period of the
//! last goal, no goal write follows it, and the latch holds until AcknowledgeEStop then
//! ResetEStop.

mod common;

use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use common::emulated::{emulator, save_calibration, so101_with_calibration_written, SO_CAL};
use pact::control::snapshot::{ArmedMode, Command, SafetyState};
use pact::control::ControlLoop;
use pact::robot::bench::{Bench, WallClock};
use pact::robot::protocol::Protocol;
use pact::robot::{Joints, Leader, RobotError};
use pact::session::Session;

/// A leader the test moves by hand.
struct HandLeader(Arc<Mutex<Joints>>);

impl Leader for HandLeader {
    fn describe(&self) -> String {
        "hand leader".into()
    }
    fn connect(&mut self) -> Result<(), RobotError> {
        Ok(())
    }
    fn read(&mut self) -> Result<Joints, RobotError> {
        Ok(*self.0.lock().unwrap())
    }
    fn disconnect(&mut self) -> Result<(), RobotError> {
        Ok(())
    }
}

#[test]
fn estop_cuts_torque_on_every_emulated_servo_and_stays_latched() {
    let dir = tempfile::tempdir().unwrap();
    save_calibration(dir.path(), "emu", SO_CAL);
    let emu = emulator(Protocol::Feetech, |_| {});
    // The emulator stamps packets in seconds since it started, which was before `spawned`:
    // `spawned.elapsed()` never exceeds the emulator's own clock, so a latency measured
    // from it is never under-estimated.
    let spawned = std::time::Instant::now();

    let arm = so101_with_calibration_written(&emu);

    let text = format!(
        "[session]\nname = \"emu\"\nbackend = \"so101\"\nfps = 30\nteleop_fps = 30\n\
         episode_time_s = 5.0\nreset_time_s = 0\nepisodes = 1\n\
         [robot]\nport = \"{}\"\nid = \"emu\"\ncalibration_dir = \"{}\"\n\
         [safety]\nmax_relative_target = 10.0\narm_distance = 8.0\n",
        emu.port(),
        dir.path().display()
    );
    let session = Session::parse(&text, Path::new("emu.toml")).unwrap();
    let leader = Arc::new(Mutex::new([0.0f32; 6]));
    let bench = Bench {
        follower: Box::new(arm),
        leader: Some(Box::new(HandLeader(leader.clone()))),
        cameras: Vec::new(),
        clock: Box::new(WallClock::new()),
        oracle: None,
        backend: "so101 (emulated)".into(),
    };
    let mut lp = ControlLoop::new(bench, session).unwrap();
    let period = lp.period();
    // The leader starts where the follower is, then moves slowly: goals stream to the bus.
    let start = lp.snapshot().joints.follower;
    *leader.lock().unwrap() = start;
    lp.handle(Command::Arm(ArmedMode::Teleop));
    let snap = lp.snapshot();
    assert!(snap.safety.is_armed(), "{:?}", snap.preflight_failures);
    for i in 0..20 {
        let mut l = start;
        l[0] += i as f32 * 0.5;
        l[5] = (start[5] + i as f32).min(100.0);
        *leader.lock().unwrap() = l;
        lp.tick();
    }
    let before = emu.torque_records();
    assert_eq!(before.len(), 6);
    for (id, rec) in &before {
        assert!(rec.last_goal_write.is_some(), "servo {id} never got a goal");
        assert_eq!(rec.last_torque_write.map(|t| t.0), Some(1), "servo {id}");
    }

    // The request on the emulator's clock, a lower bound (see `spawned`).
    let requested_at = spawned.elapsed().as_secs_f64();
    lp.handle(Command::estop_now());
    let snap = lp.snapshot();
    assert!(snap.safety.is_estopped());
    let latency_ms = snap
        .stats
        .estop_latency_ms
        .expect("the loop measures the e-stop");
    assert!(
        latency_ms < period * 1000.0,
        "torque-off took {latency_ms:.1} ms"
    );
    // Keep ticking: the latched loop must not command the arm.
    for _ in 0..10 {
        lp.tick();
    }
    // SYNC_WRITE and broadcast writes have no reply: give the emulator time to apply them.
    std::thread::sleep(Duration::from_millis(200));
    let after = emu.torque_records();
    for (id, rec) in &after {
        let (value, t_off) = rec.last_torque_write.expect("torque write");
        assert_eq!(value, 0, "servo {id}: torque must be off");
        assert_eq!(rec.goal_writes_after_torque_off, 0, "servo {id}");
        let last_goal = rec.last_goal_write.unwrap();
        assert!(t_off > last_goal, "servo {id}");
        assert!(
            t_off - requested_at <= period,
            "servo {id}: torque off {:.1} ms after the request (period {:.1} ms)",
            (t_off - requested_at) * 1000.0,
            period * 1000.0
        );
        assert_eq!(emu.servo(*id).unwrap().get("Torque_Enable"), 0);
    }

    // Latched: reset without acknowledging and arming are both refused.
    lp.handle(Command::ResetEStop);
    assert!(lp.snapshot().safety.is_estopped());
    lp.handle(Command::Arm(ArmedMode::Teleop));
    assert!(lp.snapshot().safety.is_estopped());
    lp.tick();
    assert_eq!(emu.torque_records()[&1].goal_writes_after_torque_off, 0);
    lp.handle(Command::AcknowledgeEStop);
    assert!(matches!(
        lp.snapshot().safety,
        SafetyState::EStopped {
            acknowledged: true,
            ..
        }
    ));
    lp.handle(Command::ResetEStop);
    assert_eq!(lp.snapshot().safety, SafetyState::Disarmed);
    lp.close();
}
