//! A servo bus over a serial port (`serialport`, 8N1, 1 Mbps by default): ping, read, write,
//! sync read and sync write with bounded retries, typed [`RobotError`]s and per-motor error
//! counters. Stale input is drained before every transaction; replies are matched by id. A
//! partial reply that stops part-way is abandoned after the packet timeout
//! ([`FrameReader`], the same rule the emulated servos follow), and a garbled reply ends its
//! attempt once the line goes quiet, so retries run at once instead of after the deadline.

use std::collections::BTreeMap;
use std::io::{ErrorKind, Read, Write};
use std::time::{Duration, Instant};

use super::frame::{Direction, Frame, FrameReader, PACKET_TIMEOUT};
use super::protocol::{Op, Protocol, BROADCAST_ID};
use super::RobotError;

/// The serial-port side of a bus, so tests can substitute an in-memory transport.
pub trait Transport: Send {
    /// Write every byte and flush.
    fn send(&mut self, bytes: &[u8]) -> std::io::Result<()>;
    /// Read whatever arrives within `timeout` into `buf`; `Ok(0)` on timeout.
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> std::io::Result<usize>;
    /// Drop unread input.
    fn clear_input(&mut self) -> std::io::Result<()>;
}

impl Transport for Box<dyn serialport::SerialPort> {
    fn send(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.write_all(bytes)?;
        self.flush()
    }
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> std::io::Result<usize> {
        self.set_timeout(timeout.max(Duration::from_micros(100)))
            .map_err(std::io::Error::other)?;
        match self.read(buf) {
            Ok(0) => Err(std::io::Error::new(ErrorKind::BrokenPipe, "port closed")),
            Ok(n) => Ok(n),
            Err(e) if e.kind() == ErrorKind::TimedOut || e.kind() == ErrorKind::WouldBlock => Ok(0),
            Err(e) => Err(e),
        }
    }
    fn clear_input(&mut self) -> std::io::Result<()> {
        self.clear(serialport::ClearBuffer::Input)
            .map_err(std::io::Error::other)
    }
}

/// Errors attributed to one motor since the bus opened.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct MotorErrorCounters {
    pub timeouts: u64,
    pub checksum: u64,
    pub status: u64,
    pub protocol: u64,
    /// Error byte of the last status packet this motor sent.
    pub last_error_bits: u8,
}

impl MotorErrorCounters {
    pub fn total(&self) -> u64 {
        self.timeouts + self.checksum + self.status + self.protocol
    }
}

/// A status reply: the servo's error byte and its data.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Status {
    pub error: u8,
    pub data: Vec<u8>,
}

/// Bus tuning.
#[derive(Debug, Clone, Copy)]
pub struct BusConfig {
    /// Per-attempt reply deadline (LeRobot's budget is 50 ms).
    pub timeout: Duration,
    /// Extra attempts after a failed transaction (timeouts, checksum, garbled replies).
    pub retries: u32,
}

impl Default for BusConfig {
    fn default() -> Self {
        BusConfig {
            timeout: Duration::from_millis(50),
            retries: 2,
        }
    }
}

/// One servo bus.
pub struct Bus {
    port: Box<dyn Transport>,
    protocol: Protocol,
    config: BusConfig,
    rx: FrameReader,
    counters: BTreeMap<u8, MotorErrorCounters>,
    label: String,
    disconnected: Option<String>,
}

impl Bus {
    /// Open `path` at `baud` (8N1).
    pub fn open(
        path: &str,
        baud: u32,
        protocol: Protocol,
        config: BusConfig,
    ) -> Result<Bus, RobotError> {
        let port = serialport::new(path, baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(config.timeout)
            .open()
            .map_err(|e| {
                RobotError::Disconnected(format!("cannot open serial port {path}: {e}"))
            })?;
        Ok(Bus::with_transport(Box::new(port), protocol, config, path))
    }

    /// A bus over any transport.
    pub fn with_transport(
        port: Box<dyn Transport>,
        protocol: Protocol,
        config: BusConfig,
        label: &str,
    ) -> Bus {
        Bus {
            port,
            protocol,
            config,
            rx: FrameReader::default(),
            counters: BTreeMap::new(),
            label: label.to_string(),
            disconnected: None,
        }
    }

    pub fn protocol(&self) -> Protocol {
        self.protocol
    }
    pub fn label(&self) -> &str {
        &self.label
    }
    pub fn config(&self) -> BusConfig {
        self.config
    }
    pub fn set_config(&mut self, config: BusConfig) {
        self.config = config;
    }

    /// Error counters of motor `id`.
    pub fn counters(&self, id: u8) -> MotorErrorCounters {
        self.counters.get(&id).copied().unwrap_or_default()
    }

    /// Ping `id`; returns the reply data (Dynamixel: model L, model H, firmware; Feetech: empty).
    pub fn ping(&mut self, id: u8) -> Result<Status, RobotError> {
        self.unicast(id, Op::Ping, &[], 0)
    }

    /// Ping without retries and with a short deadline (port scans).
    pub fn probe(&mut self, id: u8, timeout: Duration) -> Result<Status, RobotError> {
        let saved = self.config;
        self.config = BusConfig {
            timeout,
            retries: 0,
        };
        let r = self.unicast(id, Op::Ping, &[], 0);
        self.config = saved;
        r
    }

    /// READ `len` bytes at `addr` of servo `id`.
    pub fn read(&mut self, id: u8, addr: u16, len: u16) -> Result<Status, RobotError> {
        let params = self.protocol.read_params(addr, len);
        self.unicast(id, Op::Read, &params, len as usize)
    }

    /// WRITE `data` at `addr` and wait for the acknowledgement; a nonzero error byte in it is
    /// a [`RobotError::ServoStatus`].
    pub fn write(&mut self, id: u8, addr: u16, data: &[u8]) -> Result<(), RobotError> {
        self.acknowledged_write(id, Op::Write, addr, data)
    }

    /// WRITE or REG_WRITE and wait for the acknowledgement; nonzero error byte → ServoStatus.
    fn acknowledged_write(
        &mut self,
        id: u8,
        op: Op,
        addr: u16,
        data: &[u8],
    ) -> Result<(), RobotError> {
        let params = self.protocol.write_params(addr, data);
        let st = self.unicast(id, op, &params, 0)?;
        if st.error != 0 {
            return Err(RobotError::ServoStatus { id, bits: st.error });
        }
        Ok(())
    }

    /// WRITE without waiting for a reply (broadcast, or Response_Status_Level 0).
    pub fn write_no_reply(&mut self, id: u8, addr: u16, data: &[u8]) -> Result<(), RobotError> {
        let params = self.protocol.write_params(addr, data);
        self.send(id, Op::Write, &params)
    }

    /// REG_WRITE (buffered until ACTION), acknowledged.
    pub fn reg_write(&mut self, id: u8, addr: u16, data: &[u8]) -> Result<(), RobotError> {
        self.acknowledged_write(id, Op::RegWrite, addr, data)
    }

    /// Broadcast ACTION: every servo applies its REG_WRITE.
    pub fn action(&mut self) -> Result<(), RobotError> {
        self.send(BROADCAST_ID, Op::Action, &[])
    }

    /// SYNC_WRITE `items` (id, data of `len` bytes) at `addr`. No reply.
    pub fn sync_write(
        &mut self,
        addr: u16,
        len: u16,
        items: &[(u8, &[u8])],
    ) -> Result<(), RobotError> {
        let params = self
            .protocol
            .sync_write_params(addr, len, items)
            .ok_or_else(|| {
                RobotError::Protocol(format!("sync write items must each be {len} bytes"))
            })?;
        self.send(BROADCAST_ID, Op::SyncWrite, &params)
    }

    /// SYNC_READ `len` bytes at `addr` from every id; replies in the order of `ids`.
    /// Replies are matched by id (order-tolerant); the whole transaction is retried when any
    /// reply is missing or garbled.
    pub fn sync_read(
        &mut self,
        ids: &[u8],
        addr: u16,
        len: u16,
    ) -> Result<Vec<Status>, RobotError> {
        self.sync_read_within(ids, addr, len, None)
    }

    /// [`Bus::sync_read`] whose attempts, retries included, all end within `budget` (when
    /// given): each attempt waits at most half the budget (or the configured timeout, if
    /// shorter), so one lost reply is still retried; no retry starts after the budget, and the
    /// last attempt's deadline is cut to it. A follower holding torque reads this way, so a
    /// bus gone bad is known within one budget.
    pub fn sync_read_within(
        &mut self,
        ids: &[u8],
        addr: u16,
        len: u16,
        budget: Option<Duration>,
    ) -> Result<Vec<Status>, RobotError> {
        let params = self.protocol.sync_read_params(addr, len, ids);
        self.with_retries(budget, |bus, deadline| {
            bus.sync_read_once(ids, &params, len as usize, deadline)
        })
    }

    /// Run one transaction up to `1 + retries` times, each attempt with the configured
    /// timeout, all within `budget` if one is given; a disconnected port is not retried.
    fn with_retries<T>(
        &mut self,
        budget: Option<Duration>,
        mut attempt: impl FnMut(&mut Self, Instant) -> Result<T, RobotError>,
    ) -> Result<T, RobotError> {
        let end = budget.map(|b| Instant::now() + b);
        let timeout = match budget {
            Some(b) => self.config.timeout.min(b / 2),
            None => self.config.timeout,
        };
        let mut last = RobotError::Protocol("no attempt".into());
        for i in 0..=self.config.retries {
            let now = Instant::now();
            if i > 0 && end.is_some_and(|e| now >= e) {
                break;
            }
            let deadline = match end {
                Some(e) => (now + timeout).min(e),
                None => now + timeout,
            };
            match attempt(self, deadline) {
                Ok(v) => return Ok(v),
                Err(e @ RobotError::Disconnected(_)) => return Err(e),
                Err(e) => last = e,
            }
        }
        Err(last)
    }

    /// After a garbled frame, the attempt ends once no frame completes for this long: the
    /// rest of the replies are either in or lost, and the retry can start.
    fn settle(deadline: Instant, bad: bool) -> Instant {
        if bad {
            deadline.min(Instant::now() + PACKET_TIMEOUT)
        } else {
            deadline
        }
    }

    fn sync_read_once(
        &mut self,
        ids: &[u8],
        params: &[u8],
        len: usize,
        deadline: Instant,
    ) -> Result<Vec<Status>, RobotError> {
        self.send(BROADCAST_ID, Op::SyncRead, params)?;
        let mut got: Vec<Option<Status>> = vec![None; ids.len()];
        let mut bad: Option<RobotError> = None;
        while got.iter().any(Option::is_none) {
            match self.next_frame(Self::settle(deadline, bad.is_some()))? {
                Some(Ok(f)) => {
                    if let Some(i) = ids.iter().position(|&id| id == f.id) {
                        if f.params.len() != len {
                            self.count(f.id, |c| c.protocol += 1);
                            bad = Some(RobotError::Protocol(format!(
                                "servo {} answered {} bytes, expected {len}",
                                f.id,
                                f.params.len()
                            )));
                            continue;
                        }
                        self.note_status(f.id, f.code);
                        got[i] = Some(Status {
                            error: f.code,
                            data: f.params,
                        });
                    }
                }
                Some(Err(id)) => {
                    self.count(id, |c| c.checksum += 1);
                    bad = Some(RobotError::Checksum { id });
                }
                None => {
                    let missing: Vec<u8> = ids
                        .iter()
                        .zip(&got)
                        .filter(|(_, g)| g.is_none())
                        .map(|(i, _)| *i)
                        .collect();
                    for &id in &missing {
                        self.count(id, |c| c.timeouts += 1);
                    }
                    return Err(match bad {
                        Some(RobotError::Checksum { id }) if missing.contains(&id) => {
                            RobotError::Checksum { id }
                        }
                        _ => RobotError::Timeout {
                            id: missing[0],
                            waited: self.config.timeout,
                        },
                    });
                }
            }
        }
        Ok(got.into_iter().flatten().collect())
    }

    /// Send an instruction and wait for the status of `id`, retrying on bus faults.
    fn unicast(
        &mut self,
        id: u8,
        op: Op,
        params: &[u8],
        data_len: usize,
    ) -> Result<Status, RobotError> {
        self.with_retries(None, |bus, deadline| {
            bus.unicast_once(id, op, params, data_len, deadline)
        })
    }

    fn unicast_once(
        &mut self,
        id: u8,
        op: Op,
        params: &[u8],
        data_len: usize,
        deadline: Instant,
    ) -> Result<Status, RobotError> {
        self.send(id, op, params)?;
        let mut bad: Option<RobotError> = None;
        loop {
            match self.next_frame(Self::settle(deadline, bad.is_some()))? {
                Some(Ok(f)) if f.id == id => {
                    self.note_status(id, f.code);
                    // Ping replies carry model data on Dynamixel; reads carry exactly `data_len`.
                    if op == Op::Read && f.params.len() != data_len {
                        self.count(id, |c| c.protocol += 1);
                        return Err(RobotError::Protocol(format!(
                            "servo {id} answered {} bytes, expected {data_len}",
                            f.params.len()
                        )));
                    }
                    return Ok(Status {
                        error: f.code,
                        data: f.params,
                    });
                }
                Some(Ok(_)) => {} // another servo's frame: the SDK discards it too
                Some(Err(bad_id)) => {
                    self.count(bad_id, |c| c.checksum += 1);
                    bad = Some(RobotError::Checksum { id: bad_id });
                }
                None => {
                    return Err(match bad {
                        Some(e) => e,
                        None => {
                            self.count(id, |c| c.timeouts += 1);
                            RobotError::Timeout {
                                id,
                                waited: self.config.timeout,
                            }
                        }
                    })
                }
            }
        }
    }

    fn send(&mut self, id: u8, op: Op, params: &[u8]) -> Result<(), RobotError> {
        if let Some(why) = &self.disconnected {
            return Err(RobotError::Disconnected(why.clone()));
        }
        let packet = self.protocol.instruction(id, op, params).ok_or_else(|| {
            RobotError::Protocol(format!("{op:?} packet for servo {id} is too long"))
        })?;
        self.rx.clear();
        let r = self
            .port
            .clear_input()
            .and_then(|_| self.port.send(&packet));
        r.map_err(|e| self.lost(e))
    }

    /// Next frame from the port: `Some(Ok)` a valid status, `Some(Err(id))` a checksum failure,
    /// `None` at the deadline. A partial frame that stops arriving is abandoned after the
    /// packet timeout and the bytes after its header are searched again.
    fn next_frame(&mut self, deadline: Instant) -> Result<Option<Result<Frame, u8>>, RobotError> {
        let mut buf = [0u8; 256];
        loop {
            if let Some(f) = self.rx.next(self.protocol, Direction::Status) {
                return Ok(Some(f));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            // Wake up when the deadline passes or the partial frame times out.
            let until = self.rx.abandon_at().map_or(deadline, |a| a.min(deadline));
            let n = self
                .port
                .recv(&mut buf, until.saturating_duration_since(now))
                .map_err(|e| self.lost(e))?;
            if n > 0 {
                self.rx.push(&buf[..n], Instant::now());
            } else {
                self.rx.expire(Instant::now());
            }
        }
    }

    fn lost(&mut self, e: std::io::Error) -> RobotError {
        let why = format!("serial port {} failed: {e}", self.label);
        self.disconnected = Some(why.clone());
        RobotError::Disconnected(why)
    }

    fn note_status(&mut self, id: u8, error: u8) {
        self.count(id, |c| {
            c.last_error_bits = error;
            if error != 0 {
                c.status += 1;
            }
        });
    }

    fn count(&mut self, id: u8, f: impl FnOnce(&mut MotorErrorCounters)) {
        f(self.counters.entry(id).or_default());
    }
}
