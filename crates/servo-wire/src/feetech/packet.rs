//! Feetech packet layout `FF FF | ID | LEN | INSTR/ERROR | params | CHK`, the checksum, the
//! instruction builders and a parser that resynchronises on the next `FF FF` header.

use crate::frame::{locate, push_sync_write_items, Direction, Frame, Parse};

/// Packet header.
pub const HEADER: [u8; 2] = [0xFF, 0xFF];
/// Broadcast id: every servo executes, only PING and SYNC_READ are answered.
pub const BROADCAST_ID: u8 = 0xFE;
/// Largest packet the vendor SDK sends or accepts.
pub const MAX_PACKET_LEN: usize = 250;

/// `~(sum of bytes) & 0xFF` over everything after the header except the checksum itself.
pub fn checksum(body_from_id: &[u8]) -> u8 {
    !body_from_id.iter().fold(0u8, |a, &b| a.wrapping_add(b))
}

/// Encode a packet (instruction or status: `code` is the instruction or the error byte).
/// Returns `None` when the packet would exceed [`MAX_PACKET_LEN`].
pub fn encode(id: u8, code: u8, params: &[u8]) -> Option<Vec<u8>> {
    let total = params.len() + 6;
    if total > MAX_PACKET_LEN {
        return None;
    }
    let mut v = Vec::with_capacity(total);
    v.extend_from_slice(&HEADER);
    v.push(id);
    v.push((params.len() + 2) as u8);
    v.push(code);
    v.extend_from_slice(params);
    let c = checksum(&v[2..]);
    v.push(c);
    Some(v)
}

/// Parameters of READ: `addr, n`.
pub fn read_params(addr: u8, len: u8) -> [u8; 2] {
    [addr, len]
}

/// Parameters of SYNC_READ: `addr, n, id1..idN`.
pub fn sync_read_params(addr: u8, len: u8, ids: &[u8]) -> Vec<u8> {
    let mut p = vec![addr, len];
    p.extend_from_slice(ids);
    p
}

/// Parameters of SYNC_WRITE: `addr, n, [id, d0..d(n-1)]×N`. Every item must be `n` bytes.
pub fn sync_write_params(addr: u8, len: u8, items: &[(u8, &[u8])]) -> Option<Vec<u8>> {
    push_sync_write_items(vec![addr, len], len as usize, items)
}

/// Parse one frame at the start of `buf`, following the vendor SDK's receive rules: scan for
/// `FF FF`, reject (drop one byte) on an impossible id, length or error byte, wait for the whole
/// frame, verify the checksum.
pub fn parse(buf: &[u8], dir: Direction) -> Parse {
    if let Err(p) = locate(buf, &HEADER) {
        return p;
    }
    if buf.len() < 5 {
        // Validate what we have so garbage is dropped early.
        if buf.len() >= 3 && !id_ok(buf[2], dir) {
            return Parse::Skip(1);
        }
        if buf.len() >= 4 && !len_ok(buf[3]) {
            return Parse::Skip(1);
        }
        return Parse::Incomplete;
    }
    let (id, len, code) = (buf[2], buf[3], buf[4]);
    if !id_ok(id, dir) || !len_ok(len) || (dir == Direction::Status && code > 0x7F) {
        return Parse::Skip(1);
    }
    let total = len as usize + 4;
    if buf.len() < total {
        return Parse::Incomplete;
    }
    if checksum(&buf[2..total - 1]) != buf[total - 1] {
        return Parse::BadChecksum { id, skip: 1 };
    }
    Parse::Frame {
        frame: Frame {
            id,
            code,
            params: buf[5..total - 1].to_vec(),
        },
        len: total,
    }
}

fn id_ok(id: u8, dir: Direction) -> bool {
    match dir {
        Direction::Status => id <= 0xFD,
        Direction::Instruction => id <= BROADCAST_ID,
    }
}

fn len_ok(len: u8) -> bool {
    (2..=(MAX_PACKET_LEN - 4) as u8).contains(&len)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::feetech::table::{sign_magnitude_decode, sign_magnitude_encode, ByteOrder};

    fn hex(s: &str) -> Vec<u8> {
        s.split_whitespace()
            .map(|b| u8::from_str_radix(b, 16).expect("test hex"))
            .collect()
    }

    fn status(bytes: &[u8]) -> Frame {
        match parse(bytes, Direction::Status) {
            Parse::Frame { frame, len } => {
                assert_eq!(len, bytes.len());
                frame
            }
            other => panic!("expected a frame, got {other:?}"),
        }
    }

    fn instr(bytes: &[u8]) -> Frame {
        match parse(bytes, Direction::Instruction) {
            Parse::Frame { frame, len } => {
                assert_eq!(len, bytes.len());
                frame
            }
            other => panic!("expected a frame, got {other:?}"),
        }
    }

    /// Encode `(id, code, params)`, compare with the vector, and decode it back.
    fn roundtrip(id: u8, code: u8, params: &[u8], vector: &str, dir: Direction) {
        let want = hex(vector);
        assert_eq!(encode(id, code, params).unwrap(), want, "encode {vector}");
        let f = if dir == Direction::Status {
            status(&want)
        } else {
            instr(&want)
        };
        assert_eq!((f.id, f.code, f.params.as_slice()), (id, code, params));
    }

    const I: Direction = Direction::Instruction;
    const S: Direction = Direction::Status;

    #[test]
    fn f1_to_f3_ping() {
        roundtrip(1, 0x01, &[], "FF FF 01 02 01 FB", I);
        roundtrip(1, 0x00, &[], "FF FF 01 02 00 FC", S);
        roundtrip(0xFE, 0x01, &[], "FF FF FE 02 01 FE", I);
    }

    #[test]
    fn f4_to_f8_reads() {
        roundtrip(1, 0x02, &read_params(3, 2), "FF FF 01 04 02 03 02 F3", I);
        roundtrip(1, 0x00, &777u16.to_le_bytes(), "FF FF 01 04 00 09 03 EE", S);
        roundtrip(1, 0x02, &read_params(0x38, 2), "FF FF 01 04 02 38 02 BE", I);
        roundtrip(
            1,
            0x00,
            &2048u16.to_le_bytes(),
            "FF FF 01 04 00 00 08 F2",
            S,
        );
        let f8 = status(&hex("FF FF 01 04 00 05 80 75"));
        let raw = ByteOrder::Little.decode_u16(&f8.params).unwrap();
        assert_eq!(raw, 0x8005);
        assert_eq!(sign_magnitude_decode(raw, 15), -5);
        roundtrip(1, 0x00, &[0x05, 0x80], "FF FF 01 04 00 05 80 75", S);
    }

    #[test]
    fn f9_to_f24_writes() {
        roundtrip(
            1,
            0x03,
            &[0x2A, 0x00, 0x08],
            "FF FF 01 05 03 2A 00 08 C4",
            I,
        );
        roundtrip(1, 0x00, &[], "FF FF 01 02 00 FC", S);
        roundtrip(1, 0x03, &[0x28, 1], "FF FF 01 04 03 28 01 CE", I);
        roundtrip(1, 0x03, &[0x28, 0], "FF FF 01 04 03 28 00 CF", I);
        roundtrip(1, 0x03, &[0x37, 0], "FF FF 01 04 03 37 00 C0", I);
        roundtrip(1, 0x03, &[0x37, 1], "FF FF 01 04 03 37 01 BF", I);
        roundtrip(1, 0x03, &[0x07, 0], "FF FF 01 04 03 07 00 F0", I);
        let off = sign_magnitude_encode(-1000, 11).unwrap();
        assert_eq!(off, 0x0BE8);
        let mut p = vec![0x1F];
        p.extend_from_slice(&off.to_le_bytes());
        roundtrip(1, 0x03, &p, "FF FF 01 05 03 1F E8 0B E4", I);
        let vel = sign_magnitude_encode(-100, 15).unwrap();
        assert_eq!(vel, 0x8064);
        let mut p = vec![0x2E];
        p.extend_from_slice(&vel.to_le_bytes());
        roundtrip(1, 0x03, &p, "FF FF 01 05 03 2E 64 80 E4", I);
        roundtrip(
            1,
            0x03,
            &[0x09, 0x6A, 0x03],
            "FF FF 01 05 03 09 6A 03 80",
            I,
        );
        roundtrip(
            1,
            0x03,
            &[0x0B, 0xA3, 0x0B],
            "FF FF 01 05 03 0B A3 0B 3D",
            I,
        );
        roundtrip(1, 0x03, &[0x15, 16], "FF FF 01 04 03 15 10 D2", I);
        roundtrip(1, 0x03, &[0x16, 32], "FF FF 01 04 03 16 20 C1", I);
        roundtrip(1, 0x03, &[0x17, 0], "FF FF 01 04 03 17 00 E0", I);
        roundtrip(1, 0x03, &[0x29, 254], "FF FF 01 04 03 29 FE D0", I);
        roundtrip(1, 0x03, &[0x55, 254], "FF FF 01 04 03 55 FE A4", I);
        roundtrip(1, 0x03, &[0x21, 0], "FF FF 01 04 03 21 00 D6", I);
        roundtrip(1, 0x02, &read_params(18, 1), "FF FF 01 04 02 12 01 E5", I);
        roundtrip(1, 0x02, &read_params(0, 1), "FF FF 01 04 02 00 01 F7", I);
        roundtrip(1, 0x02, &read_params(1, 1), "FF FF 01 04 02 01 01 F6", I);
        roundtrip(1, 0x03, &[0x05, 6], "FF FF 01 04 03 05 06 EC", I);
        roundtrip(6, 0x03, &[0x06, 0], "FF FF 06 04 03 06 00 EC", I);
    }

    #[test]
    fn f25_f26_reg_write_action() {
        roundtrip(
            1,
            0x04,
            &[0x2A, 0x00, 0x04],
            "FF FF 01 05 04 2A 00 04 C7",
            I,
        );
        roundtrip(0xFE, 0x05, &[], "FF FF FE 02 05 FA", I);
    }

    #[test]
    fn f27_to_f29_sync_write() {
        let goals: [u16; 6] = [2048, 1024, 3072, 2047, 0, 4095];
        let data: Vec<[u8; 2]> = goals.iter().map(|g| g.to_le_bytes()).collect();
        let items: Vec<(u8, &[u8])> = (1..=6u8).zip(data.iter().map(|d| &d[..])).collect();
        let p = sync_write_params(0x2A, 2, &items).unwrap();
        roundtrip(
            0xFE,
            0x83,
            &p,
            "FF FF FE 16 83 2A 02 01 00 08 02 00 04 03 00 0C 04 FF 07 05 00 00 06 FF 0F FB",
            I,
        );
        let same = [0x00u8, 0x08];
        let items: Vec<(u8, &[u8])> = (1..=6u8).map(|id| (id, &same[..])).collect();
        let p = sync_write_params(0x2A, 2, &items).unwrap();
        roundtrip(
            0xFE,
            0x83,
            &p,
            "FF FF FE 16 83 2A 02 01 00 08 02 00 08 03 00 08 04 00 08 05 00 08 06 00 08 F7",
            I,
        );
        let off = [0u8];
        let items: Vec<(u8, &[u8])> = (1..=6u8).map(|id| (id, &off[..])).collect();
        let p = sync_write_params(0x28, 1, &items).unwrap();
        roundtrip(
            0xFE,
            0x83,
            &p,
            "FF FF FE 10 83 28 01 01 00 02 00 03 00 04 00 05 00 06 00 30",
            I,
        );
        assert!(sync_write_params(0x2A, 2, &[(1, &[1u8][..])]).is_none());
    }

    #[test]
    fn f30_to_f32_sync_read() {
        let ids = [1, 2, 3, 4, 5, 6];
        roundtrip(
            0xFE,
            0x82,
            &sync_read_params(0x38, 2, &ids),
            "FF FF FE 0A 82 38 02 01 02 03 04 05 06 26",
            I,
        );
        roundtrip(
            0xFE,
            0x82,
            &sync_read_params(0x38, 4, &ids),
            "FF FF FE 0A 82 38 04 01 02 03 04 05 06 24",
            I,
        );
        let replies = [
            (1u8, 2047u16, "FF FF 01 04 00 FF 07 F4"),
            (2, 1500, "FF FF 02 04 00 DC 05 18"),
            (3, 3000, "FF FF 03 04 00 B8 0B 35"),
            (4, 2100, "FF FF 04 04 00 34 08 BB"),
            (5, 2048, "FF FF 05 04 00 00 08 EE"),
            (6, 1800, "FF FF 06 04 00 08 07 E6"),
        ];
        let mut stream = Vec::new();
        for (id, pos, v) in replies {
            roundtrip(id, 0, &pos.to_le_bytes(), v, S);
            stream.extend(hex(v));
        }
        // Back-to-back: the parser walks the 48-byte stream frame by frame.
        let mut at = 0;
        let mut seen = Vec::new();
        while at < stream.len() {
            match parse(&stream[at..], S) {
                Parse::Frame { frame, len } => {
                    seen.push((
                        frame.id,
                        u16::from_le_bytes([frame.params[0], frame.params[1]]),
                    ));
                    at += len;
                }
                other => panic!("unexpected {other:?}"),
            }
        }
        assert_eq!(
            seen,
            replies.iter().map(|(i, p, _)| (*i, *p)).collect::<Vec<_>>()
        );
    }

    #[test]
    fn f33_to_f36_errors_load_scs_reset() {
        roundtrip(1, 0x20, &[], "FF FF 01 02 20 DC", S);
        let f = status(&hex("FF FF 01 04 00 64 04 92"));
        let raw = ByteOrder::Little.decode_u16(&f.params).unwrap();
        assert_eq!(sign_magnitude_decode(raw, 10), -100);
        let mut p = vec![0x2A];
        p.extend_from_slice(&ByteOrder::Big.encode_u16(512));
        roundtrip(1, 0x03, &p, "FF FF 01 05 03 2A 02 00 CA", I);
        roundtrip(1, 0x0A, &[], "FF FF 01 02 0A F2", I);
    }

    #[test]
    fn rustypot_goldens_and_disconnect_sequence() {
        roundtrip(1, 0x02, &[0x2B, 1], "FF FF 01 04 02 2B 01 CC", I);
        roundtrip(
            0xFE,
            0x82,
            &sync_read_params(30, 2, &[11, 12]),
            "FF FF FE 06 82 1E 02 0B 0C 42",
            I,
        );
        let items: [(u8, &[u8]); 2] = [(11, &[0, 0]), (12, &[0x0A, 0x14])];
        roundtrip(
            0xFE,
            0x83,
            &sync_write_params(30, 2, &items).unwrap(),
            "FF FF FE 0A 83 1E 02 0B 00 00 0C 0A 14 1F",
            I,
        );
        roundtrip(1, 0x00, &[0x20], "FF FF 01 03 00 20 DB", S);
        roundtrip(2, 0x03, &[0x28, 0], "FF FF 02 04 03 28 00 CE", I);
        roundtrip(2, 0x03, &[0x37, 0], "FF FF 02 04 03 37 00 BF", I);
        roundtrip(6, 0x03, &[0x28, 0], "FF FF 06 04 03 28 00 CA", I);
        roundtrip(6, 0x03, &[0x37, 0], "FF FF 06 04 03 37 00 BB", I);
    }

    #[test]
    fn parser_resyncs_after_garbage_and_bad_checksum() {
        let mut stream = hex("00 13 FF 7E FF FF FF 01 04 00 00 08 F3");
        stream.extend(hex("FF FF 01 04 00 00 08 F2"));
        let mut at = 0;
        let mut frames = 0;
        let mut bad = 0;
        while at < stream.len() {
            match parse(&stream[at..], S) {
                Parse::Frame { len, .. } => {
                    frames += 1;
                    at += len
                }
                Parse::BadChecksum { skip, .. } => {
                    bad += 1;
                    at += skip
                }
                Parse::Skip(n) => at += n,
                Parse::Incomplete => break,
            }
        }
        assert_eq!((frames, bad, at), (1, 1, stream.len()));
    }

    #[test]
    fn parser_waits_for_partial_frames_and_rejects_impossible_headers() {
        let full = hex("FF FF 01 04 00 00 08 F2");
        for cut in 0..full.len() {
            assert_eq!(parse(&full[..cut], S), Parse::Incomplete, "cut {cut}");
        }
        // Status id 0xFE, LEN 1 and ERROR > 0x7F are impossible: drop one byte.
        assert_eq!(parse(&hex("FF FF FE 02 00 FF"), S), Parse::Skip(1));
        assert_eq!(parse(&hex("FF FF 01 01 00 FD"), S), Parse::Skip(1));
        assert_eq!(parse(&hex("FF FF 01 02 80 7C"), S), Parse::Skip(1));
        assert_eq!(parse(&hex("12 34 56"), S), Parse::Skip(3));
        assert_eq!(parse(&hex("12 34 FF"), S), Parse::Skip(2));
    }

    proptest::proptest! {
        #[test]
        fn parser_never_panics_and_always_progresses(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..400)) {
            let mut at = 0;
            while at < bytes.len() {
                match parse(&bytes[at..], S) {
                    Parse::Frame { len, .. } => { proptest::prop_assert!(len > 0); at += len }
                    Parse::BadChecksum { skip, .. } | Parse::Skip(skip) => { proptest::prop_assert!(skip > 0); at += skip }
                    Parse::Incomplete => break,
                }
            }
        }

        #[test]
        fn encode_parse_roundtrip(id in 0u8..=0xFD, code in 0u8..=0x7F, params in proptest::collection::vec(proptest::num::u8::ANY, 0..100)) {
            let bytes = encode(id, code, &params).unwrap();
            let parsed = parse(&bytes, S);
            proptest::prop_assert_eq!(parsed, Parse::Frame { frame: Frame { id, code, params }, len: bytes.len() });
        }
    }
}
