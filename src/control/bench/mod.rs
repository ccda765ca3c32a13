//! Turns a session profile into the [`Bench`] it drives (the control layer does this, so the
//! robot layer never reads a session): the simulated bench for
//! `backend = "sim"`, otherwise the serial-bus follower from `[robot]`, the leader from
//! `[leader]` (when present), V4L2 cameras from `[[cameras]]` and the wall clock. Every failure
//! names the session file, the key at fault and what to do about it.

pub mod expert;
pub mod replay;
pub mod sim;

use sim::SimError;

use std::path::Path;
use std::time::Instant;

use crate::camera::v4l::{V4lCamera, V4lConfig};
use crate::camera::Camera;
use crate::robot::bench::{Bench, WallClock};
use crate::robot::config::{ArmConfig, BackendKind};
use crate::robot::serial_arm::{ArmSpec, SerialArm};
use crate::robot::{koch, so_arm, Follower, Leader};
use crate::session::Session;

/// A session cannot be turned into a bench.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{path}: key `{key}`: {message}")]
pub struct BenchError {
    /// The session file.
    pub path: String,
    /// The key at fault (`robot.port`, `cameras[1].device`, …).
    pub key: String,
    /// What is wrong and how to fix it.
    pub message: String,
}

impl BenchError {
    fn new(session: &Session, key: impl Into<String>, message: impl Into<String>) -> BenchError {
        BenchError {
            path: session.source.display().to_string(),
            key: key.into(),
            message: message.into(),
        }
    }
}

impl From<SimError> for BenchError {
    fn from(e: SimError) -> BenchError {
        BenchError {
            path: e.path,
            key: e.key,
            message: e.message,
        }
    }
}

/// Build the bench a session describes. Nothing is connected yet: the control loop calls
/// `connect` on the follower and leader, so a bench can be built and inspected without moving
/// anything. Real backends check here that the ports exist, the calibration files are found
/// and match the arm's motors, and the cameras open.
pub fn build_bench(session: &Session) -> Result<Bench, BenchError> {
    let backend = session.session.backend;
    let (follower_spec, leader_spec) = match backend {
        BackendKind::Sim => return Ok(sim::build_sim_bench(session)?),
        // LeRobot ≥ 0.4.4 drives SO arms in degrees; leader and follower must share units.
        BackendKind::So100 => (
            so_arm::follower(so_arm::SoVariant::So100, true),
            so_arm::leader(so_arm::SoVariant::So100, true),
        ),
        BackendKind::So101 => (
            so_arm::follower(so_arm::SoVariant::So101, true),
            so_arm::leader(so_arm::SoVariant::So101, true),
        ),
        // Koch joints are RANGE_M100_100 on both arms (LeRobot's default).
        BackendKind::Koch => (koch::follower(false), koch::leader()),
    };
    let Some(robot) = &session.robot else {
        return Err(BenchError::new(
            session,
            "robot",
            format!(
                "backend = \"{}\" needs a [robot] section with `port` and `id`",
                backend.label()
            ),
        ));
    };
    let follower: Box<dyn Follower> = Box::new(serial_arm(session, "robot", robot, follower_spec)?);
    let leader = match &session.leader {
        Some(l) => {
            Some(Box::new(serial_arm(session, "leader", l, leader_spec)?) as Box<dyn Leader>)
        }
        None => None,
    };
    let clock = WallClock::new();
    let epoch = Instant::now();
    let cameras = cameras(session, epoch)?;
    Ok(Bench {
        follower,
        leader,
        cameras,
        clock: Box::new(clock),
        oracle: None,
        backend: backend.label().to_string(),
    })
}

/// One serial arm from a `[robot]` / `[leader]` section (`section` is its key prefix).
fn serial_arm(
    session: &Session,
    section: &str,
    arm: &ArmConfig,
    spec: ArmSpec,
) -> Result<SerialArm, BenchError> {
    check_port(session, &format!("{section}.port"), &arm.port)?;
    if arm.baud == 0 {
        return Err(BenchError::new(
            session,
            format!("{section}.baud"),
            "must be a positive baud rate (the arms use 1000000)",
        ));
    }
    SerialArm::from_calibration_id(
        spec,
        &arm.port,
        arm.baud,
        &arm.id,
        arm.calibration_dir.as_deref(),
    )
    .map_err(|e| {
        let fix = match &arm.calibration_dir {
            Some(d) => format!("check `{section}.calibration_dir` ({})", d.display()),
            None => format!("run `pact calibrate` or set `{section}.calibration_dir`"),
        };
        BenchError::new(
            session,
            format!("{section}.id"),
            format!("calibration `{}`: {e} ({fix})", arm.id),
        )
    })
}

/// A device path that does not exist is the commonest bench mistake: say so before the
/// serial layer gives a vaguer error. Names that are not paths (e.g. `COM3`) pass through.
fn check_port(session: &Session, key: &str, port: &str) -> Result<(), BenchError> {
    if port.trim().is_empty() {
        return Err(BenchError::new(
            session,
            key,
            "is empty; set the arm's serial port — run `pact ports`",
        ));
    }
    if port.starts_with('/') && !Path::new(port).exists() {
        return Err(BenchError::new(
            session,
            key,
            format!("{port} does not exist — run `pact ports`"),
        ));
    }
    Ok(())
}

/// Open every `[[cameras]]` entry as a V4L2 device (capture starts on its own thread).
fn cameras(session: &Session, epoch: Instant) -> Result<Vec<Box<dyn Camera>>, BenchError> {
    let mut out: Vec<Box<dyn Camera>> = Vec::with_capacity(session.cameras.len());
    for (i, c) in session.cameras.iter().enumerate() {
        let key = format!("cameras[{i}].device");
        let Some(device) = c.device.as_deref().filter(|d| !d.trim().is_empty()) else {
            return Err(BenchError::new(
                session,
                key,
                format!(
                    "camera `{}` needs `device = \"0\"` (a V4L2 index) or a /dev/videoN path — run `pact cameras`",
                    c.name
                ),
            ));
        };
        let config = V4lConfig {
            name: c.name.clone(),
            device: device.to_string(),
            width: c.width,
            height: c.height,
            fps: c.fps,
        };
        let cam = V4lCamera::open(config, epoch)
            .map_err(|e| BenchError::new(session, &key, format!("{e} — run `pact cameras`")))?;
        out.push(Box::new(cam));
    }
    Ok(out)
}
