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
pub fn find_header(buf: &[u8], pat: &[u8]) -> Option<(usize, bool)> {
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
pub fn locate(buf: &[u8], pat: &[u8]) -> Result<(), Parse> {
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

/// How long a partial packet may wait for its next byte. A real servo drops a packet that
/// stops part-way; without this a cut-off header whose length field is large would swallow
/// every later packet until that many bytes had arrived. It is longer than a USB serial
/// adapter's latency timer (16 ms on FTDI by default), which can split one reply in two.
pub const PACKET_TIMEOUT: std::time::Duration = std::time::Duration::from_millis(20);

/// A receive buffer that cuts packets out of a byte stream, for both ends of the bus (the
/// host's reader and the emulated servos): bytes go in with [`FrameReader::push`], parser
/// outcomes come out of [`FrameReader::next`]. A partial packet that gets no new byte for
/// the packet timeout is abandoned: its first byte is dropped and the search for a header
/// starts again inside the bytes already received, so a packet that followed the cut-off one
/// is still found.
#[derive(Debug, Clone)]
pub struct FrameReader {
    buf: Vec<u8>,
    last_byte: Option<std::time::Instant>,
    timeout: std::time::Duration,
    /// Bytes dropped so far because the partial packet they started had timed out.
    pub abandoned: u64,
}

impl Default for FrameReader {
    fn default() -> Self {
        FrameReader::new(PACKET_TIMEOUT)
    }
}

impl FrameReader {
    pub fn new(timeout: std::time::Duration) -> FrameReader {
        FrameReader {
            buf: Vec::with_capacity(512),
            last_byte: None,
            timeout,
            abandoned: 0,
        }
    }

    /// Append received bytes (stamped `now`).
    pub fn push(&mut self, bytes: &[u8], now: std::time::Instant) {
        if !bytes.is_empty() {
            self.buf.extend_from_slice(bytes);
            self.last_byte = Some(now);
        }
    }

    /// Forget everything buffered.
    pub fn clear(&mut self) {
        self.buf.clear();
    }

    /// Bytes buffered and not yet parsed.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }

    /// When the newest byte arrived.
    pub fn last_byte(&self) -> Option<std::time::Instant> {
        self.last_byte
    }

    /// The next complete frame or checksum failure, consuming its bytes; `None` when the
    /// buffer holds nothing more that could become one yet. Bytes that cannot start a frame
    /// are dropped on the way.
    pub fn next(
        &mut self,
        protocol: crate::protocol::Protocol,
        dir: Direction,
    ) -> Option<Result<Frame, u8>> {
        loop {
            match protocol.parse(&self.buf, dir) {
                Parse::Frame { frame, len } => {
                    self.buf.drain(..len);
                    return Some(Ok(frame));
                }
                Parse::BadChecksum { id, skip } => {
                    self.buf.drain(..skip);
                    return Some(Err(id));
                }
                Parse::Skip(n) => {
                    self.buf.drain(..n);
                }
                Parse::Incomplete => return None,
            }
        }
    }

    /// Abandon the partial packet at the head of the buffer if its newest byte is older than
    /// the packet timeout at `now`: drop its first byte so [`FrameReader::next`] searches for
    /// a header again. Call it only after a read found no new bytes (bytes still waiting in
    /// the port do not make a packet stale). True when a byte was dropped.
    pub fn expire(&mut self, now: std::time::Instant) -> bool {
        match self.abandon_at() {
            Some(at) if now >= at => {
                self.buf.drain(..1);
                self.abandoned += 1;
                true
            }
            _ => false,
        }
    }

    /// When the partial packet at the head of the buffer will be abandoned, if there is one.
    pub fn abandon_at(&self) -> Option<std::time::Instant> {
        if self.buf.is_empty() {
            return None;
        }
        self.last_byte.map(|t| t + self.timeout)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::Protocol;
    use std::time::{Duration, Instant};

    #[test]
    fn a_stale_partial_packet_is_abandoned_and_the_frame_behind_it_found() {
        let ping = Protocol::Feetech.status(1, 0, &[]).unwrap();
        let mut bytes = vec![0xFF, 0xFF, 0x01, 0xF0, 0x00]; // LEN 240: 244 bytes promised
        bytes.extend_from_slice(&ping);
        let t0 = Instant::now();
        let mut r = FrameReader::new(Duration::from_millis(20));
        r.push(&bytes, t0);
        assert_eq!(r.next(Protocol::Feetech, Direction::Status), None);
        assert!(!r.expire(t0 + Duration::from_millis(19)), "not stale yet");
        assert_eq!(r.next(Protocol::Feetech, Direction::Status), None);
        let late = t0 + Duration::from_millis(20);
        assert!(r.expire(late));
        let f = r
            .next(Protocol::Feetech, Direction::Status)
            .unwrap()
            .unwrap();
        assert_eq!((f.id, f.code), (1, 0));
        assert_eq!((r.pending(), r.abandoned), (0, 1));
    }

    #[test]
    fn a_packet_still_arriving_is_kept() {
        let frame = Protocol::Dynamixel.status(3, 0, &[1, 2, 3, 4]).unwrap();
        let t0 = Instant::now();
        let mut r = FrameReader::default();
        r.push(&frame[..5], t0);
        // The first half is old, but the second half has just arrived: nothing is dropped.
        let t1 = t0 + PACKET_TIMEOUT * 2;
        r.push(&frame[5..], t1);
        assert!(!r.expire(t1));
        let f = r
            .next(Protocol::Dynamixel, Direction::Status)
            .unwrap()
            .unwrap();
        assert_eq!((f.id, f.params), (3, vec![1, 2, 3, 4]));
        assert_eq!(r.abandoned, 0);
        assert!(
            !r.expire(t1 + PACKET_TIMEOUT),
            "an empty buffer has nothing to drop"
        );
    }
}
