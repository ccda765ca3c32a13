//! The two servo protocols behind one enum, so the serial bus and the emulator share one
//! transaction engine: instruction codes, parameter layouts, framing and status parsing.

use crate::dynamixel::packet as dxl;
use crate::feetech::packet as ft;
use crate::frame::{Direction, Parse};

/// A servo-bus protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Protocol {
    /// Feetech SCS/STS (SO-100 / SO-101), little-endian STS registers.
    Feetech,
    /// Dynamixel Protocol 2.0 (Koch).
    Dynamixel,
}

/// The instructions pact sends, with their codes, which are the same in both protocols
/// (Feetech kept Dynamixel 1.0's). Codes only one protocol defines (Dynamixel's REBOOT, BULK_READ,
/// …; Feetech's RESET) are never sent; the emulator answers them as unknown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Op {
    Ping = 0x01,
    Read = 0x02,
    Write = 0x03,
    RegWrite = 0x04,
    Action = 0x05,
    SyncRead = 0x82,
    SyncWrite = 0x83,
}

impl Op {
    const ALL: [Op; 7] = [
        Op::Ping,
        Op::Read,
        Op::Write,
        Op::RegWrite,
        Op::Action,
        Op::SyncRead,
        Op::SyncWrite,
    ];

    /// The instruction with this code, or `None` for a code pact does not implement.
    pub fn from_code(code: u8) -> Option<Op> {
        Op::ALL.into_iter().find(|op| *op as u8 == code)
    }
}

/// Broadcast id of both protocols.
pub const BROADCAST_ID: u8 = 0xFE;

impl Protocol {
    pub fn name(self) -> &'static str {
        match self {
            Protocol::Feetech => "feetech",
            Protocol::Dynamixel => "dynamixel",
        }
    }

    /// Build an instruction packet; `None` if it does not fit a packet.
    pub fn instruction(self, id: u8, op: Op, params: &[u8]) -> Option<Vec<u8>> {
        match self {
            Protocol::Feetech => ft::encode(id, op as u8, params),
            Protocol::Dynamixel => dxl::encode_instruction(id, op as u8, params),
        }
    }

    /// Build a status packet (the emulator's replies).
    pub fn status(self, id: u8, error: u8, data: &[u8]) -> Option<Vec<u8>> {
        match self {
            Protocol::Feetech => ft::encode(id, error, data),
            Protocol::Dynamixel => dxl::encode_status(id, error, data),
        }
    }

    /// Parse one packet travelling in `dir` at the start of `buf`.
    pub fn parse(self, buf: &[u8], dir: Direction) -> Parse {
        match self {
            Protocol::Feetech => ft::parse(buf, dir),
            Protocol::Dynamixel => dxl::parse(buf, dir),
        }
    }

    /// Parameters of READ for `len` bytes at `addr`.
    pub fn read_params(self, addr: u16, len: u16) -> Vec<u8> {
        match self {
            Protocol::Feetech => vec![addr as u8, len as u8],
            Protocol::Dynamixel => dxl::read_params(addr, len),
        }
    }

    /// Parameters of WRITE.
    pub fn write_params(self, addr: u16, data: &[u8]) -> Vec<u8> {
        match self {
            Protocol::Feetech => {
                let mut p = vec![addr as u8];
                p.extend_from_slice(data);
                p
            }
            Protocol::Dynamixel => dxl::write_params(addr, data),
        }
    }

    /// Parameters of SYNC_READ.
    pub fn sync_read_params(self, addr: u16, len: u16, ids: &[u8]) -> Vec<u8> {
        let mut p = self.read_params(addr, len);
        p.extend_from_slice(ids);
        p
    }

    /// Parameters of SYNC_WRITE; `None` if an item's data is not `len` bytes.
    pub fn sync_write_params(self, addr: u16, len: u16, items: &[(u8, &[u8])]) -> Option<Vec<u8>> {
        let mut p = self.read_params(addr, len);
        for (id, data) in items {
            if data.len() != len as usize {
                return None;
            }
            p.push(*id);
            p.extend_from_slice(data);
        }
        Some(p)
    }

    /// Split READ / SYNC_READ parameters into `(addr, len, rest)`.
    pub fn split_addr_len(self, params: &[u8]) -> Option<(u16, u16, &[u8])> {
        match self {
            Protocol::Feetech => {
                let (a, rest) = params.split_first()?;
                let (l, rest) = rest.split_first()?;
                Some((*a as u16, *l as u16, rest))
            }
            Protocol::Dynamixel => {
                let a = u16::from_le_bytes([*params.first()?, *params.get(1)?]);
                let l = u16::from_le_bytes([*params.get(2)?, *params.get(3)?]);
                Some((a, l, &params[4..]))
            }
        }
    }

    /// Split WRITE parameters into `(addr, data)`.
    pub fn split_addr(self, params: &[u8]) -> Option<(u16, &[u8])> {
        match self {
            Protocol::Feetech => params.split_first().map(|(a, d)| (*a as u16, d)),
            Protocol::Dynamixel => {
                let a = u16::from_le_bytes([*params.first()?, *params.get(1)?]);
                Some((a, &params[2..]))
            }
        }
    }

    /// Bytes on the wire of a status packet carrying `n` data bytes (unstuffed).
    pub fn status_len(self, n: usize) -> usize {
        match self {
            Protocol::Feetech => 6 + n,
            Protocol::Dynamixel => 11 + n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_code_decodes_to_its_instruction_and_others_to_none() {
        let known: Vec<u8> = vec![0x01, 0x02, 0x03, 0x04, 0x05, 0x82, 0x83];
        for code in 0..=u8::MAX {
            match Op::from_code(code) {
                Some(op) => assert_eq!(op as u8, code),
                None => assert!(!known.contains(&code), "{code:#04x} must decode"),
            }
        }
        // Codes of only one protocol: Dynamixel REBOOT and BULK_READ, Feetech RESET.
        for code in [0x08, 0x92, 0x0A] {
            assert_eq!(Op::from_code(code), None);
        }
    }
}
