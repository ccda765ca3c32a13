//! The X-series control table (XL430-W250, XL330-M288/M077) as data: addresses, sizes, access
//! and two's-complement registers, with the model numbers and baud-rate register values.

use crate::feetech::table::{Access, Register};

use Access::{EpromRead as ER, EpromReadWrite as EW, SramRead as SR, SramReadWrite as SW};

const fn reg(
    name: &'static str,
    addr: u16,
    size: u8,
    access: Access,
    signed: bool,
    default: i32,
) -> Register {
    Register {
        name,
        addr,
        size,
        access,
        // Dynamixel uses two's complement: the sign bit is the top bit of the field.
        sign_bit: if signed { Some(8 * size - 1) } else { None },
        default,
    }
}

/// X-series control table (servo_spec.md §3.6). Addresses below 64 are EEPROM (torque off only).
pub const X_SERIES: &[Register] = &[
    reg("Model_Number", 0, 2, ER, false, 1060),
    reg("Firmware_Version", 6, 1, ER, false, 46),
    reg("ID", 7, 1, EW, false, 1),
    reg("Baud_Rate", 8, 1, EW, false, 1),
    reg("Return_Delay_Time", 9, 1, EW, false, 250),
    reg("Drive_Mode", 10, 1, EW, false, 0),
    reg("Operating_Mode", 11, 1, EW, false, 3),
    reg("Homing_Offset", 20, 4, EW, true, 0),
    reg("Moving_Threshold", 24, 4, EW, false, 10),
    reg("Temperature_Limit", 31, 1, EW, false, 72),
    reg("Max_Voltage_Limit", 32, 2, EW, false, 140),
    reg("Min_Voltage_Limit", 34, 2, EW, false, 60),
    reg("PWM_Limit", 36, 2, EW, false, 885),
    reg("Current_Limit", 38, 2, EW, false, 1750),
    reg("Acceleration_Limit", 40, 4, EW, false, 32767),
    reg("Velocity_Limit", 44, 4, EW, false, 265),
    reg("Max_Position_Limit", 48, 4, EW, false, 4095),
    reg("Min_Position_Limit", 52, 4, EW, false, 0),
    reg("Shutdown", 63, 1, EW, false, 52),
    reg("Torque_Enable", 64, 1, SW, false, 0),
    reg("LED", 65, 1, SW, false, 0),
    reg("Status_Return_Level", 68, 1, SW, false, 2),
    reg("Registered_Instruction", 69, 1, SR, false, 0),
    reg("Hardware_Error_Status", 70, 1, SR, false, 0),
    reg("Velocity_I_Gain", 76, 2, SW, false, 1000),
    reg("Velocity_P_Gain", 78, 2, SW, false, 100),
    reg("Position_D_Gain", 80, 2, SW, false, 0),
    reg("Position_I_Gain", 82, 2, SW, false, 0),
    reg("Position_P_Gain", 84, 2, SW, false, 640),
    reg("Feedforward_2nd_Gain", 88, 2, SW, false, 0),
    reg("Feedforward_1st_Gain", 90, 2, SW, false, 0),
    reg("Bus_Watchdog", 98, 1, SW, false, 0),
    reg("Goal_PWM", 100, 2, SW, true, 885),
    reg("Goal_Current", 102, 2, SW, true, 0),
    reg("Goal_Velocity", 104, 4, SW, true, 0),
    reg("Profile_Acceleration", 108, 4, SW, false, 0),
    reg("Profile_Velocity", 112, 4, SW, false, 0),
    reg("Goal_Position", 116, 4, SW, true, 0),
    reg("Realtime_Tick", 120, 2, SR, false, 0),
    reg("Moving", 122, 1, SR, false, 0),
    reg("Moving_Status", 123, 1, SR, false, 0),
    reg("Present_PWM", 124, 2, SR, true, 0),
    reg("Present_Current", 126, 2, SR, true, 0),
    reg("Present_Velocity", 128, 4, SR, true, 0),
    reg("Present_Position", 132, 4, SR, true, 0),
    reg("Velocity_Trajectory", 136, 4, SR, true, 0),
    reg("Position_Trajectory", 140, 4, SR, true, 0),
    reg("Present_Input_Voltage", 144, 2, SR, false, 50),
    reg("Present_Temperature", 146, 1, SR, false, 28),
];

/// Model numbers of the Koch servos.
pub const XL330_M077: u16 = 1190;
pub const XL330_M288: u16 = 1200;
pub const XL430_W250: u16 = 1060;

/// Baud_Rate register values.
pub const BAUD_RATES: [(u8, u32); 7] = [
    (0, 9600),
    (1, 57_600),
    (2, 115_200),
    (3, 1_000_000),
    (4, 2_000_000),
    (5, 3_000_000),
    (6, 4_000_000),
];

/// Operating modes.
pub const MODE_POSITION: u8 = 3;
pub const MODE_EXTENDED_POSITION: u8 = 4;
pub const MODE_CURRENT_POSITION: u8 = 5;

/// Named registers the drivers use.
pub mod regs {
    use super::{Register, X_SERIES};
    const fn at(i: usize) -> &'static Register {
        &X_SERIES[i]
    }
    pub const MODEL_NUMBER: &Register = at(0);
    pub const FIRMWARE_VERSION: &Register = at(1);
    pub const RETURN_DELAY_TIME: &Register = at(4);
    pub const DRIVE_MODE: &Register = at(5);
    pub const OPERATING_MODE: &Register = at(6);
    pub const HOMING_OFFSET: &Register = at(7);
    pub const MAX_POSITION_LIMIT: &Register = at(16);
    pub const MIN_POSITION_LIMIT: &Register = at(17);
    pub const TORQUE_ENABLE: &Register = at(19);
    pub const HARDWARE_ERROR_STATUS: &Register = at(23);
    pub const POSITION_D_GAIN: &Register = at(26);
    pub const POSITION_I_GAIN: &Register = at(27);
    pub const POSITION_P_GAIN: &Register = at(28);
    pub const GOAL_CURRENT: &Register = at(33);
    pub const GOAL_POSITION: &Register = at(37);
    pub const PRESENT_CURRENT: &Register = at(42);
    pub const PRESENT_VELOCITY: &Register = at(43);
    pub const PRESENT_POSITION: &Register = at(44);
    pub const PRESENT_INPUT_VOLTAGE: &Register = at(47);
    pub const PRESENT_TEMPERATURE: &Register = at(48);
}

/// Encode a two's-complement or unsigned value little-endian in `size` bytes.
pub fn encode(reg: &Register, v: i32) -> Option<Vec<u8>> {
    let size = reg.size as u32;
    let (lo, hi) = match (reg.sign_bit.is_some(), size) {
        (true, 4) => (i32::MIN as i64, i32::MAX as i64),
        (true, s) => (-(1i64 << (8 * s - 1)), (1i64 << (8 * s - 1)) - 1),
        (false, 4) => (0, u32::MAX as i64),
        (false, s) => (0, (1i64 << (8 * s)) - 1),
    };
    if (v as i64) < lo || (v as i64) > hi {
        return None;
    }
    Some(v.to_le_bytes()[..size as usize].to_vec())
}

/// Decode a register value from little-endian bytes (sign-extending signed registers).
pub fn decode(reg: &Register, b: &[u8]) -> Option<i32> {
    let b = b.get(..reg.size as usize)?;
    let mut raw = [0u8; 4];
    raw[..b.len()].copy_from_slice(b);
    let u = u32::from_le_bytes(raw);
    Some(match (reg.sign_bit, reg.size) {
        (Some(_), 1) => u as u8 as i8 as i32,
        (Some(_), 2) => u as u16 as i16 as i32,
        _ => u as i32,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn named_registers_and_layout() {
        for (r, name, addr) in [
            (regs::MODEL_NUMBER, "Model_Number", 0),
            (regs::FIRMWARE_VERSION, "Firmware_Version", 6),
            (regs::RETURN_DELAY_TIME, "Return_Delay_Time", 9),
            (regs::DRIVE_MODE, "Drive_Mode", 10),
            (regs::OPERATING_MODE, "Operating_Mode", 11),
            (regs::HOMING_OFFSET, "Homing_Offset", 20),
            (regs::MAX_POSITION_LIMIT, "Max_Position_Limit", 48),
            (regs::MIN_POSITION_LIMIT, "Min_Position_Limit", 52),
            (regs::TORQUE_ENABLE, "Torque_Enable", 64),
            (regs::HARDWARE_ERROR_STATUS, "Hardware_Error_Status", 70),
            (regs::POSITION_D_GAIN, "Position_D_Gain", 80),
            (regs::POSITION_I_GAIN, "Position_I_Gain", 82),
            (regs::POSITION_P_GAIN, "Position_P_Gain", 84),
            (regs::GOAL_CURRENT, "Goal_Current", 102),
            (regs::GOAL_POSITION, "Goal_Position", 116),
            (regs::PRESENT_CURRENT, "Present_Current", 126),
            (regs::PRESENT_VELOCITY, "Present_Velocity", 128),
            (regs::PRESENT_POSITION, "Present_Position", 132),
            (regs::PRESENT_INPUT_VOLTAGE, "Present_Input_Voltage", 144),
            (regs::PRESENT_TEMPERATURE, "Present_Temperature", 146),
        ] {
            assert_eq!((r.name, r.addr), (name, addr));
        }
        crate::feetech::table::assert_rows_do_not_overlap(X_SERIES);
    }

    #[test]
    fn twos_complement() {
        assert_eq!(
            encode(regs::HOMING_OFFSET, -1000),
            Some(vec![0x18, 0xFC, 0xFF, 0xFF])
        );
        assert_eq!(
            decode(regs::PRESENT_POSITION, &[0x9C, 0xFF, 0xFF, 0xFF]),
            Some(-100)
        );
        assert_eq!(decode(regs::PRESENT_CURRENT, &[0xFF, 0xFF]), Some(-1));
        assert_eq!(encode(regs::PRESENT_CURRENT, 40000), None);
        assert_eq!(encode(regs::TORQUE_ENABLE, -1), None);
        assert_eq!(decode(regs::MODEL_NUMBER, &[0x24, 0x04]), Some(1060));
    }
}
