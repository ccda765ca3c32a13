//! Feetech SCS/STS serial protocol (STS3215 on the SO-100/SO-101 arms): packet codec with
//! checksum, instruction builders, the streaming frame parser and the STS3215 control table
//! with its byte order and sign-magnitude registers.

pub mod packet;
pub mod table;

pub use packet::{checksum, encode, parse, BROADCAST_ID, HEADER, MAX_PACKET_LEN};
pub use table::{ByteOrder, Register, STS3215};
