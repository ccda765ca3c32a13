//! A serial arm's life on the bus: the handshake (ping, model number, firmware), the
//! calibration check and write, connect (torque off, the arm's configure step) and
//! disconnect (torque off by broadcast, confirmed per joint, then unlock, retried).

// Joint loops index several parallel per-joint arrays at once.
#![allow(clippy::needless_range_loop)]

use super::{Role, SerialArm, DISCONNECT_RETRIES};
use crate::robot::bus::Bus;
use crate::robot::calibration::Calibration;
use crate::robot::protocol::Protocol;
use crate::robot::{RobotError, JOINT_NAMES, NUM_JOINTS};

impl SerialArm {
    /// Ping every motor, check model numbers and (Feetech) equal firmware.
    pub(super) fn handshake(&mut self) -> Result<(), RobotError> {
        let regs = self.spec.regs;
        let mut firmware: Option<(Vec<i32>, usize)> = None;
        for j in 0..NUM_JOINTS {
            let id = self.spec.ids[j];
            self.bus()?.ping(id).map_err(|e| match e {
                RobotError::Timeout { .. } => RobotError::Config(format!(
                    "motor `{}` (id {id}) does not answer on {}: check power, cabling and that the id was set up",
                    JOINT_NAMES[j], self.port
                )),
                other => other,
            })?;
            let model = self.read_reg(j, regs.model)? as u16;
            if !self.spec.models[j].contains(&model) {
                return Err(RobotError::Config(format!(
                    "motor `{}` (id {id}) reports model {model}, expected {:?} for {}",
                    JOINT_NAMES[j], self.spec.models[j], self.spec.kind
                )));
            }
            let mut fw = Vec::new();
            for r in regs.firmware {
                fw.push(self.read_reg(j, r)?);
            }
            match &firmware {
                None => firmware = Some((fw, j)),
                Some((first, k)) if self.spec.protocol == Protocol::Feetech && *first != fw => {
                    return Err(RobotError::Config(format!(
                        "motor `{}` runs firmware {fw:?} but `{}` runs {first:?}; LeRobot requires the same firmware on every motor",
                        JOINT_NAMES[j], JOINT_NAMES[*k]
                    )))
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// Compare the motors' homing offsets and limits with the calibration file.
    pub fn check_calibration(&mut self) -> Result<(), RobotError> {
        let regs = self.spec.regs;
        for j in 0..NUM_JOINTS {
            let c = self.cal[j];
            let off = self.read_reg(j, regs.homing_offset)? as i64;
            let min = self.read_reg(j, regs.min_limit)? as i64;
            let max = self.read_reg(j, regs.max_limit)? as i64;
            let mut why = Vec::new();
            if off != c.homing_offset {
                why.push(format!(
                    "Homing_Offset is {off}, file says {}",
                    c.homing_offset
                ));
            }
            if min != c.range_min {
                why.push(format!(
                    "Min_Position_Limit is {min}, file says range_min {}",
                    c.range_min
                ));
            }
            if max != c.range_max {
                why.push(format!(
                    "Max_Position_Limit is {max}, file says range_max {}",
                    c.range_max
                ));
            }
            if !why.is_empty() {
                return Err(RobotError::Config(format!(
                    "calibration does not match the arm: motor `{}` (id {}): {}; write the calibration (`pact calibrate`) or pick the right --id",
                    JOINT_NAMES[j],
                    self.spec.ids[j],
                    why.join("; ")
                )));
            }
        }
        Ok(())
    }

    /// Push the calibration into the motors' EEPROM (Homing_Offset, Min/Max_Position_Limit),
    /// with torque off and unlocked.
    pub fn write_calibration(&mut self) -> Result<(), RobotError> {
        let regs = self.spec.regs;
        for j in 0..NUM_JOINTS {
            self.torque_off_joint(j)?;
            let c = self.cal[j];
            self.write_reg(j, regs.homing_offset, c.homing_offset as i32)?;
            self.write_reg(j, regs.min_limit, c.range_min as i32)?;
            self.write_reg(j, regs.max_limit, c.range_max as i32)?;
        }
        self.torque = false;
        Ok(())
    }

    /// Replace the calibration (after a calibration procedure).
    pub fn set_calibration(&mut self, calibration: Calibration) -> Result<(), RobotError> {
        let spec = self.spec.clone();
        let fresh = SerialArm::new(spec, &self.port, self.baud, calibration)?;
        self.cal = fresh.cal;
        self.calibration = fresh.calibration;
        Ok(())
    }

    /// Open the port and run the handshake only (calibration procedures).
    pub fn open(&mut self) -> Result<(), RobotError> {
        if self.bus.is_none() {
            self.bus = Some(Bus::open(
                &self.port,
                self.baud,
                self.spec.protocol,
                self.bus_config,
            )?);
        }
        self.handshake()
    }

    pub(super) fn do_connect(&mut self) -> Result<(), RobotError> {
        self.open()?;
        self.check_calibration()?;
        for j in 0..NUM_JOINTS {
            self.torque_off_joint(j)?;
        }
        self.torque = false;
        for (joint, reg, v) in self.spec.configure.clone() {
            match joint {
                Some(j) => self.write_reg(j, reg, v)?,
                None => {
                    for j in 0..NUM_JOINTS {
                        self.write_reg(j, reg, v)?;
                    }
                }
            }
        }
        if self.spec.clear_phase_bit4 {
            let phase = crate::robot::feetech::table::regs::PHASE;
            for j in 0..NUM_JOINTS {
                let v = self.read_reg(j, phase)?;
                if v & 0x10 != 0 {
                    self.write_reg(j, phase, v & !0x10)?;
                }
            }
        }
        // A follower stays limp until it is armed; only a leader's trigger joints hold.
        let hold = match self.spec.role {
            Role::Follower => Vec::new(),
            Role::Leader => self.spec.torque_joints.clone(),
        };
        if !hold.is_empty() {
            // Hold the present pose: goal = present before torque comes on.
            let present = self.read_raw_positions()?;
            let goal = self.spec.regs.goal_position;
            self.sync_write_raw(goal, &present)?;
        }
        for &j in &hold {
            self.torque_on_joint(j)?;
        }
        self.torque = !hold.is_empty();
        Ok(())
    }

    /// Torque off on every joint in one SYNC_WRITE (no reply needed, so it gets through a bus
    /// that answers garbage), then confirmed per joint with acknowledged writes (torque off,
    /// unlock). The confirmations stop at the first joint that does not answer at all: the
    /// bus is down and each further try would only hold up the control loop.
    pub(super) fn broadcast_torque_off(&mut self) -> Result<(), RobotError> {
        self.torque = false;
        let reg = self.spec.regs.torque_enable;
        let broadcast = self.sync_write_raw(reg, &[0; NUM_JOINTS]);
        let mut unconfirmed: Option<(usize, RobotError)> = None;
        for j in 0..NUM_JOINTS {
            match self.torque_off_joint(j) {
                Ok(()) => {}
                Err(e @ (RobotError::Timeout { .. } | RobotError::Disconnected(_))) => {
                    unconfirmed.get_or_insert((j, e));
                    break;
                }
                Err(e) => {
                    unconfirmed.get_or_insert((j, e));
                }
            }
        }
        match (broadcast, unconfirmed) {
            (Err(e), _) => Err(e),
            (Ok(()), Some((j, e))) => Err(RobotError::Io(format!(
                "torque-off broadcast sent, but `{}` did not confirm it: {e}",
                JOINT_NAMES[j]
            ))),
            (Ok(()), None) => Ok(()),
        }
    }

    pub(super) fn do_disconnect(&mut self) -> Result<(), RobotError> {
        if self.bus.is_none() {
            return Ok(());
        }
        let mut failed = Vec::new();
        for j in 0..NUM_JOINTS {
            let mut ok = false;
            let mut last = None;
            for _ in 0..DISCONNECT_RETRIES {
                match self.torque_off_joint(j) {
                    Ok(()) => {
                        ok = true;
                        break;
                    }
                    Err(e @ RobotError::Disconnected(_)) => {
                        last = Some(e);
                        break;
                    }
                    Err(e) => last = Some(e),
                }
            }
            if !ok {
                failed.push(format!(
                    "`{}`: {}",
                    JOINT_NAMES[j],
                    last.map(|e| e.to_string()).unwrap_or_default()
                ));
            }
        }
        self.torque = false;
        self.bus = None;
        if failed.is_empty() {
            Ok(())
        } else {
            Err(RobotError::Io(format!(
                "torque off failed on {}",
                failed.join(", ")
            )))
        }
    }
}
