//! `pact calibrate`: LeRobot's calibration procedure in a plain terminal — live raw ticks per
//! joint, half-turn homing, range recording, a direction check — then the calibration is
//! written into the motors and saved where LeRobot looks for it.

use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Duration;

use anyhow::Context;
use pact::robot::calibrate::{
    build, direction_ok, full_turn_joints, half_turn_offsets, reset_calibration, RangeRecorder,
};
use pact::robot::calibration::{self, Calibration};
use pact::robot::serial_arm::{ArmSpec, SerialArm};
use pact::robot::{koch, so_arm, JOINT_NAMES};

/// Arms `pact calibrate` knows.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum RobotKind {
    So100Follower,
    So101Follower,
    So100Leader,
    So101Leader,
    KochFollower,
    KochLeader,
}

/// Arguments of `pact calibrate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Which arm.
    #[arg(long, value_enum)]
    pub robot: RobotKind,
    /// Serial port of the arm (see `pact ports`).
    #[arg(long)]
    pub port: String,
    /// Calibration id: the file is `<id>.json`.
    #[arg(long)]
    pub id: String,
    /// Calibration directory (default: LeRobot's, `HF_LEROBOT_CALIBRATION` or
    /// `~/.cache/huggingface/lerobot/calibration`).
    #[arg(long)]
    pub calibration_dir: Option<PathBuf>,
    #[arg(long, default_value_t = 1_000_000)]
    pub baud: u32,
    /// Skip the "move the joint up" direction check.
    #[arg(long)]
    pub skip_direction_check: bool,
}

fn spec(kind: RobotKind) -> ArmSpec {
    match kind {
        RobotKind::So100Follower => so_arm::follower(so_arm::SoVariant::So100, true),
        RobotKind::So101Follower => so_arm::follower(so_arm::SoVariant::So101, true),
        RobotKind::So100Leader => so_arm::leader(so_arm::SoVariant::So100, true),
        RobotKind::So101Leader => so_arm::leader(so_arm::SoVariant::So101, true),
        RobotKind::KochFollower => koch::follower(false),
        RobotKind::KochLeader => koch::leader(),
    }
}

/// Lines typed on stdin, read on a thread so the live display keeps updating.
fn stdin_lines() -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::stdin().lock().lines() {
            let Ok(l) = line else { break };
            if tx.send(l).is_err() {
                break;
            }
        }
    });
    rx
}

/// Show live raw ticks until ENTER; `on_tick` sees every reading.
fn live(
    arm: &mut SerialArm,
    keys: &mpsc::Receiver<String>,
    mut on_tick: impl FnMut(&[i32; 6]) -> String,
) -> anyhow::Result<[i32; 6]> {
    let mut last = arm.read_raw_positions()?;
    loop {
        if keys.try_recv().is_ok() {
            println!();
            return Ok(last);
        }
        match arm.read_raw_positions() {
            Ok(raw) => {
                last = raw;
                print!("\r{}", on_tick(&raw));
                let _ = std::io::stdout().flush();
            }
            Err(e) => print!("\rread failed: {e}          "),
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn ticks(raw: &[i32; 6]) -> String {
    JOINT_NAMES
        .iter()
        .zip(raw)
        .map(|(n, r)| format!("{n} {r:4}"))
        .collect::<Vec<_>>()
        .join("  ")
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let spec = spec(args.robot);
    let kind = spec.kind;
    let ids = spec.ids;
    let protocol = spec.protocol;
    let root = args
        .calibration_dir
        .clone()
        .unwrap_or_else(calibration::calibration_root);
    let path = calibration::find(Some(&root), spec.device, spec.calibration_classes, &args.id)
        .unwrap_or_else(|_| {
            calibration::candidate_paths(&root, spec.device, spec.calibration_classes, &args.id)[0]
                .clone()
        });
    let placeholder = build(kind, ids, &[0; 6], &[(0, 4095); 6]);
    let mut arm = SerialArm::new(spec, &args.port, args.baud, placeholder)?;
    arm.open()
        .with_context(|| format!("connecting to the {kind} on {}", args.port))?;
    let keys = stdin_lines();
    println!("Calibrating {kind} on {} → {}", args.port, path.display());
    reset_calibration(&mut arm).context("resetting the motors' calibration registers")?;
    println!("1/3 Move every joint to the MIDDLE of its range, then press ENTER.");
    let mid = live(&mut arm, &keys, ticks)?;
    let offsets = half_turn_offsets(protocol, &mid)?;
    let mut homed = build(kind, ids, &offsets, &[(0, 4095); 6]);
    arm.set_calibration(homed.clone())?;
    arm.write_calibration()?;
    println!("2/3 Move each joint through its FULL range of motion, then press ENTER.");
    let start = arm.read_raw_positions()?;
    let mut rec = RangeRecorder::new(&start);
    live(&mut arm, &keys, |r| {
        rec.update(r);
        JOINT_NAMES
            .iter()
            .enumerate()
            .map(|(j, n)| format!("{n} {}..{}", rec.min[j], rec.max[j]))
            .collect::<Vec<_>>()
            .join("  ")
    })?;
    let ranges = rec.ranges(full_turn_joints(kind))?;
    homed = build(kind, ids, &offsets, &ranges);
    if !args.skip_direction_check {
        println!("3/3 Direction check: for each joint, move it UP / positive a little and press ENTER; the number must grow.");
        for (j, name) in JOINT_NAMES.iter().enumerate() {
            let before = arm.read_raw_positions()?[j];
            println!("  {name}: now {before}; move it up, press ENTER");
            let after = live(&mut arm, &keys, |r| format!("  {name} {:4}", r[j]))?[j];
            if direction_ok(before, after) {
                println!("  {name}: ok ({before} → {after})");
            } else {
                println!("  {name}: WARNING the number did not grow ({before} → {after}); check the servo's mounting or Phase bit 0");
            }
        }
    }
    let cal: Calibration = homed;
    arm.set_calibration(cal.clone())?;
    arm.write_calibration()
        .context("writing the calibration into the motors")?;
    cal.save(&path)?;
    pact::robot::Follower::disconnect(&mut arm)?;
    println!("saved {}", path.display());
    Ok(())
}
