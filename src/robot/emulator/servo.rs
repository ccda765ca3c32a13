//! One emulated servo: its control-table memory initialised from the factory values, the
//! register semantics the firmware applies (torque enable, homing offset, position limits,
//! EEPROM protection) and the simulator's servo dynamics ([`ServoModel`], in raw encoder steps)
//! moving the shaft toward the goal.

use crate::robot::dynamixel::table::{self as dxl_table, X_SERIES};
use crate::robot::feetech::table::{sign_magnitude_encode, ByteOrder, Register, STS3215};
use crate::robot::protocol::Protocol;
use crate::robot::sim::servo::{ServoModel, ServoParams, STEPS_PER_TURN};

/// Size of the emulated memory (both tables end below 160).
pub const MEMORY: usize = 256;

/// Longest integration step of the servo model; longer gaps between bus packets are split.
const MAX_SUBSTEP_S: f64 = 0.002;

/// X-series Present_Velocity unit: 0.229 rpm.
const DXL_RPM_PER_UNIT: f64 = 0.229;

/// X-series Present_Current at 100 % load, mA (the XL330's current limit).
const DXL_FULL_LOAD_MA: f64 = 1750.0;

/// The emulator's default dynamics: the simulated STS3215 joint, in raw steps, without
/// reading noise (so the emulator answers deterministically).
pub fn default_dynamics() -> ServoParams {
    ServoParams {
        noise_steps: 0.0,
        ..ServoParams::sts3215_degrees(0).in_steps()
    }
}

/// An emulated servo.
#[derive(Debug, Clone)]
pub struct EmulatedServo {
    pub protocol: Protocol,
    pub id: u8,
    pub mem: [u8; MEMORY],
    /// The shaft: position (encoder steps before the homing offset), velocity, load.
    pub model: ServoModel,
    /// Error bits forced by a fault flag.
    pub forced_error: u8,
}

/// Outcome of a write: Dynamixel reports an access error for EEPROM writes with torque on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WriteResult {
    Ok,
    AccessError,
}

impl EmulatedServo {
    /// A servo at mid-range (2048) at rest; `dynamics` must be in raw steps.
    pub fn new(protocol: Protocol, id: u8, dynamics: ServoParams) -> EmulatedServo {
        let mut model = ServoModel::new(dynamics);
        model.reset(STEPS_PER_TURN / 2.0);
        let mut s = EmulatedServo {
            protocol,
            id,
            mem: [0; MEMORY],
            model,
            forced_error: 0,
        };
        for r in s.table() {
            if let Some(bytes) = s.encode(r, r.default) {
                s.mem[r.addr as usize..r.addr as usize + bytes.len()].copy_from_slice(&bytes);
            }
        }
        let id_reg = s.reg("ID");
        s.mem[id_reg.addr as usize] = id;
        if protocol == Protocol::Dynamixel {
            // Koch: XL330-M288 on all joints but the base (XL430-W250) is typical; report 1200.
            s.mem[0..2].copy_from_slice(&dxl_table::XL330_M288.to_le_bytes());
        }
        s.set_goal_to_present();
        s.refresh();
        s
    }

    pub fn table(&self) -> &'static [Register] {
        match self.protocol {
            Protocol::Feetech => STS3215,
            Protocol::Dynamixel => X_SERIES,
        }
    }

    fn reg(&self, name: &str) -> &'static Register {
        // Names used here exist in both tables (checked by the emulator tests).
        let table = self.table();
        table.iter().find(|r| r.name == name).unwrap_or(&table[0])
    }

    fn encode(&self, r: &Register, v: i32) -> Option<Vec<u8>> {
        match self.protocol {
            Protocol::Feetech => r.encode(v, ByteOrder::Little),
            Protocol::Dynamixel => dxl_table::encode(r, v),
        }
    }

    /// Read a register value by name.
    pub fn get(&self, name: &str) -> i32 {
        let r = self.reg(name);
        let b = &self.mem[r.addr as usize..r.addr as usize + r.size as usize];
        match self.protocol {
            Protocol::Feetech => r.decode(b, ByteOrder::Little).unwrap_or(0),
            Protocol::Dynamixel => dxl_table::decode(r, b).unwrap_or(0),
        }
    }

    /// Set a register value by name, bypassing firmware checks (test hooks, model updates).
    pub fn set(&mut self, name: &str, v: i32) {
        let r = self.reg(name);
        let bytes = match self.protocol {
            // Present registers wrap rather than fail when the model overshoots.
            Protocol::Feetech => match r.sign_bit {
                Some(b) => {
                    let lim = (1i32 << b) - 1;
                    let raw = sign_magnitude_encode(v.clamp(-lim, lim), b).unwrap_or(0);
                    ByteOrder::Little.encode(raw as u32, r.size)
                }
                None => ByteOrder::Little.encode(v.max(0) as u32, r.size),
            },
            Protocol::Dynamixel => v.to_le_bytes()[..r.size as usize].to_vec(),
        };
        self.mem[r.addr as usize..r.addr as usize + bytes.len()].copy_from_slice(&bytes);
    }

    pub fn torque_on(&self) -> bool {
        self.get("Torque_Enable") != 0
    }

    fn homing_offset(&self) -> f64 {
        self.get("Homing_Offset") as f64
    }

    /// Present_Position as the firmware reports it for an actual shaft position.
    fn present_from_actual(&self, actual: f64) -> i32 {
        match self.protocol {
            // STS: Present = Actual − Homing_Offset, single-turn (wraps at 4096).
            Protocol::Feetech => {
                ((actual.round() as i64 - self.homing_offset() as i64).rem_euclid(4096)) as i32
            }
            // X-series: Present = Actual + Homing_Offset.
            Protocol::Dynamixel => (actual.round() + self.homing_offset()) as i32,
        }
    }

    /// Actual shaft target for the goal register, clamped to the position limits.
    fn target_actual(&self) -> f64 {
        let goal = self.get("Goal_Position") as f64;
        let (lo, hi) = (
            self.get("Min_Position_Limit") as f64,
            self.get("Max_Position_Limit") as f64,
        );
        let goal = if hi > lo { goal.clamp(lo, hi) } else { goal };
        match self.protocol {
            Protocol::Feetech => goal + self.homing_offset(),
            Protocol::Dynamixel => goal - self.homing_offset(),
        }
    }

    /// Actual shaft position, encoder steps (before the homing offset).
    pub fn actual(&self) -> f64 {
        self.model.true_position()
    }

    fn set_goal_to_present(&mut self) {
        let p = self.present_from_actual(self.actual());
        self.set("Goal_Position", p);
    }

    /// Advance the servo model by `dt` seconds (in steps of at most 2 ms), driven toward the
    /// goal register while torque is on, coasting while it is off.
    pub fn step(&mut self, dt: f64) {
        if dt <= 0.0 || !dt.is_finite() {
            return;
        }
        let torque = self.torque_on();
        self.model.set_torque(torque);
        if torque {
            let target = self.target_actual();
            self.model.set_goal(target);
        }
        let n = (dt / MAX_SUBSTEP_S).ceil().max(1.0);
        let h = dt / n;
        for _ in 0..n as u64 {
            self.model.step(h);
        }
        self.refresh();
    }

    /// Move the shaft by hand (a leader arm being moved, or gravity on a limp follower).
    pub fn move_by_hand(&mut self, actual: f64) {
        self.model.reset(actual);
        self.refresh();
    }

    /// Write the present registers from the model state.
    pub fn refresh(&mut self) {
        let reading = self.model.position();
        let present = self.present_from_actual(reading);
        self.set("Present_Position", present);
        let steps_per_s = self.model.velocity();
        let moving = (steps_per_s.abs() > 1.0) as i32;
        let load_pct = if self.torque_on() {
            self.model.load_pct()
        } else {
            0.0
        };
        match self.protocol {
            Protocol::Feetech => {
                // Present_Velocity in steps/s, Present_Load in 0.1 % of the maximum torque.
                self.set("Present_Velocity", steps_per_s.round() as i32);
                self.set("Present_Load", (load_pct * 10.0).round() as i32);
                self.set("Moving", moving);
                self.set("Status", self.forced_error as i32);
            }
            Protocol::Dynamixel => {
                let rpm = steps_per_s * 60.0 / STEPS_PER_TURN;
                self.set("Present_Velocity", (rpm / DXL_RPM_PER_UNIT).round() as i32);
                let ma = load_pct / 100.0 * DXL_FULL_LOAD_MA;
                self.set("Present_Current", ma.round() as i32);
                self.set("Moving", moving);
                self.set("Hardware_Error_Status", self.forced_error as i32);
            }
        }
    }

    /// The error byte of this servo's status packets.
    pub fn status_error(&self) -> u8 {
        match self.protocol {
            Protocol::Feetech => self.forced_error,
            Protocol::Dynamixel if self.forced_error != 0 => 0x80,
            Protocol::Dynamixel => 0,
        }
    }

    /// Bytes `addr..addr+len` of the memory (zero beyond the table).
    pub fn read(&self, addr: u16, len: u16) -> Vec<u8> {
        (addr as usize..addr as usize + len as usize)
            .map(|a| self.mem.get(a).copied().unwrap_or(0))
            .collect()
    }

    /// Apply a host write with the firmware's semantics.
    pub fn write(&mut self, addr: u16, data: &[u8]) -> WriteResult {
        let start = addr as usize;
        let end = start + data.len();
        if end > MEMORY {
            return WriteResult::AccessError;
        }
        if self.protocol == Protocol::Dynamixel {
            if start < 64 && self.torque_on() {
                return WriteResult::AccessError;
            }
            let read_only = self.table().iter().any(|r| {
                !r.access.writable()
                    && (r.addr as usize) < end
                    && start < (r.addr + r.size as u16) as usize
            });
            if read_only {
                return WriteResult::AccessError;
            }
        }
        let torque_addr = self.reg("Torque_Enable").addr as usize;
        let mut data = data.to_vec();
        // STS: Torque_Enable = 128 makes the current position read 2048 (writes Homing_Offset).
        if self.protocol == Protocol::Feetech
            && (start..end).contains(&torque_addr)
            && data[torque_addr - start] == 128
        {
            let offset = (self.actual().round() as i32 - 2048).clamp(-2047, 2047);
            self.set("Homing_Offset", offset);
            data[torque_addr - start] = 0;
        }
        // Read-only STS registers ignore writes.
        for (i, b) in data.iter().enumerate() {
            let a = start + i;
            let writable = self
                .table()
                .iter()
                .find(|r| (r.addr as usize) <= a && a < (r.addr + r.size as u16) as usize)
                .map(|r| r.access.writable())
                .unwrap_or(true);
            if writable {
                self.mem[a] = *b;
            }
        }
        self.refresh();
        WriteResult::Ok
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn goal_to_present_follows_the_sim_servo_model() {
        let mut servo = EmulatedServo::new(Protocol::Feetech, 1, default_dynamics());
        let mut reference = ServoModel::new(default_dynamics());
        reference.reset(2048.0);
        servo.write(40, &[1]); // Torque_Enable
        servo.write(42, &3000u16.to_le_bytes()); // Goal_Position
        reference.set_goal(3000.0);
        for _ in 0..50 {
            servo.step(0.002);
            reference.step(0.002);
            assert_eq!(
                servo.get("Present_Position"),
                reference.true_position().round() as i32
            );
        }
        // 0.1 s in: moving, speed- and acceleration-limited, not there yet.
        let p = servo.get("Present_Position");
        assert!(p > 2100 && p < 3000, "{p}");
        assert!(servo.get("Present_Velocity") > 0);
        servo.step(1.0);
        assert!((servo.get("Present_Position") - 3000).abs() <= 1);
        assert_eq!(servo.get("Moving"), 0);
    }

    #[test]
    fn long_gaps_are_integrated_stably_and_torque_off_holds_still() {
        let mut servo = EmulatedServo::new(Protocol::Dynamixel, 1, default_dynamics());
        servo.write(64, &[1]); // Torque_Enable
        servo.write(116, &1000i32.to_le_bytes()); // Goal_Position
        servo.step(1.0); // one long gap between packets: no overshoot, no blow-up
        assert!((servo.get("Present_Position") - 1000).abs() <= 1);
        servo.write(64, &[0]);
        servo.move_by_hand(1500.0);
        servo.step(0.2);
        assert_eq!(servo.get("Present_Position"), 1500);
        assert_eq!(servo.get("Present_Velocity"), 0);
    }
}
