//! `control::bench::build_bench` from session profiles: the simulated bench, an SO-101 follower + leader
//! and a Koch follower + leader against the in-process bus emulators (calibration files in a
//! temp dir), and bad sessions that must give a message naming the file and key, not a panic.

mod common;

use std::path::Path;

use common::emulated::{calibrated_emulator, calibration, KOCH_CAL, SO_CAL};
use pact::control::bench::{build_bench, BenchError};
use pact::robot::bench::Bench;
use pact::robot::clamp_to_limits;
use pact::robot::protocol::Protocol;
use pact::session::Session;

fn parse(text: &str, name: &str) -> Session {
    Session::parse(text, Path::new(name)).unwrap_or_else(|e| panic!("{e}"))
}

fn build_err(session: &Session) -> BenchError {
    match build_bench(session) {
        Ok(_) => panic!("the session should have been refused"),
        Err(e) => e,
    }
}

fn real_session(backend: &str, follower: &str, leader: Option<&str>, dir: &Path) -> String {
    let mut s = format!(
        "[session]\nname = \"t\"\nbackend = \"{backend}\"\n\n[robot]\nport = \"{follower}\"\nid = \"arm\"\ncalibration_dir = \"{}\"\n",
        dir.display()
    );
    if let Some(l) = leader {
        s.push_str(&format!(
            "\n[leader]\nport = \"{l}\"\nid = \"lead\"\ncalibration_dir = \"{}\"\n",
            dir.display()
        ));
    }
    s
}

/// Connect follower and leader, check they read the calibrated emulators, drive the follower.
fn exercise(bench: &mut Bench) {
    bench.follower.connect().expect("follower connects");
    assert!(!bench.follower.torque_enabled(), "connects limp (DISARMED)");
    bench.follower.set_torque(true).expect("torque on");
    let obs = bench.follower.read().expect("follower reads");
    assert!(obs.position.iter().all(|v| v.is_finite()));
    let leader = bench.leader.as_mut().expect("leader built");
    leader.connect().expect("leader connects");
    let lead = leader.read().expect("leader reads");
    assert!(lead.iter().all(|v| v.is_finite()));
    // Holding the present pose: the goal sent is the pose, clamped to the calibrated range.
    let sent = bench
        .follower
        .send_action(&obs.position)
        .expect("goal sent");
    let want = clamp_to_limits(&obs.position, &bench.follower.limits());
    for (a, b) in sent.iter().zip(want.iter()) {
        assert!((a - b).abs() < 1e-3, "holding goal {sent:?} vs {want:?}");
    }
    bench.follower.disconnect().expect("disconnect");
    assert!(!bench.follower.torque_enabled());
    assert!(bench.oracle.is_none());
    assert!(!bench.clock.is_simulated());
}

#[test]
fn sim_backend_builds_the_simulated_bench() {
    let s = parse(
        "[session]\nname = \"t\"\nbackend = \"sim\"\n\n[sim]\ntask = \"wiping\"\nrealtime = false\n",
        "sim.toml",
    );
    let mut bench = build_bench(&s).expect("sim bench");
    assert_eq!(bench.backend, "sim");
    assert!(bench.clock.is_simulated());
    assert!(bench.oracle.is_some());
    assert_eq!(bench.oracle.as_ref().unwrap().status().task, "wiping");
    bench.follower.connect().unwrap();
    bench.follower.read().unwrap();
}

#[test]
fn sim_errors_keep_file_and_key() {
    let s = parse(
        "[session]\nname = \"t\"\nbackend = \"sim\"\n\n[sim]\ntask = \"feeding\"\n\n[[cameras]]\nname = \"ceiling\"\nwidth = 64\nheight = 48\n",
        "sessions/sim-bad.toml",
    );
    let e = build_err(&s);
    assert_eq!(e.key, "cameras[0].name");
    assert!(e
        .to_string()
        .starts_with("sessions/sim-bad.toml: key `cameras[0].name`"));
}

#[test]
fn so101_follower_and_leader_against_the_feetech_emulator() {
    let dir = tempfile::tempdir().unwrap();
    calibration(SO_CAL)
        .save(&dir.path().join("robots/so101_follower/arm.json"))
        .unwrap();
    // The leader's file in LeRobot's older `so_leader` folder: both are searched.
    calibration(SO_CAL)
        .save(&dir.path().join("teleoperators/so_leader/lead.json"))
        .unwrap();
    let f = calibrated_emulator(Protocol::Feetech, None, SO_CAL);
    let l = calibrated_emulator(Protocol::Feetech, None, SO_CAL);
    let s = parse(
        &real_session("so101", &f.port(), Some(&l.port()), dir.path()),
        "so101.toml",
    );
    let mut bench = build_bench(&s).expect("so101 bench");
    assert_eq!(bench.backend, "so101");
    assert!(bench.cameras.is_empty());
    assert!(bench.follower.describe().starts_with("so101_follower"));
    exercise(&mut bench);
    // Disconnect left every follower servo limp.
    for id in 1..=6 {
        assert_eq!(f.servo(id).unwrap().get("Torque_Enable"), 0, "servo {id}");
    }
}

#[test]
fn koch_follower_and_leader_against_the_dynamixel_emulator() {
    let dir = tempfile::tempdir().unwrap();
    calibration(KOCH_CAL)
        .save(&dir.path().join("robots/koch_follower/arm.json"))
        .unwrap();
    calibration(KOCH_CAL)
        .save(&dir.path().join("teleoperators/koch_leader/lead.json"))
        .unwrap();
    let f = calibrated_emulator(Protocol::Dynamixel, Some(1060), KOCH_CAL);
    let l = calibrated_emulator(Protocol::Dynamixel, Some(1190), KOCH_CAL);
    let s = parse(
        &real_session("koch", &f.port(), Some(&l.port()), dir.path()),
        "koch.toml",
    );
    let mut bench = build_bench(&s).expect("koch bench");
    assert_eq!(bench.backend, "koch");
    assert!(bench
        .leader
        .as_ref()
        .unwrap()
        .describe()
        .starts_with("koch_leader"));
    exercise(&mut bench);
}

#[test]
fn follower_without_leader_is_allowed() {
    let dir = tempfile::tempdir().unwrap();
    calibration(SO_CAL)
        .save(&dir.path().join("arm.json"))
        .unwrap();
    let f = calibrated_emulator(Protocol::Feetech, None, SO_CAL);
    let s = parse(
        &real_session("so100", &f.port(), None, dir.path()),
        "so100.toml",
    );
    let mut bench = build_bench(&s).expect("so100 bench");
    assert!(bench.leader.is_none());
    bench.follower.connect().unwrap();
    bench.follower.read().unwrap();
}

#[test]
fn missing_port_names_file_key_and_fix() {
    let dir = tempfile::tempdir().unwrap();
    let s = parse(
        &real_session("so101", "/dev/ttyACM0-pact-missing", None, dir.path()),
        "sessions/so101.toml",
    );
    assert_eq!(
        build_err(&s).to_string(),
        "sessions/so101.toml: key `robot.port`: /dev/ttyACM0-pact-missing does not exist — run `pact ports`"
    );
}

#[test]
fn missing_leader_port_names_the_leader_key() {
    let dir = tempfile::tempdir().unwrap();
    calibration(SO_CAL)
        .save(&dir.path().join("arm.json"))
        .unwrap();
    let f = calibrated_emulator(Protocol::Feetech, None, SO_CAL);
    let s = parse(
        &real_session("so101", &f.port(), Some("/dev/pact-no-leader"), dir.path()),
        "s.toml",
    );
    let e = build_err(&s);
    assert_eq!(e.key, "leader.port");
    assert!(
        e.message.contains("/dev/pact-no-leader does not exist"),
        "{e}"
    );
}

#[test]
fn missing_calibration_names_the_id_key_and_the_searched_paths() {
    let dir = tempfile::tempdir().unwrap();
    let f = calibrated_emulator(Protocol::Feetech, None, SO_CAL);
    let s = parse(
        &real_session("so101", &f.port(), None, dir.path()),
        "s.toml",
    );
    let e = build_err(&s);
    assert_eq!(e.key, "robot.id");
    assert!(e.message.contains("arm.json"), "{e}");
    assert!(e.message.contains("so101_follower"), "{e}");
    assert!(e.message.contains("robot.calibration_dir"), "{e}");
}

#[test]
fn calibration_for_other_motors_is_refused_at_build() {
    let dir = tempfile::tempdir().unwrap();
    let mut cal = calibration(SO_CAL);
    cal.motors[2].0 = "elbow".to_string();
    cal.save(&dir.path().join("arm.json")).unwrap();
    let f = calibrated_emulator(Protocol::Feetech, None, SO_CAL);
    let s = parse(
        &real_session("so101", &f.port(), None, dir.path()),
        "s.toml",
    );
    let e = build_err(&s);
    assert_eq!(e.key, "robot.id");
    assert!(e.message.contains("elbow"), "{e}");
}

#[test]
fn camera_without_device_or_with_a_bad_one_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    calibration(SO_CAL)
        .save(&dir.path().join("arm.json"))
        .unwrap();
    let f = calibrated_emulator(Protocol::Feetech, None, SO_CAL);
    let base = real_session("so101", &f.port(), None, dir.path());
    let s = parse(
        &format!("{base}\n[[cameras]]\nname = \"top\"\nwidth = 640\nheight = 480\n"),
        "s.toml",
    );
    let e = build_err(&s);
    assert_eq!(e.key, "cameras[0].device");
    assert!(e.message.contains("pact cameras"), "{e}");
    let s = parse(
        &format!(
            "{base}\n[[cameras]]\nname = \"top\"\ndevice = \"webcam\"\nwidth = 640\nheight = 480\n"
        ),
        "s.toml",
    );
    let e = build_err(&s);
    assert_eq!(e.key, "cameras[0].device");
    assert!(e.message.contains("webcam"), "{e}");
}
