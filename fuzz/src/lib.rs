//! The packet parsers of `pact`, compiled from the main crate's source files with the same
//! module paths, for cargo-fuzz.
#![allow(dead_code)]

pub mod robot {
    #[path = "../../../src/robot/frame.rs"]
    pub mod frame;
    pub mod feetech {
        #[path = "../../../../src/robot/feetech/packet.rs"]
        pub mod packet;
        #[path = "../../../../src/robot/feetech/table.rs"]
        pub mod table;
    }
    pub mod dynamixel {
        #[path = "../../../../src/robot/dynamixel/crc.rs"]
        pub mod crc;
        #[path = "../../../../src/robot/dynamixel/packet.rs"]
        pub mod packet;
        #[path = "../../../../src/robot/dynamixel/stuffing.rs"]
        pub mod stuffing;
    }
}

use robot::frame::{Direction, Parse};

/// Walk a byte stream with `parse` in both directions, checking progress and that every
/// frame re-encodes to the bytes it was parsed from (via `encode`).
pub fn walk(
    data: &[u8],
    parse: fn(&[u8], Direction) -> Parse,
    encode: fn(&robot::frame::Frame, Direction) -> Option<Vec<u8>>,
) {
    for dir in [Direction::Status, Direction::Instruction] {
        let mut at = 0;
        while at < data.len() {
            match parse(&data[at..], dir) {
                Parse::Frame { frame, len } => {
                    assert!(len > 0 && at + len <= data.len());
                    let again = encode(&frame, dir).expect("a parsed frame re-encodes");
                    assert_eq!(again.as_slice(), &data[at..at + len]);
                    at += len;
                }
                Parse::BadChecksum { skip, .. } | Parse::Skip(skip) => {
                    assert!(skip > 0 && at + skip <= data.len());
                    at += skip;
                }
                Parse::Incomplete => break,
            }
        }
    }
}
