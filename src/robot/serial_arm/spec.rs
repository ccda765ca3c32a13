//! What makes one arm model differ from another on the same bus code: its servo ids and
//! models, registers, the status block read every tick, and its configure step.

use crate::robot::calibration::{DeviceKind, NormMode};
use crate::robot::feetech::table::Register;
use crate::robot::protocol::Protocol;
use crate::robot::NUM_JOINTS;

/// Whether the arm is driven (follower) or read by hand (leader).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Follower,
    Leader,
}

/// One register write of a configure step: `(joint index or None for all, register, value)`.
pub type ConfigWrite = (Option<usize>, &'static Register, i32);

/// Everything that differs between the SO-100/101 and Koch arms.
#[derive(Debug, Clone)]
pub struct ArmSpec {
    /// LeRobot type ("so101_follower", "koch_leader").
    pub kind: &'static str,
    /// Calibration folder names, newest LeRobot layout first.
    pub calibration_classes: &'static [&'static str],
    pub device: DeviceKind,
    pub role: Role,
    pub protocol: Protocol,
    pub ids: [u8; NUM_JOINTS],
    /// Accepted model numbers per joint.
    pub models: [&'static [u16]; NUM_JOINTS],
    pub norm: [NormMode; NUM_JOINTS],
    /// Feetech applies drive_mode in normalisation; Dynamixel inverts in the servo.
    pub apply_drive_mode: bool,
    pub regs: ArmRegisters,
    /// Writes done with torque off during connect, in order.
    pub configure: Vec<ConfigWrite>,
    /// Clear Phase bit 4 (multi-turn feedback) as LeRobot ≥ 0.6 does on the STS3215.
    pub clear_phase_bit4: bool,
    /// Leader joints whose torque is enabled at connect (the Koch gripper trigger). Ignored for
    /// followers: they connect with torque off and enable it when armed.
    pub torque_joints: Vec<usize>,
}

/// Registers the driver needs, from the servo's control table.
#[derive(Debug, Clone, Copy)]
pub struct ArmRegisters {
    pub model: &'static Register,
    pub firmware: &'static [&'static Register],
    pub torque_enable: &'static Register,
    /// Feetech's Lock register (EPROM write protection); none on Dynamixel.
    pub lock: Option<&'static Register>,
    pub homing_offset: &'static Register,
    pub min_limit: &'static Register,
    pub max_limit: &'static Register,
    pub goal_position: &'static Register,
    /// One block read per tick starting at this address covering position, velocity, load,
    /// voltage, temperature.
    pub status_block: StatusBlock,
}

/// Layout of the per-tick status read.
#[derive(Debug, Clone, Copy)]
pub struct StatusBlock {
    pub addr: u16,
    pub len: u16,
    pub position: &'static Register,
    pub velocity: &'static Register,
    pub load: &'static Register,
    pub voltage: &'static Register,
    pub temperature: &'static Register,
    /// Velocity register unit in degrees per second.
    pub velocity_deg_s: f32,
    /// Load register unit in percent of maximum.
    pub load_pct: f32,
    /// Voltage register unit in volts.
    pub voltage_v: f32,
}
