//! SO-101 and Koch follower/leader drivers end-to-end through a pty against the emulator:
//! configure step, calibration write and mismatch refusal, normalised goals and reads, leader
//! reads, torque off at connect and on only when asked (goal = present first), disconnect =
//! torque off + unlock on every servo, and the fault flags (a follower holding torque cuts it
//! on the first read that fails).

#![allow(clippy::needless_range_loop)]

mod common;

use std::path::Path;
use std::time::Duration;

use common::emulated::{calibrated_so101, calibration, emulator, fast, KOCH_CAL, SO_CAL};
use pact::robot::calibration::{self, NormMode};
use pact::robot::emulator::{Emulator, EmulatorConfig};
use pact::robot::protocol::Protocol;
use pact::robot::serial_arm::SerialArm;
use pact::robot::{koch, so_arm, Follower, Leader, RobotError, ServoErrorBits};

#[test]
fn so101_follower_configures_moves_and_reads() {
    let emu = emulator(Protocol::Feetech, |_| {});
    // Phase bit 4 set on one servo: configure clears it.
    emu.with_servo(4, |s| s.set("Phase", 12 | 0x10));
    let mut arm = calibrated_so101(&emu);
    for id in 1..=6 {
        let s = emu.servo(id).unwrap();
        assert_eq!(s.get("Return_Delay_Time"), 0);
        assert_eq!(s.get("Acceleration"), 254);
        assert_eq!(s.get("Maximum_Acceleration"), 254);
        assert_eq!(s.get("P_Coefficient"), 16);
        assert_eq!(s.get("D_Coefficient"), 32);
        assert_eq!(s.get("Phase") & 0x10, 0);
        assert_eq!(
            (s.get("Torque_Enable"), s.get("Lock")),
            (0, 0),
            "connects limp"
        );
        assert_eq!(s.get("Homing_Offset"), SO_CAL[id as usize - 1].0 as i32);
    }
    let g = emu.servo(6).unwrap();
    assert_eq!(
        (
            g.get("Max_Torque_Limit"),
            g.get("Protection_Current"),
            g.get("Overload_Torque")
        ),
        (500, 250, 25)
    );
    assert!(!arm.torque_enabled());
    // Torque on holds the present pose: every goal register is set to the present position
    // before Torque_Enable goes to 1.
    // Put every shaft somewhere inside its calibrated range (the firmware clamps goals to
    // it, so a shaft outside would move once driven).
    for (i, (off, lo, hi)) in SO_CAL.iter().enumerate() {
        let present = lo + (hi - lo) * (i as i64 + 1) / 8;
        emu.with_servo(i as u8 + 1, |s| s.move_by_hand((present + off) as f64));
    }
    arm.set_torque(true).unwrap();
    assert!(arm.torque_enabled());
    for id in 1..=6 {
        let s = emu.servo(id).unwrap();
        assert_eq!(
            (s.get("Torque_Enable"), s.get("Lock")),
            (1, 1),
            "servo {id}"
        );
        assert_eq!(
            s.get("Goal_Position"),
            s.get("Present_Position"),
            "servo {id}"
        );
    }
    let goal = [10.5, -20.0, 15.0, 5.0, 30.0, 40.0];
    let sent = arm.send_action(&goal).unwrap();
    assert_eq!(sent, goal);
    std::thread::sleep(Duration::from_millis(900));
    // SYNC_WRITE has no reply: check the register once the emulator has had time to apply it.
    assert_eq!(
        emu.servo(1).unwrap().get("Goal_Position"),
        2045,
        "DEG 10.5 → raw 2045 (spec §4.4)"
    );
    let obs = Follower::read(&mut arm).unwrap();
    for j in 0..6 {
        let c = calibration(SO_CAL).motors[j].1;
        let mode = if j == 5 {
            NormMode::Range0_100
        } else {
            NormMode::Degrees
        };
        let want = calibration::normalize(
            calibration::unnormalize(goal[j] as f64, &c, mode, true),
            &c,
            mode,
            true,
        );
        assert!(
            (obs.position[j] as f64 - want).abs() < 0.3,
            "joint {j}: {} vs {want}",
            obs.position[j]
        );
        assert!(obs.health[j].voltage_v > 5.0 && obs.health[j].temperature_c > 10.0);
    }
    // Goals beyond the calibrated range are clamped by the driver.
    let far = arm
        .send_action(&[500.0, 0.0, 0.0, 0.0, 0.0, 150.0])
        .unwrap();
    assert!((far[0] - 92.527).abs() < 0.01 && far[5] == 100.0, "{far:?}");
    Follower::disconnect(&mut arm).unwrap();
    for (id, rec) in emu.torque_records() {
        assert_eq!(rec.last_torque_write.map(|t| t.0), Some(0), "servo {id}");
        assert_eq!(rec.goal_writes_after_torque_off, 0);
        assert_eq!(emu.servo(id).unwrap().get("Lock"), 0);
    }
    assert!(matches!(
        Follower::read(&mut arm),
        Err(RobotError::Disconnected(_))
    ));
}

#[test]
fn calibration_mismatch_refuses_to_arm_and_names_the_motor() {
    let emu = emulator(Protocol::Feetech, |_| {});
    let spec = so_arm::follower(so_arm::SoVariant::So101, true);
    let mut arm = SerialArm::new(spec, &emu.port(), 1_000_000, calibration(SO_CAL)).unwrap();
    fast(&mut arm);
    let e = Follower::connect(&mut arm).unwrap_err().to_string();
    assert!(
        e.contains("shoulder_pan") && e.contains("Homing_Offset is 0, file says -1399"),
        "{e}"
    );
    assert!(!arm.torque_enabled());
    assert!((1..=6).all(|id| emu.servo(id).unwrap().get("Torque_Enable") == 0));
    // Wrong model number.
    let emu = emulator(Protocol::Feetech, |c| c.model_number = Some(1284));
    let spec = so_arm::follower(so_arm::SoVariant::So101, true);
    let mut arm = SerialArm::new(spec, &emu.port(), 1_000_000, calibration(SO_CAL)).unwrap();
    fast(&mut arm);
    let e = Follower::connect(&mut arm).unwrap_err().to_string();
    assert!(e.contains("model 1284"), "{e}");
    // A missing servo.
    let mut cfg = EmulatorConfig::new(Protocol::Feetech, vec![1, 2, 3, 4, 5]);
    cfg.seed = 1;
    let emu = Emulator::spawn(cfg).unwrap();
    let spec = so_arm::follower(so_arm::SoVariant::So101, true);
    let mut arm = SerialArm::new(spec, &emu.port(), 1_000_000, calibration(SO_CAL)).unwrap();
    fast(&mut arm);
    let e = Follower::connect(&mut arm).unwrap_err().to_string();
    assert!(e.contains("gripper") && e.contains("id 6"), "{e}");
}

#[test]
fn so101_faults_error_bits_drops_and_unplug() {
    let emu = emulator(Protocol::Feetech, |c| {
        c.unplug_after = Some(Duration::from_millis(1500))
    });
    let mut arm = calibrated_so101(&emu);
    emu.set_faults(0.0, 0.0, 0x20);
    let obs = Follower::read(&mut arm).unwrap();
    assert!(obs
        .health
        .iter()
        .all(|h| h.error_bits & ServoErrorBits::OVERLOAD != 0));
    emu.set_faults(0.0, 0.0, 0);
    arm.set_torque(true).unwrap();
    assert!((1..=6).all(|id| emu.servo(id).unwrap().get("Torque_Enable") == 1));
    emu.set_faults(1.0, 0.0, 0);
    assert!(matches!(
        Follower::read(&mut arm),
        Err(RobotError::Timeout { .. })
    ));
    assert!(
        !arm.torque_enabled(),
        "the first failed read while holding torque cuts it"
    );
    // The cut is a broadcast that needs no reply: it reached every servo.
    std::thread::sleep(Duration::from_millis(100));
    assert!((1..=6).all(|id| emu.servo(id).unwrap().get("Torque_Enable") == 0));
    for _ in 0..5 {
        assert!(Follower::read(&mut arm).is_err());
    }
    assert!(arm.error_counters().iter().all(|&c| c > 0));
    emu.set_faults(0.0, 0.3, 0);
    let ok = (0..10).filter(|_| Follower::read(&mut arm).is_ok()).count();
    assert!(ok > 0, "corrupted replies are retried");
    while emu.is_running() {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(matches!(
        Follower::read(&mut arm),
        Err(RobotError::Disconnected(_))
    ));
}

#[test]
fn so101_leader_reads_hand_motion_with_torque_off() {
    let emu = emulator(Protocol::Feetech, |_| {});
    let spec = so_arm::leader(so_arm::SoVariant::So101, true);
    let mut arm = SerialArm::new(spec, &emu.port(), 1_000_000, calibration(SO_CAL)).unwrap();
    fast(&mut arm);
    arm.open().unwrap();
    arm.write_calibration().unwrap();
    Leader::connect(&mut arm).unwrap();
    assert!((1..=6).all(|id| emu.servo(id).unwrap().get("Torque_Enable") == 0));
    // Move shoulder_pan by hand so Present_Position reads 2047: 10.593407° (spec §4.4).
    emu.with_servo(1, |s| s.move_by_hand((2047 - 1399) as f64));
    let q = Leader::read(&mut arm).unwrap();
    assert!((q[0] - 10.593407).abs() < 1e-4, "{q:?}");
    assert!(
        arm.send_action(&[0.0; 6]).is_err(),
        "a leader cannot be driven"
    );
    Leader::disconnect(&mut arm).unwrap();
}

#[test]
fn koch_follower_and_leader_end_to_end() {
    let emu = emulator(Protocol::Dynamixel, |c| c.model_number = Some(1060));
    let spec = koch::follower(false);
    let mut arm = SerialArm::new(spec, &emu.port(), 1_000_000, calibration(KOCH_CAL)).unwrap();
    fast(&mut arm);
    arm.open().unwrap();
    arm.write_calibration().unwrap();
    Follower::connect(&mut arm).unwrap();
    assert!((1..=6).all(|id| emu.servo(id).unwrap().get("Torque_Enable") == 0));
    assert!(!arm.torque_enabled(), "a Koch follower connects limp too");
    arm.set_torque(true).unwrap();
    assert!((1..=6).all(|id| emu.servo(id).unwrap().get("Torque_Enable") == 1));
    let elbow = emu.servo(3).unwrap();
    assert_eq!(
        (elbow.get("Position_P_Gain"), elbow.get("Position_D_Gain")),
        (1500, 600)
    );
    assert_eq!(elbow.get("Operating_Mode"), 4);
    assert_eq!(emu.servo(6).unwrap().get("Operating_Mode"), 5);
    assert!((1..=6).all(|id| emu.servo(id).unwrap().get("Return_Delay_Time") == 0));
    let goal = [0.0, 50.0, -50.0, 20.0, 0.0, 60.0];
    arm.send_action(&goal).unwrap();
    std::thread::sleep(Duration::from_millis(900));
    let obs = Follower::read(&mut arm).unwrap();
    for j in 0..6 {
        assert!(
            (obs.position[j] - goal[j]).abs() < 0.5,
            "joint {j}: {:?}",
            obs.position
        );
    }
    emu.set_faults(0.0, 0.0, 0x20);
    let obs = Follower::read(&mut arm).unwrap();
    assert!(
        obs.health[0].error_bits & ServoErrorBits::OVERLOAD != 0,
        "alert → Hardware_Error_Status overload"
    );
    emu.set_faults(0.0, 0.0, 0);
    Follower::disconnect(&mut arm).unwrap();
    assert!(emu
        .torque_records()
        .values()
        .all(|r| r.last_torque_write.map(|t| t.0) == Some(0)));

    let emu = emulator(Protocol::Dynamixel, |c| c.model_number = Some(1190));
    let mut leader = SerialArm::new(
        koch::leader(),
        &emu.port(),
        1_000_000,
        calibration(KOCH_CAL),
    )
    .unwrap();
    fast(&mut leader);
    leader.open().unwrap();
    leader.write_calibration().unwrap();
    Leader::connect(&mut leader).unwrap();
    assert_eq!(
        emu.servo(6).unwrap().get("Torque_Enable"),
        1,
        "gripper trigger held"
    );
    assert_eq!(emu.servo(1).unwrap().get("Torque_Enable"), 0);
    // Present = actual + offset: put lift at raw 2000 → (2000-1000)/2000*200-100 = 0.
    emu.with_servo(2, |s| s.move_by_hand(2000.0 - 512.0));
    let q = Leader::read(&mut leader).unwrap();
    assert!(q[1].abs() < 1e-4, "{q:?}");
    Leader::disconnect(&mut leader).unwrap();
}

#[test]
fn calibration_file_is_found_read_used_and_written_back_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("robots/so101_follower/bench.json");
    let cal = calibration(SO_CAL);
    cal.save(&path).unwrap();
    let original = std::fs::read_to_string(&path).unwrap();
    let emu = emulator(Protocol::Feetech, |_| {});
    let spec = so_arm::follower(so_arm::SoVariant::So101, true);
    let mut arm =
        SerialArm::from_calibration_id(spec, &emu.port(), 1_000_000, "bench", Some(dir.path()))
            .unwrap();
    fast(&mut arm);
    arm.open().unwrap();
    arm.write_calibration().unwrap();
    Follower::connect(&mut arm).unwrap();
    Follower::read(&mut arm).unwrap();
    arm.calibration().save(&path).unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), original);
    assert!(Path::new(&path).is_file());
}

#[test]
fn session_templates_parse() {
    for name in ["sessions/so101.toml", "sessions/koch.toml"] {
        let s =
            pact::session::Session::load(Path::new(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(
            s.robot.is_some() && s.leader.is_some() && s.cameras.len() == 2,
            "{name}"
        );
    }
}

#[test]
fn port_probe_recognises_emulated_arms() {
    use pact::robot::scan::{guess_arm, probe_port};
    let emu = emulator(Protocol::Feetech, |_| {});
    let r = probe_port(&emu.port(), &[1, 2, 3, 4, 5, 6], Duration::from_millis(10))
        .unwrap()
        .unwrap();
    assert_eq!(
        (r.protocol, r.baud, r.servos.len()),
        (Protocol::Feetech, 1_000_000, 6)
    );
    assert!(guess_arm(&r).contains("SO-100/SO-101"));
    let emu = emulator(Protocol::Dynamixel, |c| c.model_number = Some(1190));
    let r = probe_port(&emu.port(), &[1, 2, 3, 4, 5, 6], Duration::from_millis(10))
        .unwrap()
        .unwrap();
    assert!(guess_arm(&r).contains("Koch leader"), "{r:?}");
    assert!(probe_port("/dev/does-not-exist", &[1], Duration::from_millis(5)).is_err());
}
