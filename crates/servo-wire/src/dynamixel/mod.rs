//! Dynamixel Protocol 2.0 (Koch arms on XL430 / XL330): CRC-16, byte stuffing, the packet codec
//! and streaming parser, and the X-series control table.

pub mod crc;
pub mod packet;
pub mod stuffing;
pub mod table;

pub use crc::crc16;
pub use packet::{encode_instruction, encode_status, parse, BROADCAST_ID, HEADER};
