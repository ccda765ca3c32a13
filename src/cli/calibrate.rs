//! `pact calibrate`: LeRobot's calibration procedure in a plain terminal — live raw ticks per
//! joint, half-turn homing, range recording, a direction check — then the calibration is
//! written into the motors and saved where LeRobot looks for it. The procedure itself is
//! `robot::calibration::procedure::Procedure`, the same one the console's Calibrate screen runs; this file
//! only reads ENTER presses and prints.

use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Duration;

use anyhow::Context;
use pact::robot::calibration::procedure::{
    build, calibration_path, Procedure, ProcedureView, Step,
};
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

/// The live line of the current step.
fn live_line(v: &ProcedureView) -> String {
    let joints = JOINT_NAMES.iter().enumerate();
    match v.step {
        Step::Ranges => joints
            .map(|(j, n)| {
                let (lo, hi) = v.ranges.map_or((0, 0), |r| r[j]);
                format!("{n} {lo}..{hi}")
            })
            .collect::<Vec<_>>()
            .join("  "),
        Step::Direction { joint } => format!("  {} {:4}", JOINT_NAMES[joint], v.raw[joint]),
        _ => joints
            .map(|(j, n)| format!("{n} {:4}", v.raw[j]))
            .collect::<Vec<_>>()
            .join("  "),
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let spec = spec(args.robot);
    let kind = spec.kind;
    let path = calibration_path(args.calibration_dir.as_deref(), &spec, &args.id);
    let placeholder = build(kind, spec.ids, &[0; 6], &[(0, 4095); 6]);
    let mut arm = SerialArm::new(spec, &args.port, args.baud, placeholder)?;
    arm.open()
        .with_context(|| format!("connecting to the {kind} on {}", args.port))?;
    let keys = stdin_lines();
    println!("Calibrating {kind} on {} → {}", args.port, path.display());
    let mut proc = Procedure::begin(&mut arm, path.clone(), !args.skip_direction_check)
        .context("resetting the motors' calibration registers")?;
    let mut shown = None;
    while proc.step() != Step::Done {
        let step = proc.step();
        if shown != Some(step) {
            println!("{}/3 {}", step.number(), step.instruction());
            shown = Some(step);
        }
        let key = keys.try_recv();
        if key == Err(mpsc::TryRecvError::Disconnected) {
            println!();
            proc.cancel(&mut arm)
                .context("stdin closed: writing the previous calibration back")?;
            anyhow::bail!(
                "stdin closed before the calibration was finished; nothing saved, the previous calibration was written back"
            );
        }
        if key.is_ok() {
            println!();
            let before = proc.view();
            match proc.confirm(&mut arm) {
                Ok(_) => {
                    if let Step::Direction { joint } = before.step {
                        if let Some(d) = proc.view().directions[joint] {
                            let name = JOINT_NAMES[joint];
                            if d.ok {
                                println!("  {name}: ok ({} → {})", d.before, d.after);
                            } else {
                                println!("  {name}: WARNING the number did not grow ({} → {}); check the servo's mounting or Phase bit 0", d.before, d.after);
                            }
                        }
                    }
                }
                // Not fatal: the step stays (e.g. a joint did not move); the operator retries.
                Err(e) => println!("  {e}; try again"),
            }
            continue;
        }
        match proc.poll(&mut arm) {
            Ok(_) => print!("\r{}", live_line(&proc.view())),
            Err(e) => print!("\rread failed: {e}          "),
        }
        let _ = std::io::stdout().flush();
        std::thread::sleep(Duration::from_millis(20));
    }
    pact::robot::Follower::disconnect(&mut arm)?;
    println!("saved {}", path.display());
    Ok(())
}
