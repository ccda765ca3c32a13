//! "The state shown is the state of the arm", on emulated servo buses:
//! - a follower connects with torque off, so DISARMED is what the servos are; arming turns
//!   torque on (goal = present first), parking and the e-stop turn it off again — checked on
//!   the Torque_Enable register of every servo after each step;
//! - a follower whose bus starts answering nothing, garbage or bad checksums gets its
//!   torque-off write within 150 ms of the fault (timed at the emulator, which stamps both
//!   the fault and the packets on its own clock), and the loop latches an E-STOP naming it.

mod common;

use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::emulated::{calibration, emulator, save_calibration, KOCH_CAL, SO_CAL};
use pact::control::snapshot::{ArmedMode, Command, SafetyState, Snapshot};
use pact::control::{spawn, ControlLoop};
use pact::robot::bench::{Bench, WallClock};
use pact::robot::bus::BusConfig;
use pact::robot::emulator::EmulatorHandle;
use pact::robot::protocol::Protocol;
use pact::robot::serial_arm::SerialArm;
use pact::robot::{koch, so_arm, Follower, Joints, Leader, RobotError};
use pact::session::Session;

/// A leader the test holds still (or moves) by hand.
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

/// Torque_Enable of servos 1–6 as the emulated servos hold it.
fn torque_registers(emu: &EmulatorHandle) -> Vec<i32> {
    (1..=6)
        .map(|id| emu.servo(id).unwrap().get("Torque_Enable"))
        .collect()
}

/// Torque_Enable of servos 1–6 read over the bus with READ instructions.
fn torque_over_the_bus(arm: &mut SerialArm, addr: u16) -> Vec<u8> {
    let bus = arm.bus_mut().expect("connected");
    (1..=6)
        .map(|id| bus.read(id, addr, 1).expect("read Torque_Enable").data[0])
        .collect()
}

/// An SO-101 follower on `emu` with the calibration in its EEPROM and the default (LeRobot)
/// bus timing: 50 ms per attempt, 2 retries.
fn so101(emu: &EmulatorHandle) -> SerialArm {
    let spec = so_arm::follower(so_arm::SoVariant::So101, true);
    let mut arm = SerialArm::new(spec, &emu.port(), 1_000_000, calibration(SO_CAL)).unwrap();
    arm.set_bus_config(BusConfig::default());
    arm.open().unwrap();
    arm.write_calibration().unwrap();
    arm
}

/// A Koch follower on `emu` with the calibration in its EEPROM and the default bus timing.
fn koch_follower(emu: &EmulatorHandle) -> SerialArm {
    let spec = koch::follower(false);
    let mut arm = SerialArm::new(spec, &emu.port(), 1_000_000, calibration(KOCH_CAL)).unwrap();
    arm.set_bus_config(BusConfig::default());
    arm.open().unwrap();
    arm.write_calibration().unwrap();
    arm
}

fn session(emu: &EmulatorHandle, dir: &Path) -> Session {
    session_for("so101", emu, dir)
}

fn session_for(backend: &str, emu: &EmulatorHandle, dir: &Path) -> Session {
    let text = format!(
        "[session]\nname = \"emu\"\nbackend = \"{backend}\"\nfps = 30\nteleop_fps = 30\n\
         episode_time_s = 5.0\nreset_time_s = 0\nepisodes = 1\n\
         [robot]\nport = \"{}\"\nid = \"emu\"\ncalibration_dir = \"{}\"\n\
         [safety]\nmax_relative_target = 10.0\narm_distance = 8.0\npark_time_s = 0.3\n",
        emu.port(),
        dir.display()
    );
    Session::parse(&text, Path::new("emu.toml")).unwrap()
}

fn bench(arm: SerialArm, leader: &Arc<Mutex<Joints>>) -> Bench {
    Bench {
        follower: Box::new(arm),
        leader: Some(Box::new(HandLeader(leader.clone()))),
        cameras: Vec::new(),
        clock: Box::new(WallClock::new()),
        oracle: None,
        backend: "so101 (emulated)".into(),
    }
}

/// Tick the synchronous loop at its rate until `done`, at most 5 s.
fn tick_until(lp: &mut ControlLoop, done: impl Fn(&Snapshot) -> bool) {
    let deadline = Instant::now() + Duration::from_secs(5);
    while !done(&lp.snapshot()) {
        assert!(Instant::now() < deadline, "{:?}", lp.snapshot().safety);
        lp.tick();
        std::thread::sleep(Duration::from_secs_f64(lp.period()));
    }
}

#[test]
fn drivers_connect_with_torque_off_and_enable_it_holding_the_present_pose() {
    for protocol in [Protocol::Feetech, Protocol::Dynamixel] {
        let (emu, mut arm, torque_addr) = match protocol {
            Protocol::Feetech => {
                let emu = emulator(protocol, |_| {});
                let arm = so101(&emu);
                (emu, arm, 40)
            }
            Protocol::Dynamixel => {
                let emu = emulator(protocol, |c| c.model_number = Some(1060));
                let spec = koch::follower(false);
                let mut arm =
                    SerialArm::new(spec, &emu.port(), 1_000_000, calibration(KOCH_CAL)).unwrap();
                arm.open().unwrap();
                arm.write_calibration().unwrap();
                (emu, arm, 64)
            }
        };
        // Leave torque on in every servo, holding still, as a run killed with SIGKILL would.
        for id in 1..=6 {
            emu.with_servo(id, |s| {
                s.set("Goal_Position", s.get("Present_Position"));
                s.set("Torque_Enable", 1);
            });
        }
        Follower::connect(&mut arm).unwrap();
        assert_eq!(
            torque_over_the_bus(&mut arm, torque_addr),
            vec![0; 6],
            "{protocol:?}: connect leaves torque off"
        );
        assert!(!arm.torque_enabled(), "{protocol:?}");
        // Shafts somewhere inside their calibrated ranges (the firmware clamps goals to them,
        // so a shaft outside would move once driven). Feetech reads actual − offset,
        // Dynamixel actual + offset.
        let cal = if protocol == Protocol::Feetech {
            SO_CAL
        } else {
            KOCH_CAL
        };
        for (i, (off, lo, hi)) in cal.iter().enumerate() {
            let present = lo + (hi - lo) * (i as i64 + 1) / 8;
            let actual = match protocol {
                Protocol::Feetech => present + off,
                Protocol::Dynamixel => present - off,
            };
            emu.with_servo(i as u8 + 1, |s| s.move_by_hand(actual as f64));
        }
        arm.set_torque(true).unwrap();
        assert_eq!(torque_over_the_bus(&mut arm, torque_addr), vec![1; 6]);
        for id in 1..=6 {
            let s = emu.servo(id).unwrap();
            assert_eq!(
                s.get("Goal_Position"),
                s.get("Present_Position"),
                "{protocol:?} servo {id}: goal = present before torque on"
            );
        }
        arm.set_torque(false).unwrap();
        assert_eq!(torque_over_the_bus(&mut arm, torque_addr), vec![0; 6]);
        Follower::disconnect(&mut arm).unwrap();
    }
}

#[test]
fn torque_is_off_whenever_the_loop_is_disarmed_or_estopped() {
    let dir = tempfile::tempdir().unwrap();
    save_calibration(dir.path(), "emu", SO_CAL);
    let emu = emulator(Protocol::Feetech, |_| {});
    for id in 1..=6 {
        emu.with_servo(id, |s| {
            s.set("Goal_Position", s.get("Present_Position"));
            s.set("Torque_Enable", 1);
        });
    }
    let arm = so101(&emu);
    let leader = Arc::new(Mutex::new([0.0f32; 6]));
    let mut lp = ControlLoop::new(bench(arm, &leader), session(&emu, dir.path())).unwrap();
    assert_eq!(lp.snapshot().safety, SafetyState::Disarmed);
    assert_eq!(torque_registers(&emu), vec![0; 6], "connected: DISARMED");
    *leader.lock().unwrap() = lp.snapshot().joints.follower;

    lp.handle(Command::Arm(ArmedMode::Teleop));
    let snap = lp.snapshot();
    assert!(
        snap.safety.is_armed(),
        "{:?} {:?}",
        snap.preflight_failures,
        snap.events
    );
    assert_eq!(torque_registers(&emu), vec![1; 6], "armed");
    for _ in 0..5 {
        lp.tick();
    }
    lp.handle(Command::Park);
    tick_until(&mut lp, |s| s.safety == SafetyState::Disarmed);
    assert_eq!(torque_registers(&emu), vec![0; 6], "parked: DISARMED");

    *leader.lock().unwrap() = lp.snapshot().joints.follower;
    lp.handle(Command::Arm(ArmedMode::Teleop));
    let snap = lp.snapshot();
    assert!(
        snap.safety.is_armed(),
        "{:?} {:?}",
        snap.preflight_failures,
        snap.events
    );
    assert_eq!(torque_registers(&emu), vec![1; 6], "armed again");
    lp.handle(Command::estop_now());
    assert!(lp.snapshot().safety.is_estopped());
    assert_eq!(torque_registers(&emu), vec![0; 6], "E-STOP");
    lp.handle(Command::AcknowledgeEStop);
    lp.handle(Command::ResetEStop);
    assert_eq!(lp.snapshot().safety, SafetyState::Disarmed);
    for _ in 0..5 {
        lp.tick();
    }
    assert_eq!(torque_registers(&emu), vec![0; 6], "reset: DISARMED");
    lp.close();
}

/// Which way the bus goes bad.
#[derive(Debug, Clone, Copy)]
enum Fault {
    Silent,
    Garbage,
    BadChecksums,
}

/// Emulator time of the first Torque_Enable = 0 write (WRITE or SYNC_WRITE) at or after `t`.
fn first_torque_off_after(emu: &EmulatorHandle, protocol: Protocol, t: f64) -> Option<f64> {
    // WRITE: address then data; SYNC_WRITE: address, length (1), then [id, data] items.
    let (write, sync): (&[u8], &[u8]) = match protocol {
        Protocol::Feetech => (&[40, 0], &[40, 1]),
        Protocol::Dynamixel => (&[64, 0, 0], &[64, 0, 1, 0]),
    };
    emu.observed()
        .into_iter()
        .filter(|p| p.at >= t)
        .find(|p| match p.instruction {
            0x03 => p.params == write,
            0x83 => {
                p.params.starts_with(sync)
                    && p.params[sync.len()..]
                        .chunks(2)
                        .all(|c| c.get(1) == Some(&0))
            }
            _ => false,
        })
        .map(|p| p.at)
}

fn torque_off_latency_after(protocol: Protocol, fault: Fault) -> f64 {
    let dir = tempfile::tempdir().unwrap();
    let (emu, arm, backend) = match protocol {
        Protocol::Feetech => {
            save_calibration(dir.path(), "emu", SO_CAL);
            let emu = emulator(protocol, |c| c.seed = 7);
            let arm = so101(&emu);
            (emu, arm, "so101")
        }
        Protocol::Dynamixel => {
            save_calibration(dir.path(), "emu", KOCH_CAL);
            let emu = emulator(protocol, |c| {
                c.seed = 7;
                c.model_number = Some(1060);
            });
            let arm = koch_follower(&emu);
            (emu, arm, "koch")
        }
    };
    let leader = Arc::new(Mutex::new([0.0f32; 6]));
    let session = session_for(backend, &emu, dir.path());
    let handle = spawn(bench(arm, &leader), session).unwrap();
    let mut rx = handle.snapshots.clone();
    *leader.lock().unwrap() = rx.borrow().joints.follower;
    let wait_for = |rx: &mut tokio::sync::watch::Receiver<Arc<Snapshot>>,
                    what: &dyn Fn(&Snapshot) -> bool| {
        let deadline = Instant::now() + Duration::from_secs(5);
        while !what(&rx.borrow_and_update()) {
            assert!(Instant::now() < deadline, "{:?}", rx.borrow().safety);
            std::thread::sleep(Duration::from_millis(2));
        }
    };
    handle
        .commands
        .send(Command::Arm(ArmedMode::Teleop))
        .unwrap();
    wait_for(&mut rx, &|s| s.safety.is_armed());
    // Let goals stream for a while, then break the bus at an arbitrary point of a period.
    std::thread::sleep(Duration::from_millis(300));
    assert!(emu
        .torque_records()
        .values()
        .all(|r| r.last_goal_write.is_some()));
    let fault_at = emu.now();
    match fault {
        Fault::Silent => emu.set_faults(1.0, 0.0, 0),
        Fault::Garbage => emu.set_garbage_rate(1.0),
        Fault::BadChecksums => emu.set_faults(0.0, 1.0, 0),
    }
    wait_for(&mut rx, &|s| s.safety.is_estopped());
    let snap = rx.borrow().clone();
    let SafetyState::EStopped { reason, .. } = &snap.safety else {
        unreachable!()
    };
    assert!(reason.contains("bus fault"), "{fault:?}: {reason}");
    let off_at = first_torque_off_after(&emu, protocol, fault_at)
        .unwrap_or_else(|| panic!("{fault:?}: no torque-off write reached the bus"));
    // SYNC_WRITE needs no reply, so the servos obeyed it whatever they answer.
    std::thread::sleep(Duration::from_millis(100));
    assert_eq!(torque_registers(&emu), vec![0; 6], "{fault:?}");
    // Heal the bus so the disconnect's retried torque-off writes are answered at once.
    emu.set_faults(0.0, 0.0, 0);
    emu.set_garbage_rate(0.0);
    handle.commands.send(Command::Shutdown).unwrap();
    handle.join().unwrap();
    off_at - fault_at
}

#[test]
fn a_bus_that_goes_bad_gets_torque_off_within_150_ms() {
    for protocol in [Protocol::Feetech, Protocol::Dynamixel] {
        for fault in [Fault::Silent, Fault::Garbage, Fault::BadChecksums] {
            let latency = torque_off_latency_after(protocol, fault);
            eprintln!(
                "{protocol:?} {fault:?}: torque-off write {:.1} ms after the fault",
                latency * 1e3
            );
            assert!(
                latency < 0.150,
                "{protocol:?} {fault:?}: torque off {:.1} ms after the bus went bad",
                latency * 1e3
            );
        }
    }
}

/// The simulated follower with its torque state visible to the test.
struct Spy {
    inner: Box<dyn Follower>,
    torque: Arc<Mutex<bool>>,
}

impl Spy {
    fn note(&self) {
        *self.torque.lock().unwrap() = self.inner.torque_enabled();
    }
}

impl Follower for Spy {
    fn describe(&self) -> String {
        self.inner.describe()
    }
    fn connect(&mut self) -> Result<(), RobotError> {
        let r = self.inner.connect();
        self.note();
        r
    }
    fn read(&mut self) -> Result<pact::robot::Observation, RobotError> {
        self.inner.read()
    }
    fn send_action(&mut self, goal: &Joints) -> Result<Joints, RobotError> {
        self.inner.send_action(goal)
    }
    fn set_torque(&mut self, enabled: bool) -> Result<(), RobotError> {
        let r = self.inner.set_torque(enabled);
        self.note();
        r
    }
    fn torque_enabled(&self) -> bool {
        self.inner.torque_enabled()
    }
    fn limits(&self) -> [pact::robot::JointLimit; 6] {
        self.inner.limits()
    }
    fn disconnect(&mut self) -> Result<(), RobotError> {
        self.inner.disconnect()
    }
}

#[test]
fn the_simulated_bench_is_limp_while_disarmed_too() {
    let session = Session::load(Path::new("sessions/sim-feeding.toml")).unwrap();
    let mut b = pact::control::bench::sim::build_sim_bench(&session).unwrap();
    let torque = Arc::new(Mutex::new(true));
    b.follower = Box::new(Spy {
        inner: b.follower,
        torque: torque.clone(),
    });
    let mut lp = ControlLoop::new(b, session).unwrap();
    assert_eq!(lp.snapshot().safety, SafetyState::Disarmed);
    assert!(
        !*torque.lock().unwrap(),
        "DISARMED at start is limp (the sim world starts powered)"
    );
    lp.handle(Command::Arm(ArmedMode::Teleop));
    assert!(lp.snapshot().safety.is_armed());
    assert!(*torque.lock().unwrap());
    lp.handle(Command::estop_now());
    assert!(!*torque.lock().unwrap());
    lp.close();
}
