//! Servo status error bytes of both vendors mapped onto the one set of bits the console shows.

use crate::robot::protocol::Protocol;
use crate::robot::ServoErrorBits;

/// Map a status error byte onto [`ServoErrorBits`].
pub fn unified_error_bits(protocol: Protocol, error: u8) -> u8 {
    match protocol {
        // Feetech: voltage 0x01, angle 0x02, overheat 0x04, over-current 0x08, overload 0x20.
        Protocol::Feetech => {
            let mut b = error
                & (ServoErrorBits::VOLTAGE
                    | ServoErrorBits::ANGLE
                    | ServoErrorBits::OVERHEAT
                    | ServoErrorBits::OVERLOAD);
            if error & 0x08 != 0 {
                b |= ServoErrorBits::OVERLOAD;
            }
            b
        }
        Protocol::Dynamixel => match error & 0x7F {
            0 => 0,
            2 => ServoErrorBits::INSTRUCTION,
            3 => ServoErrorBits::CHECKSUM,
            4 | 6 => ServoErrorBits::RANGE,
            _ => ServoErrorBits::INSTRUCTION,
        },
    }
}

/// Map Dynamixel Hardware_Error_Status bits onto [`ServoErrorBits`].
pub fn dynamixel_hardware_bits(hw: u8) -> u8 {
    let mut b = 0;
    if hw & 0x01 != 0 {
        b |= ServoErrorBits::VOLTAGE;
    }
    if hw & 0x04 != 0 {
        b |= ServoErrorBits::OVERHEAT;
    }
    if hw & 0x08 != 0 {
        b |= ServoErrorBits::ANGLE;
    }
    if hw & 0x30 != 0 {
        b |= ServoErrorBits::OVERLOAD;
    }
    b
}
