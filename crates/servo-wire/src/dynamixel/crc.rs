//! CRC-16 of Dynamixel Protocol 2.0 (poly 0x8005, init 0, no reflection, no final XOR), table
//! driven as in the ROBOTIS SDK.

const fn make_table() -> [u16; 256] {
    let mut t = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u16) << 8;
        let mut k = 0;
        while k < 8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x8005
            } else {
                crc << 1
            };
            k += 1;
        }
        t[i] = crc;
        i += 1;
    }
    t
}

static TABLE: [u16; 256] = make_table();

/// CRC over `data` (from the first header byte to the last parameter).
pub fn crc16(data: &[u8]) -> u16 {
    data.iter().fold(0u16, |crc, &b| {
        let i = ((crc >> 8) ^ b as u16) & 0xFF;
        (crc << 8) ^ TABLE[i as usize]
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bitwise(data: &[u8]) -> u16 {
        let mut crc: u16 = 0;
        for &b in data {
            crc ^= (b as u16) << 8;
            for _ in 0..8 {
                crc = if crc & 0x8000 != 0 {
                    (crc << 1) ^ 0x8005
                } else {
                    crc << 1
                };
            }
        }
        crc
    }

    #[test]
    fn check_value_and_known_answers() {
        assert_eq!(crc16(b"123456789"), 0xFEE8);
        assert_eq!(
            crc16(&[0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01]),
            0x4E19
        );
        assert_eq!(
            crc16(&[0xFF, 0xFF, 0xFD, 0x00, 0x2A, 0x03, 0x00, 0x01]),
            0xD216
        );
        assert_eq!(TABLE[1], 0x8005);
    }

    proptest::proptest! {
        #[test]
        fn table_matches_bitwise(data in proptest::collection::vec(proptest::num::u8::ANY, 0..200)) {
            proptest::prop_assert_eq!(crc16(&data), bitwise(&data));
        }
    }
}
