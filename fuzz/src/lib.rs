//! The byte-stream walk both fuzz targets run over pact's packet parsers (the `servo-wire`
//! crate, the same code pact links).

pub use servo_wire::frame::{Direction, Frame, Parse};

/// Walk a byte stream with `parse` in both directions, checking progress and that every
/// frame re-encodes to the bytes it was parsed from (via `encode`).
pub fn walk(
    data: &[u8],
    parse: fn(&[u8], Direction) -> Parse,
    encode: fn(&Frame, Direction) -> Option<Vec<u8>>,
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
