//! Koch v1.1 arms (Dynamixel X-series, Protocol 2.0): follower (XL430-W250 base joints,
//! XL330-M288 elsewhere) and leader (XL330-M077), with LeRobot's configure step (return delay
//! 0, extended-position mode, current-based position on the gripper, elbow P/I/D 1500/0/600;
//! the leader's gripper is a torque-on trigger).

use super::calibration::{DeviceKind, NormMode};
use super::dynamixel::table::{
    regs, MODE_CURRENT_POSITION, MODE_EXTENDED_POSITION, XL330_M077, XL330_M288, XL430_W250,
};
use super::protocol::Protocol;
use super::serial_arm::{ArmRegisters, ArmSpec, ConfigWrite, Role, StatusBlock};

const ELBOW: usize = 2;
const GRIPPER: usize = 5;

fn registers() -> ArmRegisters {
    ArmRegisters {
        model: regs::MODEL_NUMBER,
        firmware: &[regs::FIRMWARE_VERSION],
        torque_enable: regs::TORQUE_ENABLE,
        lock: None,
        homing_offset: regs::HOMING_OFFSET,
        min_limit: regs::MIN_POSITION_LIMIT,
        max_limit: regs::MAX_POSITION_LIMIT,
        goal_position: regs::GOAL_POSITION,
        status_block: StatusBlock {
            addr: 126,
            len: 21,
            position: regs::PRESENT_POSITION,
            velocity: regs::PRESENT_VELOCITY,
            load: regs::PRESENT_CURRENT,
            voltage: regs::PRESENT_INPUT_VOLTAGE,
            temperature: regs::PRESENT_TEMPERATURE,
            // 0.229 rpm per unit.
            velocity_deg_s: 0.229 * 6.0,
            // 1 mA per unit against the XL330's 1750 mA current limit.
            load_pct: 100.0 / 1750.0,
            voltage_v: 0.1,
        },
    }
}

fn configure() -> Vec<ConfigWrite> {
    let mut c: Vec<ConfigWrite> = vec![(None, regs::RETURN_DELAY_TIME, 0)];
    for j in 0..GRIPPER {
        c.push((Some(j), regs::OPERATING_MODE, MODE_EXTENDED_POSITION as i32));
    }
    c.push((
        Some(GRIPPER),
        regs::OPERATING_MODE,
        MODE_CURRENT_POSITION as i32,
    ));
    c
}

/// The Koch follower. `use_degrees` defaults to false in LeRobot.
pub fn follower(use_degrees: bool) -> ArmSpec {
    let arm = if use_degrees {
        NormMode::Degrees
    } else {
        NormMode::RangeM100_100
    };
    let mut configure = configure();
    configure.extend([
        (Some(ELBOW), regs::POSITION_P_GAIN, 1500),
        (Some(ELBOW), regs::POSITION_I_GAIN, 0),
        (Some(ELBOW), regs::POSITION_D_GAIN, 600),
    ]);
    const BASE: &[u16] = &[XL430_W250, XL330_M288];
    ArmSpec {
        kind: "koch_follower",
        calibration_classes: &["koch_follower"],
        device: DeviceKind::Robot,
        role: Role::Follower,
        protocol: Protocol::Dynamixel,
        ids: [1, 2, 3, 4, 5, 6],
        models: [BASE, BASE, BASE, BASE, BASE, BASE],
        norm: [arm, arm, arm, arm, arm, NormMode::Range0_100],
        apply_drive_mode: false,
        regs: registers(),
        configure,
        clear_phase_bit4: false,
        // Connects limp; arming enables torque (goal = present first).
        torque_joints: Vec::new(),
    }
}

/// The Koch leader: RANGE_M100_100 joints, gripper trigger held by current-based position.
pub fn leader() -> ArmSpec {
    let m = NormMode::RangeM100_100;
    ArmSpec {
        kind: "koch_leader",
        calibration_classes: &["koch_leader"],
        device: DeviceKind::Teleoperator,
        role: Role::Leader,
        protocol: Protocol::Dynamixel,
        ids: [1, 2, 3, 4, 5, 6],
        models: [&[XL330_M077]; 6],
        norm: [m, m, m, m, m, NormMode::Range0_100],
        apply_drive_mode: false,
        regs: registers(),
        configure: configure(),
        clear_phase_bit4: false,
        torque_joints: vec![GRIPPER],
    }
}
