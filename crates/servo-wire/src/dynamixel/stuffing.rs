//! Protocol 2.0 byte stuffing: after every `FF FF FD` in a packet body an extra `FD` is sent,
//! so the body can never contain a header. Unstuffing is a state machine that is the exact
//! inverse of [`stuff`].

/// Insert an `FD` after each `FF FF FD` in `body` (instruction byte through last parameter).
pub fn stuff(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(body.len() + 4);
    let mut run = 0u8; // how much of FF FF FD the input has matched
    for &b in body {
        out.push(b);
        run = step(run, b);
        if run == 3 {
            out.push(0xFD);
            run = 0;
        }
    }
    out
}

/// Remove the stuffed `FD` after each `FF FF FD`. `None` when a pattern is not followed by the
/// stuffing byte (a packet no conforming sender produces).
pub fn unstuff(body: &[u8]) -> Option<Vec<u8>> {
    let mut out = Vec::with_capacity(body.len());
    let mut run = 0u8;
    let mut expect_fd = false;
    for &b in body {
        if expect_fd {
            if b != 0xFD {
                return None;
            }
            expect_fd = false;
            continue;
        }
        out.push(b);
        run = step(run, b);
        if run == 3 {
            expect_fd = true;
            run = 0;
        }
    }
    if expect_fd {
        return None;
    }
    Some(out)
}

/// Advance the `FF FF FD` matcher by one byte.
fn step(run: u8, b: u8) -> u8 {
    match (run, b) {
        (0, 0xFF) | (1, 0xFF) => run + 1,
        (2, 0xFF) => 2,
        (2, 0xFD) => 3,
        _ => 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stuffs_header_patterns() {
        assert_eq!(
            stuff(&[0x03, 0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00]),
            vec![0x03, 0x74, 0x00, 0xFF, 0xFF, 0xFD, 0xFD, 0x00]
        );
        assert_eq!(
            stuff(&[0xFF, 0xFF, 0xFF, 0xFD]),
            vec![0xFF, 0xFF, 0xFF, 0xFD, 0xFD]
        );
        assert_eq!(
            stuff(&[0xFF, 0xFF, 0xFD, 0xFD]),
            vec![0xFF, 0xFF, 0xFD, 0xFD, 0xFD]
        );
        assert_eq!(stuff(&[0xFF, 0xFD, 0xFF]), vec![0xFF, 0xFD, 0xFF]);
        assert_eq!(unstuff(&[0xFF, 0xFF, 0xFD, 0x00]), None);
        assert_eq!(unstuff(&[0xFF, 0xFF, 0xFD]), None);
    }

    proptest::proptest! {
        #[test]
        fn unstuff_inverts_stuff(body in proptest::collection::vec(proptest::sample::select(vec![0x00u8, 0xFD, 0xFF, 0x55]), 0..64)) {
            let s = stuff(&body);
            proptest::prop_assert!(!s.windows(4).any(|w| w == [0xFF, 0xFF, 0xFD, 0x00]));
            proptest::prop_assert_eq!(unstuff(&s), Some(body));
        }
    }
}
