//! Protocol 2.0 packets `FF FF FD 00 | ID | LEN_L LEN_H | INSTR | params | CRC_L CRC_H`:
//! builders (stuffing then CRC, as the C++ SDK does) and a parser that checks the CRC over the
//! bytes as received, unstuffs, and resynchronises on the next header.

use super::crc::crc16;
use super::stuffing::{stuff, unstuff};
use crate::frame::{locate, push_sync_write_items, Direction, Frame, Parse};

/// Packet header including the reserved byte.
pub const HEADER: [u8; 4] = [0xFF, 0xFF, 0xFD, 0x00];
/// Broadcast id.
pub const BROADCAST_ID: u8 = 0xFE;
/// Highest unicast id.
pub const MAX_ID: u8 = 252;
/// Status instruction byte.
pub const STATUS: u8 = 0x55;
/// Longest LEN field accepted.
pub const MAX_LEN: usize = 1024;

/// Status error byte: bit 7 is the hardware alert, bits 0–6 an error number.
pub const ERR_ALERT: u8 = 0x80;

/// Name of a status error number.
pub fn error_name(err: u8) -> &'static str {
    match err & 0x7F {
        0 => "none",
        1 => "result fail",
        2 => "instruction error",
        3 => "CRC error",
        4 => "data range error",
        5 => "data length error",
        6 => "data limit error",
        7 => "access error",
        _ => "unknown error",
    }
}

fn frame(id: u8, body: &[u8]) -> Option<Vec<u8>> {
    let stuffed = stuff(body);
    let len = stuffed.len() + 2;
    if len > MAX_LEN {
        return None;
    }
    let mut v = Vec::with_capacity(len + 7);
    v.extend_from_slice(&HEADER);
    v.push(id);
    v.extend_from_slice(&(len as u16).to_le_bytes());
    v.extend_from_slice(&stuffed);
    let crc = crc16(&v);
    v.extend_from_slice(&crc.to_le_bytes());
    Some(v)
}

/// An instruction packet. `None` if it would exceed the maximum length.
pub fn encode_instruction(id: u8, instr: u8, params: &[u8]) -> Option<Vec<u8>> {
    let mut body = Vec::with_capacity(params.len() + 1);
    body.push(instr);
    body.extend_from_slice(params);
    frame(id, &body)
}

/// A status packet with error byte `err` and data `params`.
pub fn encode_status(id: u8, err: u8, params: &[u8]) -> Option<Vec<u8>> {
    let mut body = Vec::with_capacity(params.len() + 2);
    body.push(STATUS);
    body.push(err);
    body.extend_from_slice(params);
    frame(id, &body)
}

/// READ parameters: `addr(2) len(2)`.
pub fn read_params(addr: u16, len: u16) -> Vec<u8> {
    let mut p = addr.to_le_bytes().to_vec();
    p.extend_from_slice(&len.to_le_bytes());
    p
}

/// WRITE parameters: `addr(2) data…`.
pub fn write_params(addr: u16, data: &[u8]) -> Vec<u8> {
    let mut p = addr.to_le_bytes().to_vec();
    p.extend_from_slice(data);
    p
}

/// SYNC_READ parameters: `addr(2) len(2) id1..idN`.
pub fn sync_read_params(addr: u16, len: u16, ids: &[u8]) -> Vec<u8> {
    let mut p = read_params(addr, len);
    p.extend_from_slice(ids);
    p
}

/// SYNC_WRITE parameters: `addr(2) len(2) [id data(len)]×N`; `None` if an item has the wrong size.
pub fn sync_write_params(addr: u16, len: u16, items: &[(u8, &[u8])]) -> Option<Vec<u8>> {
    push_sync_write_items(read_params(addr, len), len as usize, items)
}

/// Parse one packet at the start of `buf`. For a status packet the frame's `code` is the error
/// byte and `params` the data; for an instruction packet `code` is the instruction.
pub fn parse(buf: &[u8], dir: Direction) -> Parse {
    if let Err(p) = locate(buf, &HEADER) {
        return p;
    }
    if buf.len() < 7 {
        if buf.len() >= 5 && !id_ok(buf[4], dir) {
            return Parse::Skip(1);
        }
        return Parse::Incomplete;
    }
    let id = buf[4];
    let len = u16::from_le_bytes([buf[5], buf[6]]) as usize;
    let min_len = if dir == Direction::Status { 4 } else { 3 };
    if !id_ok(id, dir) || len < min_len || len > MAX_LEN {
        return Parse::Skip(1);
    }
    if buf.len() >= 8 {
        let is_status = buf[7] == STATUS;
        if is_status != (dir == Direction::Status) {
            return Parse::Skip(1);
        }
    }
    let total = len + 7;
    if buf.len() < total {
        return Parse::Incomplete;
    }
    let crc = u16::from_le_bytes([buf[total - 2], buf[total - 1]]);
    if crc16(&buf[..total - 2]) != crc {
        return Parse::BadChecksum { id, skip: 1 };
    }
    let Some(body) = unstuff(&buf[7..total - 2]) else {
        return Parse::Skip(1);
    };
    let (code, params) = match dir {
        Direction::Status => (body[1], body[2..].to_vec()),
        Direction::Instruction => (body[0], body[1..].to_vec()),
    };
    Parse::Frame {
        frame: Frame { id, code, params },
        len: total,
    }
}

fn id_ok(id: u8, dir: Direction) -> bool {
    match dir {
        Direction::Status => id <= MAX_ID,
        Direction::Instruction => id <= MAX_ID || id == BROADCAST_ID,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).expect("test hex"))
            .collect()
    }

    fn parsed(bytes: &[u8], dir: Direction) -> Frame {
        match parse(bytes, dir) {
            Parse::Frame { frame, len } => {
                assert_eq!(len, bytes.len());
                frame
            }
            other => panic!("expected a frame, got {other:?}"),
        }
    }

    fn instr(id: u8, code: u8, params: &[u8], vector: &str) {
        let want = hex(vector);
        assert_eq!(
            encode_instruction(id, code, params).unwrap(),
            want,
            "encode {vector}"
        );
        let f = parsed(&want, Direction::Instruction);
        assert_eq!(
            (f.id, f.code, f.params.as_slice()),
            (id, code, params),
            "decode {vector}"
        );
    }

    fn status(id: u8, err: u8, params: &[u8], vector: &str) {
        let want = hex(vector);
        assert_eq!(
            encode_status(id, err, params).unwrap(),
            want,
            "encode {vector}"
        );
        let f = parsed(&want, Direction::Status);
        assert_eq!(
            (f.id, f.code, f.params.as_slice()),
            (id, err, params),
            "decode {vector}"
        );
    }

    #[test]
    fn d1_to_d3_ping() {
        instr(1, 0x01, &[], "FF FF FD 00 01 03 00 01 19 4E");
        instr(0xFE, 0x01, &[], "FF FF FD 00 FE 03 00 01 31 42");
        status(
            1,
            0,
            &[0x24, 0x04, 0x2E],
            "FF FF FD 00 01 07 00 55 00 24 04 2E FE DF",
        );
    }

    #[test]
    fn d4_to_d9_writes() {
        instr(
            1,
            0x03,
            &write_params(64, &[1]),
            "FF FF FD 00 01 06 00 03 40 00 01 DB 66",
        );
        instr(
            1,
            0x03,
            &write_params(64, &[0]),
            "FF FF FD 00 01 06 00 03 40 00 00 DE E6",
        );
        instr(
            1,
            0x03,
            &write_params(116, &512i32.to_le_bytes()),
            "FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89",
        );
        instr(
            1,
            0x03,
            &write_params(116, &2048i32.to_le_bytes()),
            "FF FF FD 00 01 09 00 03 74 00 00 08 00 00 42 89",
        );
        status(1, 0, &[], "FF FF FD 00 01 04 00 55 00 A1 0C");
        instr(
            1,
            0x03,
            &write_params(11, &[4]),
            "FF FF FD 00 01 06 00 03 0B 00 04 59 63",
        );
        instr(
            1,
            0x03,
            &write_params(9, &[0]),
            "FF FF FD 00 01 06 00 03 09 00 00 69 63",
        );
        instr(
            3,
            0x03,
            &write_params(10, &[1]),
            "FF FF FD 00 03 06 00 03 0A 00 01 73 61",
        );
        instr(
            1,
            0x03,
            &write_params(20, &(-1000i32).to_le_bytes()),
            "FF FF FD 00 01 09 00 03 14 00 18 FC FF FF BF E5",
        );
    }

    #[test]
    fn d10_d11_read() {
        instr(
            1,
            0x02,
            &read_params(132, 4),
            "FF FF FD 00 01 07 00 02 84 00 04 00 1D 15",
        );
        status(
            1,
            0,
            &166i32.to_le_bytes(),
            "FF FF FD 00 01 08 00 55 00 A6 00 00 00 8C C0",
        );
        status(
            1,
            0,
            &2048i32.to_le_bytes(),
            "FF FF FD 00 01 08 00 55 00 00 08 00 00 1C 38",
        );
    }

    #[test]
    fn d12_to_d14_sync_read() {
        instr(
            0xFE,
            0x82,
            &sync_read_params(132, 4, &[1, 2]),
            "FF FF FD 00 FE 09 00 82 84 00 04 00 01 02 CE FA",
        );
        instr(
            0xFE,
            0x82,
            &sync_read_params(132, 4, &[1, 2, 3, 4, 5, 6]),
            "FF FF FD 00 FE 0D 00 82 84 00 04 00 01 02 03 04 05 06 B2 9B",
        );
        let replies = [
            (1u8, 2048i32, "FF FF FD 00 01 08 00 55 00 00 08 00 00 1C 38"),
            (2, 1024, "FF FF FD 00 02 08 00 55 00 00 04 00 00 4C 32"),
            (3, 3072, "FF FF FD 00 03 08 00 55 00 00 0C 00 00 8C 34"),
            (4, 2047, "FF FF FD 00 04 08 00 55 00 FF 07 00 00 18 2B"),
            (5, 4095, "FF FF FD 00 05 08 00 55 00 FF 0F 00 00 D8 2D"),
            (6, -100, "FF FF FD 00 06 08 00 55 00 9C FF FF FF A4 97"),
        ];
        let mut stream = Vec::new();
        for (id, v, hexs) in replies {
            status(id, 0, &v.to_le_bytes(), hexs);
            stream.extend(hex(hexs));
        }
        let mut at = 0;
        let mut got = Vec::new();
        while let Parse::Frame { frame, len } = parse(&stream[at..], Direction::Status) {
            got.push((
                frame.id,
                i32::from_le_bytes(frame.params[..4].try_into().unwrap()),
            ));
            at += len;
        }
        assert_eq!(at, stream.len());
        assert_eq!(
            got,
            replies.iter().map(|(i, v, _)| (*i, *v)).collect::<Vec<_>>()
        );
    }

    #[test]
    fn d15_d16_sync_write() {
        let a = 150i32.to_le_bytes();
        let b = 170i32.to_le_bytes();
        instr(
            0xFE,
            0x83,
            &sync_write_params(116, 4, &[(1, &a), (2, &b)]).unwrap(),
            "FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87",
        );
        let data: Vec<[u8; 4]> = [2048i32, 1024, 3072, 2047, 0, 4095]
            .iter()
            .map(|v| v.to_le_bytes())
            .collect();
        let items: Vec<(u8, &[u8])> = (1..=6u8).zip(data.iter().map(|d| &d[..])).collect();
        instr(
            0xFE,
            0x83,
            &sync_write_params(116, 4, &items).unwrap(),
            "FF FF FD 00 FE 25 00 83 74 00 04 00 01 00 08 00 00 02 00 04 00 00 03 00 0C 00 00 04 FF 07 00 00 05 00 00 00 00 06 FF 0F 00 00 7D 70",
        );
    }

    #[test]
    fn d17_alert_status() {
        status(1, 0x80, &[], "FF FF FD 00 01 04 00 55 80 A2 8F");
        assert_eq!(error_name(0x83), "CRC error");
    }

    #[test]
    fn d18_stuffing_both_ways() {
        instr(
            1,
            0x03,
            &write_params(116, &[0xFF, 0xFF, 0xFD, 0x00]),
            "FF FF FD 00 01 0A 00 03 74 00 FF FF FD FD 00 21 E7",
        );
        // The unstuffed form Python dynamixel-sdk emits has a valid CRC but contains a header
        // pattern in its body: a conforming receiver rejects it (no stuffing FD after FF FF FD).
        let d18b = hex("FF FF FD 00 01 09 00 03 74 00 FF FF FD 00 C9 07");
        assert!(!matches!(
            parse(&d18b, Direction::Instruction),
            Parse::Frame { .. }
        ));
        // Status data with a header pattern is stuffed and recovered.
        let data = [0xFF, 0xFF, 0xFD, 0x01];
        let bytes = encode_status(2, 0, &data).unwrap();
        assert_eq!(parsed(&bytes, Direction::Status).params, data);
    }

    #[test]
    fn parser_resyncs_and_waits() {
        let good = hex("FF FF FD 00 01 04 00 55 00 A1 0C");
        for cut in 0..good.len() {
            assert_eq!(
                parse(&good[..cut], Direction::Status),
                Parse::Incomplete,
                "cut {cut}"
            );
        }
        let mut bad = good.clone();
        bad[9] ^= 1;
        assert_eq!(
            parse(&bad, Direction::Status),
            Parse::BadChecksum { id: 1, skip: 1 }
        );
        let mut stream = hex("00 FF FF FD 00 FF");
        stream.extend(bad);
        stream.extend(&good);
        let mut at = 0;
        let mut frames = 0;
        while at < stream.len() {
            match parse(&stream[at..], Direction::Status) {
                Parse::Frame { len, .. } => {
                    frames += 1;
                    at += len;
                }
                Parse::BadChecksum { skip, .. } | Parse::Skip(skip) => at += skip,
                Parse::Incomplete => break,
            }
        }
        assert_eq!((frames, at), (1, stream.len()));
        // An instruction where a status is expected is not a frame.
        assert_eq!(
            parse(&hex("FF FF FD 00 01 03 00 01 19 4E"), Direction::Status),
            Parse::Skip(1)
        );
    }

    proptest::proptest! {
        #[test]
        fn parser_never_panics(bytes in proptest::collection::vec(proptest::sample::select(vec![0x00u8, 0x01, 0x03, 0x04, 0x55, 0xFD, 0xFF]), 0..300)) {
            for dir in [Direction::Status, Direction::Instruction] {
                let mut at = 0;
                while at < bytes.len() {
                    match parse(&bytes[at..], dir) {
                        Parse::Frame { len, .. } => at += len,
                        Parse::BadChecksum { skip, .. } | Parse::Skip(skip) => { proptest::prop_assert!(skip > 0); at += skip }
                        Parse::Incomplete => break,
                    }
                }
            }
        }

        #[test]
        fn status_roundtrip(id in 0u8..=252, err in proptest::num::u8::ANY, params in proptest::collection::vec(proptest::sample::select(vec![0x00u8, 0xFD, 0xFF, 0x12]), 0..40)) {
            let bytes = encode_status(id, err, &params).unwrap();
            proptest::prop_assert_eq!(parse(&bytes, Direction::Status), Parse::Frame { frame: Frame { id, code: err, params }, len: bytes.len() });
        }
    }
}
