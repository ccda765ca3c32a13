//! The console's calibration procedure, key by key, against the Feetech bus emulator: the
//! bench is built from a session exactly as the console builds it (`control::bench::build_bench` on an
//! emulated SO-101 follower and leader), keys go through the default keymap and reducer, and
//! the resulting commands into the control loop that owns the arms. The operator's hands are
//! the emulator's `move_by_hand`. Checked: torque off and the registers reset on start, the
//! homing pose reads 2047, the recorded ranges and homing offsets land in the motors' EEPROM
//! and in the saved LeRobot JSON, the direction check flags a joint moved the wrong way,
//! arming is refused while calibrating, Space stays the e-stop, and cancel writes the previous
//! calibration back. On the simulated bench the keys do nothing.

mod common;

use std::path::Path;

use common::emulated::{calibrated_emulator, save_calibration, SO_CAL};
use pact::control::snapshot::{ArmedMode, CalibrationArm, Command};
use pact::control::ControlLoop;
use pact::robot::calibration::procedure::Step;
use pact::robot::calibration::Calibration;
use pact::robot::emulator::EmulatorHandle;
use pact::robot::protocol::Protocol;
use pact::robot::NUM_JOINTS;
use pact::session::Session;
use pact::ui::keymap::{Key, KeyCodeOrd};
use pact::ui::{App, Keymap};

const ENTER: Key = Key::plain(KeyCodeOrd::Enter);

/// Press `key`, send what it means to the loop, tick once, show the new snapshot.
fn press(app: &mut App, lp: &mut ControlLoop, key: Key) -> Vec<Command> {
    let cmds = app.handle_key(key);
    lp.handle_all(cmds.clone());
    lp.tick();
    app.set_snapshot(lp.snapshot());
    cmds
}

/// The operator moves the follower's shafts (raw encoder steps) and the loop ticks.
fn move_to(emu: &EmulatorHandle, app: &mut App, lp: &mut ControlLoop, shaft: [f64; NUM_JOINTS]) {
    for (j, a) in shaft.iter().enumerate() {
        emu.with_servo(j as u8 + 1, |s| s.move_by_hand(*a)).unwrap();
    }
    lp.tick();
    app.set_snapshot(lp.snapshot());
}

fn present(emu: &EmulatorHandle) -> [i32; NUM_JOINTS] {
    std::array::from_fn(|j| emu.servo(j as u8 + 1).unwrap().get("Present_Position"))
}

fn register(emu: &EmulatorHandle, name: &str) -> [i32; NUM_JOINTS] {
    std::array::from_fn(|j| emu.servo(j as u8 + 1).unwrap().get(name))
}

fn session(follower: &EmulatorHandle, leader: &EmulatorHandle, dir: &Path) -> Session {
    let text = format!(
        "[session]\nname = \"cal\"\nbackend = \"so101\"\nfps = 30\n\n\
         [robot]\nport = \"{}\"\nid = \"follower\"\ncalibration_dir = \"{d}\"\n\n\
         [leader]\nport = \"{}\"\nid = \"leader\"\ncalibration_dir = \"{d}\"\n",
        follower.port(),
        leader.port(),
        d = dir.display()
    );
    Session::parse(&text, &dir.join("cal.toml")).unwrap()
}

#[test]
fn calibrating_the_follower_from_the_console_writes_the_recorded_ranges() {
    let dir = tempfile::tempdir().unwrap();
    let follower = calibrated_emulator(Protocol::Feetech, None, SO_CAL);
    let leader = calibrated_emulator(Protocol::Feetech, None, SO_CAL);
    save_calibration(dir.path(), "follower", SO_CAL);
    save_calibration(dir.path(), "leader", SO_CAL);
    let s = session(&follower, &leader, dir.path());
    let bench = pact::control::bench::build_bench(&s).expect("the emulated bench builds");
    let mut lp = ControlLoop::new(bench, s).unwrap();
    let mut app = App::new(lp.snapshot(), Keymap::defaults());
    assert_eq!(
        app.snapshot.calibration.arms,
        vec![CalibrationArm::Follower, CalibrationArm::Leader]
    );

    // Calibrate screen, f: the procedure starts at homing with torque off and registers reset.
    press(&mut app, &mut lp, Key::ch('8'));
    let cmds = press(&mut app, &mut lp, Key::ch('f'));
    assert_eq!(
        cmds,
        vec![Command::StartCalibration(CalibrationArm::Follower)]
    );
    let (arm, p) = app.snapshot.calibration.procedure.clone().expect("started");
    assert_eq!((arm, p.step), (CalibrationArm::Follower, Step::Homing));
    assert_eq!(p.path, dir.path().join("follower.json"));
    assert_eq!(register(&follower, "Torque_Enable"), [0; 6]);
    assert_eq!(register(&follower, "Homing_Offset"), [0; 6]);
    assert_eq!(register(&follower, "Max_Position_Limit"), [4095; 6]);

    // While calibrating, arming is refused and Space is still the e-stop.
    press(&mut app, &mut lp, Key::ch('2'));
    assert!(press(&mut app, &mut lp, Key::ch('a')).contains(&Command::Arm(ArmedMode::Teleop)));
    assert!(!app.snapshot.safety.is_armed());
    assert!(app
        .snapshot
        .events
        .iter()
        .any(|e| e.message.contains("calibration is in progress")));
    assert_eq!(
        app.handle_key(Key::SPACE),
        vec![Command::EStop { at: None }]
    );
    press(&mut app, &mut lp, Key::ch('8'));

    // 1. Homing: the middle pose (live ticks shown), Enter → that pose reads 2047.
    let mid = [2100.0, 1900.0, 2000.0, 2200.0, 2048.0, 2500.0];
    move_to(&follower, &mut app, &mut lp, mid);
    let (_, p) = app.snapshot.calibration.procedure.clone().unwrap();
    assert_eq!(p.raw, present(&follower), "live raw ticks");
    press(&mut app, &mut lp, ENTER);
    let (_, p) = app.snapshot.calibration.procedure.clone().unwrap();
    assert_eq!(p.step, Step::Ranges);
    assert_eq!(present(&follower), [2047; 6]);
    let offsets: [i64; 6] = std::array::from_fn(|j| mid[j] as i64 - 2047);
    assert_eq!(p.offsets, Some(offsets));

    // Enter before moving: refused, naming the joint, and the step stays.
    press(&mut app, &mut lp, ENTER);
    let (_, p) = app.snapshot.calibration.procedure.clone().unwrap();
    assert_eq!(p.step, Step::Ranges);
    assert!(p.problem.as_deref().unwrap_or("").contains("shoulder_pan"));

    // 2. Ranges: each joint end to end over several ticks; the recorder follows.
    let (mut lo, mut hi) = ([i32::MAX; 6], [i32::MIN; 6]);
    for delta in [-300.0, -650.0, 400.0, 820.0, 0.0] {
        let pose: [f64; 6] = std::array::from_fn(|j| mid[j] + delta * (1.0 + j as f64 * 0.1));
        move_to(&follower, &mut app, &mut lp, pose);
        for (j, r) in present(&follower).iter().enumerate() {
            lo[j] = lo[j].min(*r);
            hi[j] = hi[j].max(*r);
        }
    }
    let (_, p) = app.snapshot.calibration.procedure.clone().unwrap();
    let shown = p.ranges.unwrap();
    assert_eq!(shown[1], (lo[1] as i64, hi[1] as i64), "ranges shown live");
    press(&mut app, &mut lp, ENTER);
    let (_, p) = app.snapshot.calibration.procedure.clone().unwrap();
    assert_eq!(p.step, Step::Direction { joint: 0 });

    // 3. Direction: each joint up a little (elbow_flex moved down: flagged, not fatal).
    let mut pose = mid;
    for j in 0..NUM_JOINTS {
        pose[j] += if j == 2 { -60.0 } else { 60.0 };
        move_to(&follower, &mut app, &mut lp, pose);
        press(&mut app, &mut lp, ENTER);
    }
    let (_, p) = app.snapshot.calibration.procedure.clone().unwrap();
    assert_eq!(p.step, Step::Done, "{:?}", p.problem);
    let ok: Vec<bool> = p.directions.iter().map(|d| d.unwrap().ok).collect();
    assert_eq!(ok, vec![true, true, false, true, true, true]);

    // Saved as LeRobot JSON with the recorded ranges, and written into the motors.
    let saved = Calibration::load(&dir.path().join("follower.json")).unwrap();
    for (j, (name, m)) in saved.motors.iter().enumerate() {
        assert_eq!(m.homing_offset, offsets[j], "{name}");
        let want = if j == 4 {
            (0, 4095) // wrist_roll is full-turn
        } else {
            (lo[j] as i64, hi[j] as i64)
        };
        assert_eq!((m.range_min, m.range_max), want, "{name}");
    }
    assert_eq!(
        register(&follower, "Min_Position_Limit").map(i64::from),
        std::array::from_fn(|j| saved.motors[j].1.range_min)
    );
    assert_eq!(register(&follower, "Homing_Offset").map(i64::from), offsets);
    // The loop clamps with the new limits now.
    let limits = lp.snapshot().joints.limits;
    assert!(limits[1].max - limits[1].min > 10.0);

    // A second run on the leader, cancelled half-way: its old calibration is written back.
    let before = register(&leader, "Homing_Offset");
    press(&mut app, &mut lp, Key::ch('l'));
    let (arm, p) = app.snapshot.calibration.procedure.clone().unwrap();
    assert_eq!((arm, p.step), (CalibrationArm::Leader, Step::Homing));
    assert_eq!(register(&leader, "Homing_Offset"), [0; 6]);
    assert_eq!(
        press(&mut app, &mut lp, Key::ch('x')),
        vec![Command::CancelCalibration]
    );
    assert!(app.snapshot.calibration.procedure.is_none());
    assert_eq!(register(&leader, "Homing_Offset"), before);
    lp.close();
}

#[test]
fn on_the_simulated_bench_there_is_nothing_to_calibrate() {
    let mut s = pact::control::bench::expert::builtin_session(pact::robot::sim::TaskKind::Feeding);
    s.sim.as_mut().unwrap().realtime = false;
    let bench = pact::control::bench::sim::build_sim_bench(&s).unwrap();
    let mut lp = ControlLoop::new(bench, s).unwrap();
    let mut app = App::new(lp.snapshot(), Keymap::defaults());
    assert!(app.snapshot.calibration.arms.is_empty());
    press(&mut app, &mut lp, Key::ch('8'));
    assert!(press(&mut app, &mut lp, Key::ch('f')).is_empty());
    assert!(press(&mut app, &mut lp, ENTER).is_empty());
    // Even a command sent directly is refused with a reason.
    lp.handle(Command::StartCalibration(CalibrationArm::Follower));
    assert!(lp.snapshot().calibration.procedure.is_none());
    assert!(lp
        .events()
        .iter()
        .any(|e| e.message.contains("needs no calibration")));
}
