//! Robot backends: the follower / leader traits every mode talks to, their value types and
//! typed errors, and the implementations (the simulated bench, Feetech and Dynamixel buses).
//!
//! Units at this seam are LeRobot's: joint positions in degrees (`DEGREES` normalisation) for
//! the five arm joints and 0–100 for the gripper (`RANGE_0_100`).

pub mod bench;
pub mod bus;
pub mod calibration;
pub mod config;
pub use servo_wire::{dynamixel, feetech, frame, protocol};
pub mod emulator;
pub mod koch;
pub mod scan;
pub mod serial_arm;
pub mod sim;
pub mod so_arm;

use std::fmt;
use std::time::Duration;

/// LeRobot's joint names for the 6-servo SO-100/SO-101 and Koch arms, in bus order.
pub const JOINT_NAMES: [&str; 6] = [
    "shoulder_pan",
    "shoulder_lift",
    "elbow_flex",
    "wrist_flex",
    "wrist_roll",
    "gripper",
];

/// Number of joints of the arms this console drives.
pub const NUM_JOINTS: usize = 6;

/// A joint vector in LeRobot units (degrees, gripper 0–100).
pub type Joints = [f32; NUM_JOINTS];

/// Allowed range of one joint, in the joint's units.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointLimit {
    pub min: f32,
    pub max: f32,
}

impl JointLimit {
    pub fn clamp(&self, v: f32) -> f32 {
        v.clamp(self.min, self.max)
    }
    /// Position of `v` inside the range, 0 at `min`, 1 at `max` (not clamped).
    pub fn fraction(&self, v: f32) -> f32 {
        if self.max > self.min {
            (v - self.min) / (self.max - self.min)
        } else {
            0.5
        }
    }
}

/// Health of one servo as its status registers report it.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MotorHealth {
    /// Present temperature, °C.
    pub temperature_c: f32,
    /// Present load as a signed percentage of the maximum torque.
    pub load_pct: f32,
    /// Supply voltage, volts.
    pub voltage_v: f32,
    /// The servo's error / status bits (see [`ServoErrorBits`]).
    pub error_bits: u8,
}

/// Status error bits in a unified form (Feetech and Dynamixel map onto these).
pub struct ServoErrorBits;
impl ServoErrorBits {
    pub const VOLTAGE: u8 = 0x01;
    pub const ANGLE: u8 = 0x02;
    pub const OVERHEAT: u8 = 0x04;
    pub const RANGE: u8 = 0x08;
    pub const CHECKSUM: u8 = 0x10;
    pub const OVERLOAD: u8 = 0x20;
    pub const INSTRUCTION: u8 = 0x40;

    /// Human-readable names of the bits set in `bits`.
    pub fn describe(bits: u8) -> Vec<&'static str> {
        let names = [
            (Self::VOLTAGE, "voltage"),
            (Self::ANGLE, "angle"),
            (Self::OVERHEAT, "overheat"),
            (Self::RANGE, "range"),
            (Self::CHECKSUM, "checksum"),
            (Self::OVERLOAD, "overload"),
            (Self::INSTRUCTION, "instruction"),
        ];
        names
            .iter()
            .filter(|(b, _)| bits & b != 0)
            .map(|(_, n)| *n)
            .collect()
    }
}

/// One reading of the follower arm.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Observation {
    /// Present position per joint (degrees; gripper 0–100).
    pub position: Joints,
    /// Present velocity per joint (units per second).
    pub velocity: Joints,
    /// Per-servo health.
    pub health: [MotorHealth; NUM_JOINTS],
    /// When the reading was taken, seconds on the bench clock.
    pub timestamp: f64,
    /// `observation.environment_state`: the simulated scene's object positions (a fixed
    /// layout per task, see `robot::sim::tasks`) with `[sim] environment_state = true`;
    /// None on hardware and by default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub env_state: Option<Vec<f32>>,
}

/// Typed errors of every robot backend.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RobotError {
    #[error("timeout waiting for servo {id} after {waited:?}")]
    Timeout { id: u8, waited: Duration },
    #[error("checksum mismatch in the reply of servo {id}")]
    Checksum { id: u8 },
    #[error("servo {id} reports error bits 0x{bits:02x} ({})", ServoErrorBits::describe(*bits).join(", "))]
    ServoStatus { id: u8, bits: u8 },
    #[error("robot is disconnected: {0}")]
    Disconnected(String),
    #[error("garbled packet from the bus: {0}")]
    Protocol(String),
    #[error("configuration problem: {0}")]
    Config(String),
    #[error("I/O error: {0}")]
    Io(String),
}

impl RobotError {
    /// The servo id the error is about, if any.
    pub fn servo_id(&self) -> Option<u8> {
        match self {
            RobotError::Timeout { id, .. }
            | RobotError::Checksum { id }
            | RobotError::ServoStatus { id, .. } => Some(*id),
            _ => None,
        }
    }
}

/// The follower arm: the one that moves under commands.
pub trait Follower: Send {
    /// Short description ("sim so101", "so101 /dev/ttyACM0").
    fn describe(&self) -> String;
    /// Open the connection and configure the servos. Idempotent.
    fn connect(&mut self) -> Result<(), RobotError>;
    /// Read positions, velocities and health of all joints.
    fn read(&mut self) -> Result<Observation, RobotError>;
    /// Command goal positions; returns the goal actually sent after the backend's own clamping
    /// (joint limits). Safety clamps (max relative target) are applied above this seam.
    fn send_action(&mut self, goal: &Joints) -> Result<Joints, RobotError>;
    /// Enable or disable torque on every servo.
    fn set_torque(&mut self, enabled: bool) -> Result<(), RobotError>;
    /// Whether torque is believed to be enabled.
    fn torque_enabled(&self) -> bool;
    /// Joint limits in LeRobot units.
    fn limits(&self) -> [JointLimit; NUM_JOINTS];
    /// Torque off, then release the port. Retries internally.
    fn disconnect(&mut self) -> Result<(), RobotError>;
    /// Cumulative per-motor error counters (bus errors attributed to each servo).
    fn error_counters(&self) -> [u64; NUM_JOINTS] {
        [0; NUM_JOINTS]
    }
    /// The arm's servo bus for the calibration procedure; None where there is nothing to
    /// calibrate (the simulator).
    fn calibration_bus(&mut self) -> Option<&mut dyn calibration::procedure::CalibrationBus> {
        None
    }
}

/// The leader (teleoperator) arm: read, never driven.
pub trait Leader: Send {
    fn describe(&self) -> String;
    fn connect(&mut self) -> Result<(), RobotError>;
    /// Present leader position in LeRobot units.
    fn read(&mut self) -> Result<Joints, RobotError>;
    fn disconnect(&mut self) -> Result<(), RobotError>;
    /// As [`Follower::calibration_bus`].
    fn calibration_bus(&mut self) -> Option<&mut dyn calibration::procedure::CalibrationBus> {
        None
    }
}

impl fmt::Display for Observation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (name, p) in JOINT_NAMES.iter().zip(self.position.iter()) {
            write!(f, "{name}={p:.1} ")?;
        }
        Ok(())
    }
}

/// Clamp a joint vector to limits.
pub fn clamp_to_limits(goal: &Joints, limits: &[JointLimit; NUM_JOINTS]) -> Joints {
    let mut out = *goal;
    for (v, l) in out.iter_mut().zip(limits.iter()) {
        *v = l.clamp(*v);
    }
    out
}
