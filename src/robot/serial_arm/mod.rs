//! A real 6-servo arm on a serial bus, driven the way LeRobot drives it: handshake (ping, model
//! number, firmware), calibration check (refuse to arm on a mismatch, naming the motor), the
//! arm's configure step, normalised reads and goals, and disconnect = torque off then unlock,
//! retried.
//!
//! Torque: a follower connects with torque **off** (the console shows it DISARMED, and that
//! is what the servos are); torque comes on only through [`Follower::set_torque`], which first
//! sets every goal to the present position. While torque is on, each status read must succeed
//! within [`TORQUE_ON_READ_BUDGET`] (fast retries of garbled replies included): the first read
//! that does not cuts torque at once with a broadcast that needs no reply, so a bus that starts
//! answering garbage, nothing or bad checksums leaves the arm unpowered, not driven blind.
//!
//! The arm-specific parts (ids, models, registers, configure values) come from an [`ArmSpec`]
//! (`spec.rs`) defined in `so_arm.rs` and `koch.rs`; connect, the calibration check and
//! disconnect are in `lifecycle.rs`, the servo error bits in `status_bits.rs`.

// Joint loops index several parallel per-joint arrays at once.
#![allow(clippy::needless_range_loop)]

use std::time::Duration;

mod lifecycle;
mod spec;
mod status_bits;

pub use spec::{ArmRegisters, ArmSpec, ConfigWrite, Role, StatusBlock};
pub use status_bits::{dynamixel_hardware_bits, unified_error_bits};

use crate::robot::bus::{Bus, BusConfig};
use crate::robot::calibration::{self, Calibration, MotorCalibration};
use crate::robot::feetech::table::{ByteOrder, Register};
use crate::robot::protocol::Protocol;
use crate::robot::{
    Follower, JointLimit, Joints, Leader, MotorHealth, Observation, RobotError, JOINT_NAMES,
    NUM_JOINTS,
};

/// The longest a follower holding torque spends on one status read, retries included, before
/// it gives up and cuts torque: two attempts of 30 ms (a 6-servo sync read takes about 1 ms
/// on the wire plus the USB adapter's latency, 16 ms at most on FTDI's default), so one lost
/// reply is retried. With the loop period on top (33 ms at 30 fps) the torque-off broadcast
/// reaches the bus within about 95 ms of the bus going bad, well inside 150 ms.
pub const TORQUE_ON_READ_BUDGET: Duration = Duration::from_millis(60);
/// Attempts of each disconnect write (LeRobot's `num_retry=5`).
pub const DISCONNECT_RETRIES: u32 = 5;

/// A serial arm.
pub struct SerialArm {
    spec: ArmSpec,
    port: String,
    baud: u32,
    bus_config: BusConfig,
    calibration: Calibration,
    bus: Option<Bus>,
    torque: bool,
    cal: [MotorCalibration; NUM_JOINTS],
}

impl SerialArm {
    /// An arm on `port` with its calibration (checked against the spec's motors here, against
    /// the servos on connect).
    pub fn new(
        spec: ArmSpec,
        port: &str,
        baud: u32,
        calibration: Calibration,
    ) -> Result<SerialArm, RobotError> {
        let motors: Vec<(&str, u8)> = JOINT_NAMES.iter().copied().zip(spec.ids).collect();
        calibration
            .check_motors(&motors)
            .map_err(|e| RobotError::Config(e.to_string()))?;
        let mut cal = [MotorCalibration {
            id: 0,
            drive_mode: 0,
            homing_offset: 0,
            range_min: 0,
            range_max: 4095,
        }; NUM_JOINTS];
        for (i, name) in JOINT_NAMES.iter().enumerate() {
            if let Some(m) = calibration.get(name) {
                cal[i] = *m;
            }
        }
        Ok(SerialArm {
            spec,
            port: port.to_string(),
            baud,
            bus_config: BusConfig::default(),
            calibration,
            bus: None,
            torque: false,
            cal,
        })
    }

    /// Find the calibration file `id` in LeRobot's folders (or `dir`) and build the arm.
    pub fn from_calibration_id(
        spec: ArmSpec,
        port: &str,
        baud: u32,
        id: &str,
        dir: Option<&std::path::Path>,
    ) -> Result<SerialArm, RobotError> {
        let path = calibration::find(dir, spec.device, spec.calibration_classes, id)
            .map_err(|e| RobotError::Config(e.to_string()))?;
        let cal = Calibration::load(&path).map_err(|e| RobotError::Config(e.to_string()))?;
        SerialArm::new(spec, port, baud, cal)
    }

    pub fn spec(&self) -> &ArmSpec {
        &self.spec
    }
    pub fn calibration(&self) -> &Calibration {
        &self.calibration
    }
    /// Change the bus timeout / retries (before or after connect).
    pub fn set_bus_config(&mut self, config: BusConfig) {
        self.bus_config = config;
        if let Some(b) = &mut self.bus {
            b.set_config(config);
        }
    }
    /// The open bus (for calibration procedures and diagnostics).
    pub fn bus_mut(&mut self) -> Option<&mut Bus> {
        self.bus.as_mut()
    }

    fn bus(&mut self) -> Result<&mut Bus, RobotError> {
        self.bus
            .as_mut()
            .ok_or_else(|| RobotError::Disconnected("not connected; call connect first".into()))
    }

    fn encode(&self, reg: &Register, v: i32) -> Result<Vec<u8>, RobotError> {
        let bytes = match self.spec.protocol {
            Protocol::Feetech => reg.encode(v, ByteOrder::Little),
            Protocol::Dynamixel => super::dynamixel::table::encode(reg, v),
        };
        bytes.ok_or_else(|| {
            RobotError::Config(format!("value {v} does not fit register {}", reg.name))
        })
    }

    fn decode(&self, reg: &Register, bytes: &[u8]) -> Result<i32, RobotError> {
        let v = match self.spec.protocol {
            Protocol::Feetech => reg.decode(bytes, ByteOrder::Little),
            Protocol::Dynamixel => super::dynamixel::table::decode(reg, bytes),
        };
        v.ok_or_else(|| RobotError::Protocol(format!("short reply for register {}", reg.name)))
    }

    fn write_reg(&mut self, joint: usize, reg: &Register, v: i32) -> Result<(), RobotError> {
        let data = self.encode(reg, v)?;
        let id = self.spec.ids[joint];
        self.bus()?.write(id, reg.addr, &data)
    }

    fn read_reg(&mut self, joint: usize, reg: &Register) -> Result<i32, RobotError> {
        let id = self.spec.ids[joint];
        let st = self.bus()?.read(id, reg.addr, reg.size as u16)?;
        self.decode(reg, &st.data)
    }

    /// Torque off then unlock on one joint (LeRobot `disable_torque`).
    fn torque_off_joint(&mut self, joint: usize) -> Result<(), RobotError> {
        let regs = self.spec.regs;
        self.write_reg(joint, regs.torque_enable, 0)?;
        if let Some(lock) = regs.lock {
            self.write_reg(joint, lock, 0)?;
        }
        Ok(())
    }

    /// Torque on then lock on one joint (LeRobot `enable_torque`).
    fn torque_on_joint(&mut self, joint: usize) -> Result<(), RobotError> {
        let regs = self.spec.regs;
        self.write_reg(joint, regs.torque_enable, 1)?;
        if let Some(lock) = regs.lock {
            self.write_reg(joint, lock, 1)?;
        }
        Ok(())
    }

    /// Raw Present_Position of every joint (after the homing offset).
    pub fn read_raw_positions(&mut self) -> Result<[i32; NUM_JOINTS], RobotError> {
        let r = self.spec.regs.status_block.position;
        let ids = self.spec.ids;
        let st = self.bus()?.sync_read(&ids, r.addr, r.size as u16)?;
        let mut out = [0; NUM_JOINTS];
        for (o, s) in out.iter_mut().zip(&st) {
            *o = self.decode(r, &s.data)?;
        }
        Ok(out)
    }

    fn sync_write_raw(
        &mut self,
        reg: &Register,
        values: &[i32; NUM_JOINTS],
    ) -> Result<(), RobotError> {
        let mut data = Vec::with_capacity(NUM_JOINTS);
        for v in values {
            data.push(self.encode(reg, *v)?);
        }
        let items: Vec<(u8, &[u8])> = self
            .spec
            .ids
            .iter()
            .copied()
            .zip(data.iter().map(Vec::as_slice))
            .collect();
        let (addr, size) = (reg.addr, reg.size as u16);
        self.bus()?.sync_write(addr, size, &items)
    }

    fn do_read(&mut self) -> Result<Observation, RobotError> {
        let b = self.spec.regs.status_block;
        let ids = self.spec.ids;
        let budget =
            (self.spec.role == Role::Follower && self.torque).then_some(TORQUE_ON_READ_BUDGET);
        let replies = self.bus()?.sync_read_within(&ids, b.addr, b.len, budget)?;
        let mut obs = Observation {
            position: [0.0; NUM_JOINTS],
            velocity: [0.0; NUM_JOINTS],
            health: [MotorHealth::default(); NUM_JOINTS],
            timestamp: 0.0,
            env_state: None,
        };
        for (j, st) in replies.iter().enumerate() {
            let field = |r: &Register| {
                let at = (r.addr - b.addr) as usize;
                st.data.get(at..at + r.size as usize).unwrap_or(&[])
            };
            let raw = self.decode(b.position, field(b.position))?;
            obs.position[j] = calibration::normalize(
                raw as i64,
                &self.cal[j],
                self.spec.norm[j],
                self.spec.apply_drive_mode,
            ) as f32;
            obs.velocity[j] = self.decode(b.velocity, field(b.velocity))? as f32 * b.velocity_deg_s;
            obs.health[j] = MotorHealth {
                load_pct: self.decode(b.load, field(b.load))? as f32 * b.load_pct,
                voltage_v: self.decode(b.voltage, field(b.voltage))? as f32 * b.voltage_v,
                temperature_c: self.decode(b.temperature, field(b.temperature))? as f32,
                error_bits: unified_error_bits(self.spec.protocol, st.error),
            };
        }
        // A Dynamixel alert only says "hardware error": fetch the cause from the servo.
        if self.spec.protocol == Protocol::Dynamixel {
            for j in 0..NUM_JOINTS {
                if replies[j].error & 0x80 != 0 {
                    let reg = super::dynamixel::table::regs::HARDWARE_ERROR_STATUS;
                    if let Ok(hw) = self.read_reg(j, reg) {
                        obs.health[j].error_bits = dynamixel_hardware_bits(hw as u8);
                    }
                }
            }
        }
        Ok(obs)
    }

    fn do_send(&mut self, goal: &Joints) -> Result<Joints, RobotError> {
        let limits = self.limits_now();
        let mut raw = [0i32; NUM_JOINTS];
        let mut sent = *goal;
        for j in 0..NUM_JOINTS {
            let v = if goal[j].is_finite() {
                limits[j].clamp(goal[j])
            } else {
                return Err(RobotError::Config(format!(
                    "goal for `{}` is not a number",
                    JOINT_NAMES[j]
                )));
            };
            sent[j] = v;
            raw[j] = calibration::unnormalize(
                v as f64,
                &self.cal[j],
                self.spec.norm[j],
                self.spec.apply_drive_mode,
            ) as i32;
        }
        let reg = self.spec.regs.goal_position;
        self.sync_write_raw(reg, &raw)?;
        Ok(sent)
    }

    fn limits_now(&self) -> [JointLimit; NUM_JOINTS] {
        let mut out = [JointLimit { min: 0.0, max: 0.0 }; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let (lo, hi) = calibration::normalized_range(&self.cal[j], self.spec.norm[j]);
            out[j] = JointLimit {
                min: lo as f32,
                max: hi as f32,
            };
        }
        out
    }

    /// A follower holding torque whose read or goal write failed (after the bus's retries) is
    /// not driven blind: torque is cut at once with one SYNC_WRITE, which needs no reply. The
    /// caller sees the error and [`Follower::torque_enabled`] turning false; its e-stop then
    /// repeats the cut with per-joint confirmations ([`Follower::set_torque`]).
    fn track<T>(&mut self, r: Result<T, RobotError>) -> Result<T, RobotError> {
        if r.is_err() && self.spec.role == Role::Follower && self.torque {
            self.torque = false;
            let reg = self.spec.regs.torque_enable;
            let _ = self.sync_write_raw(reg, &[0; NUM_JOINTS]);
        }
        r
    }
    /// Per-joint error counters of the bus.
    pub fn counters(&self) -> [u64; NUM_JOINTS] {
        let mut out = [0; NUM_JOINTS];
        if let Some(b) = &self.bus {
            for (o, id) in out.iter_mut().zip(self.spec.ids) {
                *o = b.counters(id).total();
            }
        }
        out
    }
}

impl Follower for SerialArm {
    fn describe(&self) -> String {
        format!("{} {}", self.spec.kind, self.port)
    }
    fn connect(&mut self) -> Result<(), RobotError> {
        let r = self.do_connect();
        if r.is_err() {
            // Never leave a half-configured arm powered.
            if self.bus.is_some() {
                let _ = self.broadcast_torque_off();
            }
        }
        r
    }
    fn read(&mut self) -> Result<Observation, RobotError> {
        let r = self.do_read();
        self.track(r)
    }
    fn send_action(&mut self, goal: &Joints) -> Result<Joints, RobotError> {
        if self.spec.role != Role::Follower {
            return Err(RobotError::Config(format!(
                "{} is a leader arm and cannot be driven",
                self.spec.kind
            )));
        }
        let r = self.do_send(goal);
        self.track(r)
    }
    fn set_torque(&mut self, enabled: bool) -> Result<(), RobotError> {
        if enabled {
            let present = self.read_raw_positions()?;
            let goal = self.spec.regs.goal_position;
            self.sync_write_raw(goal, &present)?;
            for j in 0..NUM_JOINTS {
                self.torque_on_joint(j)?;
            }
            self.torque = true;
            Ok(())
        } else {
            self.broadcast_torque_off()
        }
    }
    fn torque_enabled(&self) -> bool {
        self.torque
    }
    fn limits(&self) -> [JointLimit; NUM_JOINTS] {
        self.limits_now()
    }
    fn disconnect(&mut self) -> Result<(), RobotError> {
        self.do_disconnect()
    }
    fn error_counters(&self) -> [u64; NUM_JOINTS] {
        self.counters()
    }
    fn calibration_bus(
        &mut self,
    ) -> Option<&mut dyn crate::robot::calibration::procedure::CalibrationBus> {
        Some(self)
    }
}

impl Leader for SerialArm {
    fn describe(&self) -> String {
        format!("{} {}", self.spec.kind, self.port)
    }
    fn connect(&mut self) -> Result<(), RobotError> {
        Follower::connect(self)
    }
    fn read(&mut self) -> Result<Joints, RobotError> {
        let r = self.read_raw_positions();
        let raw = self.track(r)?;
        let mut out = [0.0; NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            out[j] = calibration::normalize(
                raw[j] as i64,
                &self.cal[j],
                self.spec.norm[j],
                self.spec.apply_drive_mode,
            ) as f32;
        }
        Ok(out)
    }
    fn disconnect(&mut self) -> Result<(), RobotError> {
        self.do_disconnect()
    }
    fn calibration_bus(
        &mut self,
    ) -> Option<&mut dyn crate::robot::calibration::procedure::CalibrationBus> {
        Some(self)
    }
}

/// Default reply deadline of the arms (LeRobot's 50 ms budget).
pub const DEFAULT_TIMEOUT: Duration = Duration::from_millis(50);
