//! Protocol-neutral packet frames and parser outcomes shared by the Feetech and Dynamixel codecs,
//! the serial bus and the emulator.

/// One decoded packet. For an instruction packet `code` is the instruction; for a status packet
/// it is the error byte and `params` are the data bytes that follow it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    pub id: u8,
    pub code: u8,
    pub params: Vec<u8>,
}

/// What a parser found at the start of a byte buffer. Parsers never panic and never consume
/// less than one byte unless they need more input, so a loop over them always makes progress.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Parse {
    /// A complete frame with a valid checksum occupying the first `len` bytes.
    Frame { frame: Frame, len: usize },
    /// A well-formed header whose checksum failed: drop `skip` bytes and look for the next header.
    BadChecksum { id: u8, skip: usize },
    /// Bytes that cannot start a frame: drop `skip` bytes.
    Skip(usize),
    /// The buffer holds the beginning of a frame (or nothing): read more bytes.
    Incomplete,
}

/// Which way a packet travels; status and instruction packets obey different header rules.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Host → servo.
    Instruction,
    /// Servo → host.
    Status,
}

/// Index of the first occurrence of `pat` in `buf`, or where a partial match starts at the end.
/// Returns `(index, full_match)`.
pub(crate) fn find_header(buf: &[u8], pat: &[u8]) -> Option<(usize, bool)> {
    if buf.len() >= pat.len() {
        if let Some(i) = buf.windows(pat.len()).position(|w| w == pat) {
            return Some((i, true));
        }
    }
    // A partial header at the tail must be kept.
    let start = buf.len().saturating_sub(pat.len() - 1);
    (start..buf.len())
        .find(|&i| pat.starts_with(&buf[i..]))
        .map(|i| (i, false))
}

/// Skip to the next possible header, or ask for more bytes.
pub(crate) fn locate(buf: &[u8], pat: &[u8]) -> Result<(), Parse> {
    match find_header(buf, pat) {
        Some((0, true)) => Ok(()),
        Some((0, false)) => Err(Parse::Incomplete),
        Some((i, _)) => Err(Parse::Skip(i)),
        None if buf.is_empty() => Err(Parse::Incomplete),
        None => Err(Parse::Skip(buf.len())),
    }
}

/// Append the `[id, data…]` items of a SYNC_WRITE (same layout in both protocols) to `params`;
/// `None` if an item is not exactly `len` bytes.
pub fn push_sync_write_items(
    mut params: Vec<u8>,
    len: usize,
    items: &[(u8, &[u8])],
) -> Option<Vec<u8>> {
    for (id, data) in items {
        if data.len() != len {
            return None;
        }
        params.push(*id);
        params.extend_from_slice(data);
    }
    Some(params)
}
