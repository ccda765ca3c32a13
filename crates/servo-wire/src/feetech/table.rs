//! The STS3215 control table as data (address, size, access, sign bit, factory value), the
//! byte order of multi-byte registers (STS/SMS little-endian, SCS big-endian) and the
//! sign-magnitude encoding the STS firmware uses for offsets, goals and present values.

/// Persistent (EPROM) or volatile (SRAM) storage, and whether the host may write it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    EpromRead,
    EpromReadWrite,
    SramReadWrite,
    SramRead,
}

impl Access {
    pub fn writable(self) -> bool {
        matches!(self, Access::EpromReadWrite | Access::SramReadWrite)
    }
    pub fn persistent(self) -> bool {
        matches!(self, Access::EpromRead | Access::EpromReadWrite)
    }
}

/// One register of a servo control table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Register {
    /// LeRobot's name for the register.
    pub name: &'static str,
    pub addr: u16,
    /// Size in bytes (1, 2 or 4).
    pub size: u8,
    pub access: Access,
    /// Sign-magnitude direction bit (STS), or `None` for unsigned registers.
    pub sign_bit: Option<u8>,
    /// Factory value the emulator powers up with.
    pub default: i32,
}

const fn reg(
    name: &'static str,
    addr: u16,
    size: u8,
    access: Access,
    sign_bit: Option<u8>,
    default: i32,
) -> Register {
    Register {
        name,
        addr,
        size,
        access,
        sign_bit,
        default,
    }
}

use Access::{EpromRead as ER, EpromReadWrite as EW, SramRead as SR, SramReadWrite as SW};

/// The STS3215 control table (servo_spec.md §1.7).
pub const STS3215: &[Register] = &[
    reg("Firmware_Major_Version", 0, 1, ER, None, 3),
    reg("Firmware_Minor_Version", 1, 1, ER, None, 6),
    reg("Model_Number", 3, 2, ER, None, 777),
    reg("ID", 5, 1, EW, None, 1),
    reg("Baud_Rate", 6, 1, EW, None, 0),
    reg("Return_Delay_Time", 7, 1, EW, None, 0),
    reg("Response_Status_Level", 8, 1, EW, None, 1),
    reg("Min_Position_Limit", 9, 2, EW, None, 0),
    reg("Max_Position_Limit", 11, 2, EW, None, 4095),
    reg("Max_Temperature_Limit", 13, 1, EW, None, 70),
    reg("Max_Voltage_Limit", 14, 1, EW, None, 80),
    reg("Min_Voltage_Limit", 15, 1, EW, None, 40),
    reg("Max_Torque_Limit", 16, 2, EW, None, 1000),
    reg("Phase", 18, 1, EW, None, 12),
    reg("Unloading_Condition", 19, 1, EW, None, 44),
    reg("LED_Alarm_Condition", 20, 1, EW, None, 47),
    reg("P_Coefficient", 21, 1, EW, None, 32),
    reg("D_Coefficient", 22, 1, EW, None, 32),
    reg("I_Coefficient", 23, 1, EW, None, 0),
    reg("Minimum_Startup_Force", 24, 2, EW, None, 16),
    reg("CW_Dead_Zone", 26, 1, EW, None, 1),
    reg("CCW_Dead_Zone", 27, 1, EW, None, 1),
    reg("Protection_Current", 28, 2, EW, None, 500),
    reg("Angular_Resolution", 30, 1, EW, None, 1),
    reg("Homing_Offset", 31, 2, EW, Some(11), 0),
    reg("Operating_Mode", 33, 1, EW, None, 0),
    reg("Protective_Torque", 34, 1, EW, None, 20),
    reg("Protection_Time", 35, 1, EW, None, 200),
    reg("Overload_Torque", 36, 1, EW, None, 80),
    reg(
        "Velocity_closed_loop_P_proportional_coefficient",
        37,
        1,
        EW,
        None,
        10,
    ),
    reg("Over_Current_Protection_Time", 38, 1, EW, None, 200),
    reg(
        "Velocity_closed_loop_I_integral_coefficient",
        39,
        1,
        EW,
        None,
        10,
    ),
    reg("Torque_Enable", 40, 1, SW, None, 0),
    reg("Acceleration", 41, 1, SW, None, 0),
    reg("Goal_Position", 42, 2, SW, Some(15), 0),
    reg("Goal_Time", 44, 2, SW, None, 0),
    reg("Goal_Velocity", 46, 2, SW, Some(15), 0),
    reg("Torque_Limit", 48, 2, SW, None, 1000),
    reg("Lock", 55, 1, SW, None, 0),
    reg("Present_Position", 56, 2, SR, Some(15), 0),
    reg("Present_Velocity", 58, 2, SR, Some(15), 0),
    reg("Present_Load", 60, 2, SR, Some(10), 0),
    reg("Present_Voltage", 62, 1, SR, None, 74),
    reg("Present_Temperature", 63, 1, SR, None, 28),
    reg("Status", 65, 1, SR, None, 0),
    reg("Moving", 66, 1, SR, None, 0),
    reg("Present_Current", 69, 2, SR, None, 0),
    reg("Goal_Position_2", 71, 2, SR, None, 0),
    reg("Moving_Velocity_Threshold", 80, 1, EW, None, 50),
    reg("DTs", 81, 1, EW, None, 0),
    reg("Velocity_Unit_factor", 82, 1, EW, None, 0),
    reg("Hts", 83, 1, EW, None, 0),
    reg("Maximum_Velocity_Limit", 84, 1, EW, None, 0),
    reg("Maximum_Acceleration", 85, 1, EW, None, 0),
    reg("Acceleration_Multiplier", 86, 1, EW, None, 0),
];

/// Model number the STS3215 reports at address 3.
pub const STS3215_MODEL: u16 = 777;
/// Steps per turn of the STS3215 encoder.
pub const STS3215_RESOLUTION: u32 = 4096;

/// Feetech baud-rate register values (the vendor's table, not LeRobot's 5–7).
pub const BAUD_RATES: [(u8, u32); 8] = [
    (0, 1_000_000),
    (1, 500_000),
    (2, 250_000),
    (3, 128_000),
    (4, 115_200),
    (5, 76_800),
    (6, 57_600),
    (7, 38_400),
];

/// Look a register up by name.
pub fn register(table: &'static [Register], name: &str) -> Option<&'static Register> {
    table.iter().find(|r| r.name == name)
}

/// Named registers the drivers use, so typos fail at compile time.
pub mod regs {
    use super::{Register, STS3215};
    const fn at(i: usize) -> &'static Register {
        &STS3215[i]
    }
    pub const MODEL_NUMBER: &Register = at(2);
    pub const FIRMWARE_MAJOR: &Register = at(0);
    pub const FIRMWARE_MINOR: &Register = at(1);
    pub const RETURN_DELAY_TIME: &Register = at(5);
    pub const MIN_POSITION_LIMIT: &Register = at(7);
    pub const MAX_POSITION_LIMIT: &Register = at(8);
    pub const MAX_TORQUE_LIMIT: &Register = at(12);
    pub const PHASE: &Register = at(13);
    pub const P_COEFFICIENT: &Register = at(16);
    pub const D_COEFFICIENT: &Register = at(17);
    pub const I_COEFFICIENT: &Register = at(18);
    pub const PROTECTION_CURRENT: &Register = at(22);
    pub const HOMING_OFFSET: &Register = at(24);
    pub const OPERATING_MODE: &Register = at(25);
    pub const OVERLOAD_TORQUE: &Register = at(28);
    pub const TORQUE_ENABLE: &Register = at(32);
    pub const ACCELERATION: &Register = at(33);
    pub const GOAL_POSITION: &Register = at(34);
    pub const LOCK: &Register = at(38);
    pub const PRESENT_POSITION: &Register = at(39);
    pub const PRESENT_VELOCITY: &Register = at(40);
    pub const PRESENT_LOAD: &Register = at(41);
    pub const PRESENT_VOLTAGE: &Register = at(42);
    pub const PRESENT_TEMPERATURE: &Register = at(43);
    pub const STATUS: &Register = at(44);
    pub const MOVING: &Register = at(45);
    pub const MAXIMUM_ACCELERATION: &Register = at(53);
}

/// Byte order of multi-byte registers: STS/SMS (LeRobot "protocol 0") little-endian, SCS big.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ByteOrder {
    Little,
    Big,
}

impl ByteOrder {
    pub fn encode_u16(self, v: u16) -> [u8; 2] {
        match self {
            ByteOrder::Little => v.to_le_bytes(),
            ByteOrder::Big => v.to_be_bytes(),
        }
    }
    /// A 4-byte value is the low word then the high word, each in this byte order.
    pub fn encode_u32(self, v: u32) -> [u8; 4] {
        let lo = self.encode_u16(v as u16);
        let hi = self.encode_u16((v >> 16) as u16);
        [lo[0], lo[1], hi[0], hi[1]]
    }
    pub fn decode_u16(self, b: &[u8]) -> Option<u16> {
        let a: [u8; 2] = b.get(..2)?.try_into().ok()?;
        Some(match self {
            ByteOrder::Little => u16::from_le_bytes(a),
            ByteOrder::Big => u16::from_be_bytes(a),
        })
    }
    pub fn decode_u32(self, b: &[u8]) -> Option<u32> {
        let lo = self.decode_u16(b.get(..2)?)? as u32;
        let hi = self.decode_u16(b.get(2..4)?)? as u32;
        Some(lo | hi << 16)
    }
    /// Encode an unsigned register value of `size` bytes.
    pub fn encode(self, v: u32, size: u8) -> Vec<u8> {
        match size {
            1 => vec![v as u8],
            2 => self.encode_u16(v as u16).to_vec(),
            _ => self.encode_u32(v).to_vec(),
        }
    }
    /// Decode an unsigned register value of `size` bytes.
    pub fn decode(self, b: &[u8], size: u8) -> Option<u32> {
        match size {
            1 => b.first().map(|&v| v as u32),
            2 => self.decode_u16(b).map(u32::from),
            _ => self.decode_u32(b),
        }
    }
}

/// `raw = (neg << bit) | |v|`; `None` when `|v|` does not fit in `bit` bits.
pub fn sign_magnitude_encode(v: i32, bit: u8) -> Option<u16> {
    let m = v.unsigned_abs();
    if bit > 15 || m >= 1 << bit {
        return None;
    }
    Some((((v < 0) as u32) << bit | m) as u16)
}

/// Inverse of [`sign_magnitude_encode`]; bits above `bit` are ignored.
pub fn sign_magnitude_decode(raw: u16, bit: u8) -> i32 {
    let bit = bit.min(15);
    let m = (raw as i32) & ((1 << bit) - 1);
    if (raw >> bit) & 1 == 1 {
        -m
    } else {
        m
    }
}

impl Register {
    /// Encode a signed value for this register (sign-magnitude where the register uses it).
    pub fn encode(&self, v: i32, order: ByteOrder) -> Option<Vec<u8>> {
        let raw = match self.sign_bit {
            Some(b) => sign_magnitude_encode(v, b)? as u32,
            None => {
                let max = if self.size >= 4 {
                    u32::MAX as i64
                } else {
                    (1i64 << (8 * self.size)) - 1
                };
                if (v as i64) < 0 || (v as i64) > max {
                    return None;
                }
                v as u32
            }
        };
        Some(order.encode(raw, self.size))
    }
    /// Decode this register's value from its bytes.
    pub fn decode(&self, b: &[u8], order: ByteOrder) -> Option<i32> {
        let raw = order.decode(b, self.size)?;
        Some(match self.sign_bit {
            Some(bit) => sign_magnitude_decode(raw as u16, bit),
            None => raw as i32,
        })
    }
}

/// Test check shared by both control tables: rows are sorted and do not overlap.
#[cfg(test)]
pub(crate) fn assert_rows_do_not_overlap(table: &[Register]) {
    for w in table.windows(2) {
        assert!(
            w[0].addr + w[0].size as u16 <= w[1].addr,
            "{} overlaps {}",
            w[0].name,
            w[1].name
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_order_vectors() {
        assert_eq!(ByteOrder::Little.encode_u16(0x1234), [0x34, 0x12]);
        assert_eq!(ByteOrder::Big.encode_u16(0x1234), [0x12, 0x34]);
        assert_eq!(
            ByteOrder::Little.encode_u32(0x12345678),
            [0x78, 0x56, 0x34, 0x12]
        );
        assert_eq!(
            ByteOrder::Big.encode_u32(0x12345678),
            [0x56, 0x78, 0x12, 0x34]
        );
        assert_eq!(
            ByteOrder::Big.decode_u32(&[0x56, 0x78, 0x12, 0x34]),
            Some(0x12345678)
        );
        assert_eq!(ByteOrder::Little.decode_u16(&[1]), None);
    }

    #[test]
    fn sign_magnitude_worked_values() {
        assert_eq!(sign_magnitude_encode(-1000, 11), Some(0x0BE8));
        assert_eq!(sign_magnitude_encode(-2047, 11), Some(0x0FFF));
        assert_eq!(sign_magnitude_encode(-1, 11), Some(0x0801));
        assert_eq!(sign_magnitude_encode(-100, 15), Some(0x8064));
        assert_eq!(
            sign_magnitude_encode(2048, 11),
            None,
            "half-turn homing overflow at raw 4095"
        );
        assert_eq!(sign_magnitude_decode(0x8005, 15), -5);
        assert_eq!(sign_magnitude_decode(0x07FF, 10), -1023);
        assert_eq!(sign_magnitude_decode(0x0800, 11), 0);
    }

    #[test]
    fn named_registers_point_at_the_right_rows() {
        for (r, name, addr) in [
            (regs::MODEL_NUMBER, "Model_Number", 3),
            (regs::HOMING_OFFSET, "Homing_Offset", 31),
            (regs::TORQUE_ENABLE, "Torque_Enable", 40),
            (regs::GOAL_POSITION, "Goal_Position", 42),
            (regs::LOCK, "Lock", 55),
            (regs::PRESENT_POSITION, "Present_Position", 56),
            (regs::PRESENT_LOAD, "Present_Load", 60),
            (regs::PRESENT_TEMPERATURE, "Present_Temperature", 63),
            (regs::STATUS, "Status", 65),
            (regs::MAXIMUM_ACCELERATION, "Maximum_Acceleration", 85),
            (regs::PHASE, "Phase", 18),
            (regs::OVERLOAD_TORQUE, "Overload_Torque", 36),
            (regs::PROTECTION_CURRENT, "Protection_Current", 28),
            (regs::MAX_TORQUE_LIMIT, "Max_Torque_Limit", 16),
            (regs::OPERATING_MODE, "Operating_Mode", 33),
            (regs::ACCELERATION, "Acceleration", 41),
            (regs::RETURN_DELAY_TIME, "Return_Delay_Time", 7),
            (regs::MIN_POSITION_LIMIT, "Min_Position_Limit", 9),
            (regs::MAX_POSITION_LIMIT, "Max_Position_Limit", 11),
            (regs::P_COEFFICIENT, "P_Coefficient", 21),
            (regs::D_COEFFICIENT, "D_Coefficient", 22),
            (regs::I_COEFFICIENT, "I_Coefficient", 23),
            (regs::FIRMWARE_MAJOR, "Firmware_Major_Version", 0),
            (regs::FIRMWARE_MINOR, "Firmware_Minor_Version", 1),
            (regs::PRESENT_VELOCITY, "Present_Velocity", 58),
            (regs::PRESENT_VOLTAGE, "Present_Voltage", 62),
            (regs::MOVING, "Moving", 66),
        ] {
            assert_eq!((r.name, r.addr), (name, addr));
        }
        assert_rows_do_not_overlap(STS3215);
    }

    #[test]
    fn register_encode_decode() {
        let r = regs::HOMING_OFFSET;
        assert_eq!(r.encode(-1000, ByteOrder::Little), Some(vec![0xE8, 0x0B]));
        assert_eq!(r.decode(&[0xE8, 0x0B], ByteOrder::Little), Some(-1000));
        assert_eq!(r.encode(2048, ByteOrder::Little), None);
        assert_eq!(regs::TORQUE_ENABLE.encode(256, ByteOrder::Little), None);
        assert_eq!(
            regs::MODEL_NUMBER.decode(&[0x09, 0x03], ByteOrder::Little),
            Some(777)
        );
    }
}
