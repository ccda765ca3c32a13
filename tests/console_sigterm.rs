//! Issue E's must-show "SIGTERM of the console during a run: torque off (the emulator sees
//! it)". The real `pact` binary runs the operator console — on a pseudo-terminal of its own, as
//! in a terminal emulator — against an emulated SO-101 (follower and leader are two Feetech bus
//! emulators served by this test process; session and calibration files in a temp dir). The
//! test presses `2` `a` (Teleop screen, arm), waits until every follower servo has torque on
//! and is receiving goals, sends SIGTERM, and checks on the emulator that every servo got
//! Torque_Enable = 0 within a second of the signal, no goal after it, and no park ramp (an
//! e-stop, not a controlled stop); the console exits non-zero saying it e-stopped, with the
//! terminal restored.
//!
//! Why the console and not `pact record`: the issue names the console, and it is the process
//! an operator actually has running next to the arm. Its signal path (watcher thread →
//! E-STOP → Shutdown → terminal restored) is the one under test.

mod common;

use std::io::{Read, Write};
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use common::emulated::{calibrated_emulator, save_calibration, SO_CAL};
use common::pty::Console;
use pact::robot::emulator::EmulatorHandle;
use pact::robot::protocol::Protocol;

const COLS: u16 = 120;
const ROWS: u16 = 40;

fn session_text(follower: &EmulatorHandle, leader: &EmulatorHandle, dir: &Path) -> String {
    format!(
        "[session]\nname = \"sigterm\"\nbackend = \"so101\"\nfps = 30\nteleop_fps = 60\n\
         episode_time_s = 5.0\nreset_time_s = 0.0\nepisodes = 1\n\n\
         [robot]\nport = \"{}\"\nid = \"follower\"\ncalibration_dir = \"{d}\"\n\n\
         [leader]\nport = \"{}\"\nid = \"leader\"\ncalibration_dir = \"{d}\"\n\n\
         [safety]\nmax_relative_target = 10.0\narm_distance = 8.0\n\
         # A long park: a controlled stop would stream goals for 3 s before torque off.\n\
         park_time_s = 3.0\n\n\
         [policy]\nsearch = [\"{d}/models\"]\n",
        follower.port(),
        leader.port(),
        d = dir.display()
    )
}

#[test]
fn sigterm_of_the_console_during_an_armed_run_cuts_torque_on_every_servo() {
    let dir = tempfile::tempdir().unwrap();
    let follower = calibrated_emulator(Protocol::Feetech, None, SO_CAL);
    let leader = calibrated_emulator(Protocol::Feetech, None, SO_CAL);
    // The emulator stamps packets in seconds since it started, which was before `spawned`:
    // `spawned.elapsed()` is a lower bound of the emulator's clock.
    let spawned = Instant::now();
    save_calibration(dir.path(), "follower", SO_CAL);
    save_calibration(dir.path(), "leader", SO_CAL);
    let session = dir.path().join("so101-emulated.toml");
    std::fs::write(&session, session_text(&follower, &leader, dir.path())).unwrap();

    let mut cmd = Command::new(env!("CARGO_BIN_EXE_pact"));
    cmd.arg("--session").arg(&session).current_dir(dir.path());
    let mut console = Console::spawn(cmd, COLS, ROWS);
    let pid = console.child.as_ref().unwrap().id() as libc::pid_t;

    // The console is up and disarmed; then Teleop screen, arm.
    console.wait_for(
        "the console to draw DISARMED",
        Duration::from_secs(30),
        |c| c.shown().contains("DISARMED"),
    );
    // The operator brings the leader to the follower's pose (the follower has settled inside
    // its calibrated range), so pre-flight lets teleop arm.
    console.keys.write_all(b"2").unwrap();
    for _ in 0..20 {
        for id in 1..=6u8 {
            let pose = follower.servo(id).expect("servo").actual();
            leader.with_servo(id, |s| s.move_by_hand(pose));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    console.keys.write_all(b"a").unwrap();
    console.wait_for(
        "every follower servo to have torque on and receive goals",
        Duration::from_secs(20),
        |_| {
            let recs = follower.torque_records();
            recs.len() == 6
                && recs.values().all(|r| {
                    matches!(r.last_torque_write, Some((1, t)) if r.last_goal_write.is_some_and(|g| g > t))
                })
        },
    );
    // Let the run go on for a few ticks of goals.
    std::thread::sleep(Duration::from_millis(300));
    let goals_before: Vec<f64> = follower
        .torque_records()
        .values()
        .map(|r| r.last_goal_write.unwrap())
        .collect();

    let signalled_at = spawned.elapsed().as_secs_f64();
    // SAFETY: kill with a pid of our own child.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let started = Instant::now();
    let status = loop {
        if let Some(s) = console.child.as_mut().unwrap().try_wait().unwrap() {
            break s;
        }
        assert!(
            started.elapsed() < Duration::from_secs(15),
            "the console did not exit within 15 s of SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(10));
    };
    let mut stderr = String::new();
    console
        .child
        .take()
        .unwrap()
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    // SYNC_WRITE and broadcast writes have no reply: give the emulator time to apply the last.
    std::thread::sleep(Duration::from_millis(100));

    let recs = follower.torque_records();
    assert_eq!(recs.len(), 6, "{recs:?}");
    for ((id, rec), goal_before) in recs.iter().zip(goals_before) {
        let (value, t_off) = rec.last_torque_write.expect("a torque write");
        assert_eq!(value, 0, "servo {id}: torque left on after SIGTERM");
        assert_eq!(
            rec.goal_writes_after_torque_off, 0,
            "servo {id}: a goal reached it after the torque-off"
        );
        assert!(
            t_off - signalled_at < 1.0,
            "servo {id}: torque off {:.3} s after SIGTERM (a park ramp, not an e-stop?)",
            t_off - signalled_at
        );
        // Goals were streaming up to the signal; none was sent for long after it (at most the
        // tick in flight), so the arm was not parked through a ramp.
        let last_goal = rec.last_goal_write.unwrap();
        assert!(last_goal >= goal_before, "servo {id}");
        assert!(
            last_goal - signalled_at < 0.1,
            "servo {id}: goals went on {:.3} s after SIGTERM",
            last_goal - signalled_at
        );
    }
    assert!(!status.success(), "SIGTERM is not a clean quit: {status:?}");
    assert!(
        stderr.contains("SIGTERM") && stderr.contains("e-stopped"),
        "stderr: {stderr}"
    );
    // The terminal was restored: the alternate screen was left and the cursor shown again.
    let s = console.raw();
    let left = s.rfind("\x1b[?1049l").expect("left the alternate screen");
    assert!(left > s.rfind("\x1b[?1049h").unwrap());
}
