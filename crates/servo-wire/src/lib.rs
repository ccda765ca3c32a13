//! The servo buses' wire formats, free of I/O and dependencies: protocol-neutral frames and
//! parser outcomes (`frame`), the Feetech SCS/STS and Dynamixel 2.0 codecs and control tables,
//! and the `Protocol` enum the serial bus and the emulator share. Its own crate so the fuzz
//! targets (fuzz/) link the very code pact runs without building pact's heavy dependencies.

pub mod dynamixel;
pub mod feetech;
pub mod frame;
pub mod protocol;
