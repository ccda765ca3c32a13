//! SO-100 / SO-101 arms (6× Feetech STS3215): the follower and leader specs with LeRobot's
//! configure step (return delay 0, acceleration 254, Phase bit 4 cleared, position mode, P/I/D
//! 16/0/32, gripper torque and current protection).

use super::calibration::{DeviceKind, NormMode};
use super::feetech::table::{regs, STS3215_MODEL};
use super::protocol::Protocol;
use super::serial_arm::{ArmRegisters, ArmSpec, ConfigWrite, Role, StatusBlock};

/// Which SO arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SoVariant {
    So100,
    So101,
}

const GRIPPER: usize = 5;

fn registers() -> ArmRegisters {
    ArmRegisters {
        model: regs::MODEL_NUMBER,
        firmware: &[regs::FIRMWARE_MAJOR, regs::FIRMWARE_MINOR],
        torque_enable: regs::TORQUE_ENABLE,
        lock: Some(regs::LOCK),
        homing_offset: regs::HOMING_OFFSET,
        min_limit: regs::MIN_POSITION_LIMIT,
        max_limit: regs::MAX_POSITION_LIMIT,
        goal_position: regs::GOAL_POSITION,
        status_block: StatusBlock {
            addr: 56,
            len: 8,
            position: regs::PRESENT_POSITION,
            velocity: regs::PRESENT_VELOCITY,
            load: regs::PRESENT_LOAD,
            voltage: regs::PRESENT_VOLTAGE,
            temperature: regs::PRESENT_TEMPERATURE,
            velocity_deg_s: 360.0 / 4096.0,
            load_pct: 0.1,
            voltage_v: 0.1,
        },
    }
}

fn norm(use_degrees: bool) -> [NormMode; 6] {
    let arm = if use_degrees {
        NormMode::Degrees
    } else {
        NormMode::RangeM100_100
    };
    [arm, arm, arm, arm, arm, NormMode::Range0_100]
}

/// LeRobot's device kind and the calibration folders it has used for this arm, newest first
/// (`so_follower` since 0.4, `so101_follower` before).
fn identity(variant: SoVariant, role: Role) -> (&'static str, &'static [&'static str]) {
    match (variant, role) {
        (SoVariant::So100, Role::Follower) => {
            ("so100_follower", &["so_follower", "so100_follower"])
        }
        (SoVariant::So101, Role::Follower) => {
            ("so101_follower", &["so_follower", "so101_follower"])
        }
        (SoVariant::So100, Role::Leader) => ("so100_leader", &["so_leader", "so100_leader"]),
        (SoVariant::So101, Role::Leader) => ("so101_leader", &["so_leader", "so101_leader"]),
    }
}

/// The spec both SO roles share; the role picks the identity and the device kind. Neither
/// role holds torque at connect: the follower enables it when armed, the leader never does.
fn spec(variant: SoVariant, role: Role, use_degrees: bool, configure: Vec<ConfigWrite>) -> ArmSpec {
    let (kind, calibration_classes) = identity(variant, role);
    let device = match role {
        Role::Follower => DeviceKind::Robot,
        Role::Leader => DeviceKind::Teleoperator,
    };
    ArmSpec {
        kind,
        calibration_classes,
        device,
        role,
        protocol: Protocol::Feetech,
        ids: [1, 2, 3, 4, 5, 6],
        models: [&[STS3215_MODEL]; 6],
        norm: norm(use_degrees),
        apply_drive_mode: true,
        regs: registers(),
        configure,
        clear_phase_bit4: true,
        torque_joints: Vec::new(),
    }
}

/// LeRobot `configure_motors` (all Feetech arms, run with torque off).
fn base_configure() -> Vec<ConfigWrite> {
    vec![
        (None, regs::RETURN_DELAY_TIME, 0),
        (None, regs::MAXIMUM_ACCELERATION, 254),
        (None, regs::ACCELERATION, 254),
        (None, regs::OPERATING_MODE, 0),
    ]
}

/// The SO follower: `use_degrees` selects DEGREES (LeRobot ≥ 0.4.4 default) or RANGE_M100_100.
pub fn follower(variant: SoVariant, use_degrees: bool) -> ArmSpec {
    let mut configure = base_configure();
    configure.extend([
        (None, regs::P_COEFFICIENT, 16),
        (None, regs::I_COEFFICIENT, 0),
        (None, regs::D_COEFFICIENT, 32),
        (Some(GRIPPER), regs::MAX_TORQUE_LIMIT, 500),
        (Some(GRIPPER), regs::PROTECTION_CURRENT, 250),
        (Some(GRIPPER), regs::OVERLOAD_TORQUE, 25),
    ]);
    spec(variant, Role::Follower, use_degrees, configure)
}

/// The SO leader: configured like the follower's motors, torque stays off.
pub fn leader(variant: SoVariant, use_degrees: bool) -> ArmSpec {
    spec(variant, Role::Leader, use_degrees, base_configure())
}
