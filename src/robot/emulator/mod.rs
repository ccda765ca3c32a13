//! A servo-bus emulator on a pseudo-terminal: it answers Feetech or Dynamixel instruction
//! packets as a chain of servos would (full control table, torque-enable semantics, goal →
//! present following the simulator's servo dynamics, return delay, ID changes) and injects
//! faults (dropped, corrupted or garbage replies, error bits, an unplugged cable). Like a real
//! servo it abandons an instruction packet that stops part-way after the packet timeout
//! ([`FrameReader`]). `pact emulate` runs it as a process;
//! tests start it on a thread with [`Emulator::spawn`] and inspect what reached the servos.

pub mod pty;
pub mod servo;

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};

use super::frame::{Direction, Frame, FrameReader};
use super::protocol::{Op, Protocol, BROADCAST_ID};
use pty::Pty;
pub use servo::{default_dynamics, EmulatedServo, WriteResult};

use crate::robot::sim::servo::ServoParams;

/// Emulator errors.
#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    #[error("cannot open a pseudo-terminal: {0}")]
    Pty(std::io::Error),
    #[error("cannot create the link {path}: {source} (remove the file or pick another --link)")]
    Link {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("invalid emulator setting: {0}")]
    Config(String),
}

/// What to emulate and which faults to inject.
#[derive(Debug, Clone)]
pub struct EmulatorConfig {
    pub protocol: Protocol,
    pub ids: Vec<u8>,
    /// Symlink to create pointing at the pty (removed on stop).
    pub link: Option<PathBuf>,
    /// Probability that a servo does not answer a packet.
    pub drop_rate: f64,
    /// Probability that a reply has one byte flipped.
    pub corrupt_rate: f64,
    /// Probability that a reply is replaced by random bytes of the same length.
    pub garbage_rate: f64,
    /// Error bits every servo reports (Feetech status byte / Dynamixel hardware error).
    pub error_bits: u8,
    /// Close the pty ("pull the cable") this long after start.
    pub unplug_after: Option<Duration>,
    /// Servo dynamics in raw steps (default: the simulator's STS3215, see [`default_dynamics`]).
    pub dynamics: ServoParams,
    /// Model number every servo reports (default: STS3215 777 / XL330-M288 1200).
    pub model_number: Option<u16>,
    pub seed: u64,
}

impl EmulatorConfig {
    pub fn new(protocol: Protocol, ids: Vec<u8>) -> EmulatorConfig {
        EmulatorConfig {
            protocol,
            ids,
            link: None,
            drop_rate: 0.0,
            corrupt_rate: 0.0,
            garbage_rate: 0.0,
            error_bits: 0,
            unplug_after: None,
            dynamics: default_dynamics(),
            model_number: None,
            seed: 0,
        }
    }

    fn validate(&self) -> Result<(), EmulatorError> {
        if self.ids.is_empty() {
            return Err(EmulatorError::Config(
                "no servo ids (use e.g. --ids 1-6)".into(),
            ));
        }
        if let Some(bad) = self.ids.iter().find(|&&id| id >= 0xFD) {
            return Err(EmulatorError::Config(format!(
                "servo id {bad} is reserved; use 0–252"
            )));
        }
        for (name, r) in [
            ("drop rate", self.drop_rate),
            ("corrupt rate", self.corrupt_rate),
            ("garbage rate", self.garbage_rate),
        ] {
            if !(0.0..=1.0).contains(&r) {
                return Err(EmulatorError::Config(format!(
                    "{name} {r} must be between 0 and 1"
                )));
            }
        }
        Ok(())
    }
}

/// Parse an id list like `1-6` or `1,2,5-7`.
pub fn parse_ids(s: &str) -> Result<Vec<u8>, String> {
    let mut ids = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let bad = || format!("bad id list `{s}`: use e.g. `1-6` or `1,2,3`");
        if let Some((a, b)) = part.split_once('-') {
            let (a, b): (u8, u8) = (
                a.trim().parse().map_err(|_| bad())?,
                b.trim().parse().map_err(|_| bad())?,
            );
            if a > b {
                return Err(bad());
            }
            ids.extend(a..=b);
        } else {
            ids.push(part.parse().map_err(|_| bad())?);
        }
    }
    if ids.is_empty() {
        return Err(format!("bad id list `{s}`: it names no servo"));
    }
    Ok(ids)
}

/// One instruction packet the emulator received.
#[derive(Debug, Clone, PartialEq)]
pub struct ObservedPacket {
    /// Seconds since the emulator started.
    pub at: f64,
    pub id: u8,
    pub instruction: u8,
    pub params: Vec<u8>,
}

/// Per-servo record of torque commands, for "did the torque-off reach every servo" checks.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TorqueRecord {
    /// Value of the last Torque_Enable write, and when (seconds since start).
    pub last_torque_write: Option<(u8, f64)>,
    /// Goal_Position writes that arrived after the last Torque_Enable = 0 write.
    pub goal_writes_after_torque_off: u32,
    /// Time of the last Goal_Position write.
    pub last_goal_write: Option<f64>,
}

/// Counters of the emulator.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EmulatorStats {
    pub packets: u64,
    pub replies: u64,
    pub dropped: u64,
    pub corrupted: u64,
    /// Replies replaced by random bytes.
    pub garbage: u64,
    /// Host packets that failed their checksum.
    pub bad_packets: u64,
    /// Bytes dropped because the instruction packet they started stopped part-way (timed out).
    pub abandoned_bytes: u64,
    pub unplugged: bool,
}

const OBSERVED_CAP: usize = 4096;

struct Shared {
    servos: BTreeMap<u8, EmulatedServo>,
    stats: EmulatorStats,
    observed: VecDeque<ObservedPacket>,
    torque: BTreeMap<u8, TorqueRecord>,
    config: EmulatorConfig,
    /// The emulator's clock: packet times are seconds since this instant.
    start: Instant,
}

/// A running emulator.
pub struct EmulatorHandle {
    path: PathBuf,
    link: Option<PathBuf>,
    stop: Arc<AtomicBool>,
    unplug: Arc<AtomicBool>,
    shared: Arc<Mutex<Shared>>,
    thread: Option<JoinHandle<()>>,
}

/// Entry point.
pub struct Emulator;

impl Emulator {
    /// Open a pty and serve it on a background thread.
    pub fn spawn(config: EmulatorConfig) -> Result<EmulatorHandle, EmulatorError> {
        config.validate()?;
        let pty = Pty::open().map_err(EmulatorError::Pty)?;
        let path = pty.path().to_path_buf();
        if let Some(link) = &config.link {
            if link.symlink_metadata().is_ok() {
                std::fs::remove_file(link).map_err(|source| EmulatorError::Link {
                    path: link.display().to_string(),
                    source,
                })?;
            }
            std::os::unix::fs::symlink(&path, link).map_err(|source| EmulatorError::Link {
                path: link.display().to_string(),
                source,
            })?;
        }
        let servos = config
            .ids
            .iter()
            .map(|&id| {
                let mut s = EmulatedServo::new(config.protocol, id, config.dynamics);
                s.forced_error = config.error_bits;
                if let Some(m) = config.model_number {
                    s.set("Model_Number", m as i32);
                }
                s.refresh();
                (id, s)
            })
            .collect();
        let shared = Arc::new(Mutex::new(Shared {
            servos,
            stats: EmulatorStats::default(),
            observed: VecDeque::new(),
            torque: BTreeMap::new(),
            config: config.clone(),
            start: Instant::now(),
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let unplug = Arc::new(AtomicBool::new(false));
        let thread = {
            let (shared, stop, unplug) = (shared.clone(), stop.clone(), unplug.clone());
            std::thread::Builder::new()
                .name("servo-emulator".into())
                .spawn(move || serve(pty, shared, stop, unplug))
                .map_err(EmulatorError::Pty)?
        };
        Ok(EmulatorHandle {
            path,
            link: config.link,
            stop,
            unplug,
            shared,
            thread: Some(thread),
        })
    }
}

impl EmulatorHandle {
    /// The pty device path clients open.
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// The path clients should use: the link if one was made.
    pub fn port(&self) -> String {
        self.link
            .as_ref()
            .unwrap_or(&self.path)
            .display()
            .to_string()
    }

    fn lock(&self) -> MutexGuard<'_, Shared> {
        self.shared.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub fn stats(&self) -> EmulatorStats {
        self.lock().stats.clone()
    }
    /// The instruction packets received so far (the newest 4096).
    pub fn observed(&self) -> Vec<ObservedPacket> {
        self.lock().observed.iter().cloned().collect()
    }
    /// Torque-command record per servo id.
    pub fn torque_records(&self) -> BTreeMap<u8, TorqueRecord> {
        self.lock().torque.clone()
    }
    /// A copy of one servo's state.
    pub fn servo(&self, id: u8) -> Option<EmulatedServo> {
        self.lock().servos.get(&id).cloned()
    }
    /// Change one servo (move it by hand, poke a register).
    pub fn with_servo<R>(&self, id: u8, f: impl FnOnce(&mut EmulatedServo) -> R) -> Option<R> {
        self.lock().servos.get_mut(&id).map(f)
    }
    /// Seconds since the emulator started: the clock of [`ObservedPacket::at`] and
    /// [`TorqueRecord`], for timing what reached the servos against a test's own events.
    pub fn now(&self) -> f64 {
        self.lock().start.elapsed().as_secs_f64()
    }
    /// Replace this fraction of the replies by random bytes from now on.
    pub fn set_garbage_rate(&self, rate: f64) {
        self.lock().config.garbage_rate = rate.clamp(0.0, 1.0);
    }
    /// Change the fault flags while running.
    pub fn set_faults(&self, drop_rate: f64, corrupt_rate: f64, error_bits: u8) {
        let mut s = self.lock();
        s.config.drop_rate = drop_rate;
        s.config.corrupt_rate = corrupt_rate;
        s.config.error_bits = error_bits;
        for servo in s.servos.values_mut() {
            servo.forced_error = error_bits;
            servo.refresh();
        }
    }
    /// Pull the cable now.
    pub fn unplug(&self) {
        self.unplug.store(true, Ordering::SeqCst);
    }
    /// True while the serving thread runs.
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }
    /// Stop serving and remove the link.
    pub fn stop(mut self) {
        self.shutdown();
    }
    fn shutdown(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        if let Some(link) = &self.link {
            if std::fs::read_link(link).ok().as_deref() == Some(self.path.as_path()) {
                let _ = std::fs::remove_file(link);
            }
        }
    }
}

impl Drop for EmulatorHandle {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn serve(pty: Pty, shared: Arc<Mutex<Shared>>, stop: Arc<AtomicBool>, unplug: Arc<AtomicBool>) {
    let (protocol, seed, unplug_after, start) = {
        let s = shared.lock().unwrap_or_else(|p| p.into_inner());
        (
            s.config.protocol,
            s.config.seed,
            s.config.unplug_after,
            s.start,
        )
    };
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut rx = FrameReader::default();
    let mut buf = [0u8; 1024];
    let mut last_step = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        if unplug.load(Ordering::SeqCst) || unplug_after.is_some_and(|d| start.elapsed() >= d) {
            let mut s = shared.lock().unwrap_or_else(|p| p.into_inner());
            s.stats.unplugged = true;
            break; // dropping the pty hangs the client's port up
        }
        let n = match pty.read(&mut buf, Duration::from_millis(2)) {
            Ok(n) => n,
            Err(_) => {
                std::thread::sleep(Duration::from_millis(2));
                0
            }
        };
        rx.push(&buf[..n], Instant::now());
        let mut s = shared.lock().unwrap_or_else(|p| p.into_inner());
        let dt = last_step.elapsed().as_secs_f64();
        last_step = Instant::now();
        for servo in s.servos.values_mut() {
            servo.step(dt);
        }
        loop {
            let frame = match rx.next(protocol, Direction::Instruction) {
                Some(Ok(frame)) => frame,
                Some(Err(_)) => {
                    s.stats.bad_packets += 1;
                    continue;
                }
                // Nothing new arrived: a partial packet that has waited too long is dropped.
                None if n == 0 && rx.expire(Instant::now()) => {
                    s.stats.abandoned_bytes += 1;
                    continue;
                }
                None => break,
            };
            let t = start.elapsed().as_secs_f64();
            let replies = handle(&mut s, &frame, t);
            let mut out = Vec::new();
            for (id, bytes) in replies {
                let delay = return_delay(&s, id);
                if rng.random::<f64>() < s.config.drop_rate {
                    s.stats.dropped += 1;
                    continue;
                }
                let mut bytes = bytes;
                if rng.random::<f64>() < s.config.corrupt_rate && bytes.len() > 2 {
                    let i = rng.random_range(2..bytes.len());
                    bytes[i] ^= 1 << rng.random_range(0..8);
                    s.stats.corrupted += 1;
                }
                if rng.random::<f64>() < s.config.garbage_rate {
                    rng.fill(&mut bytes[..]);
                    s.stats.garbage += 1;
                }
                s.stats.replies += 1;
                if !delay.is_zero() {
                    // Flush earlier replies, then wait this servo's return delay.
                    let _ = pty.write_all(&out);
                    out.clear();
                    std::thread::sleep(delay);
                }
                out.extend_from_slice(&bytes);
            }
            if !out.is_empty() {
                let _ = pty.write_all(&out);
            }
        }
    }
}

fn return_delay(s: &Shared, id: u8) -> Duration {
    let units = s
        .servos
        .get(&id)
        .map(|sv| sv.get("Return_Delay_Time"))
        .unwrap_or(0);
    Duration::from_micros(2 * units.max(0) as u64)
}

/// Execute one instruction; returns the status packets to send, in order.
fn handle(s: &mut Shared, f: &Frame, t: f64) -> Vec<(u8, Vec<u8>)> {
    let protocol = s.config.protocol;
    s.stats.packets += 1;
    if s.observed.len() == OBSERVED_CAP {
        s.observed.pop_front();
    }
    s.observed.push_back(ObservedPacket {
        at: t,
        id: f.id,
        instruction: f.code,
        params: f.params.clone(),
    });
    let Some(op) = Op::from_code(f.code) else {
        // Unknown instruction: Dynamixel answers "instruction error", Feetech stays silent.
        return match (protocol, s.servos.get(&f.id)) {
            (Protocol::Dynamixel, Some(_)) => status(protocol, f.id, 0x02, &[])
                .map(|p| (f.id, p))
                .into_iter()
                .collect(),
            _ => Vec::new(),
        };
    };
    let targets: Vec<u8> = if f.id == BROADCAST_ID {
        s.servos.keys().copied().collect()
    } else if s.servos.contains_key(&f.id) {
        vec![f.id]
    } else {
        return Vec::new();
    };
    let broadcast = f.id == BROADCAST_ID;
    let mut out = Vec::new();
    match op {
        Op::Ping => {
            for id in targets {
                let sv = &s.servos[&id];
                let data = match protocol {
                    Protocol::Feetech => Vec::new(),
                    Protocol::Dynamixel => {
                        let mut d = sv.read(0, 2);
                        d.push(sv.mem[6]);
                        d
                    }
                };
                out.extend(status(protocol, id, sv.status_error(), &data).map(|p| (id, p)));
            }
        }
        Op::Read => {
            let Some((addr, len, _)) = protocol.split_addr_len(&f.params) else {
                return error_reply(s, protocol, &targets, broadcast);
            };
            for id in targets.into_iter().filter(|_| !broadcast) {
                let sv = &s.servos[&id];
                out.extend(
                    status(protocol, id, sv.status_error(), &sv.read(addr, len)).map(|p| (id, p)),
                );
            }
        }
        Op::Write | Op::RegWrite => {
            let Some((addr, data)) = protocol.split_addr(&f.params) else {
                return error_reply(s, protocol, &targets, broadcast);
            };
            for id in targets {
                let result = apply_write(s, id, addr, data, t);
                // A new ID takes effect after this reply, which still carries the old one.
                let (now_at, moved) = take_new_id(s, id);
                let sv = &s.servos[&now_at];
                let replies =
                    sv.get("Response_Status_Level") != 0 || protocol == Protocol::Dynamixel;
                if !broadcast && replies {
                    let err = match (result, moved, protocol) {
                        (WriteResult::AccessError, _, Protocol::Dynamixel) => 0x07,
                        (_, IdChange::Refused, Protocol::Dynamixel) => 0x04,
                        _ => sv.status_error(),
                    };
                    out.extend(status(protocol, id, err, &[]).map(|p| (id, p)));
                }
            }
        }
        Op::Action => {}
        Op::SyncRead => {
            let Some((addr, len, ids)) = protocol.split_addr_len(&f.params) else {
                return Vec::new();
            };
            for &id in ids {
                if let Some(sv) = s.servos.get(&id) {
                    out.extend(
                        status(protocol, id, sv.status_error(), &sv.read(addr, len))
                            .map(|p| (id, p)),
                    );
                }
            }
        }
        Op::SyncWrite => {
            let Some((addr, len, rest)) = protocol.split_addr_len(&f.params) else {
                return Vec::new();
            };
            let item = 1 + len as usize;
            if len == 0 || rest.len() % item != 0 {
                return Vec::new();
            }
            for chunk in rest.chunks(item) {
                if s.servos.contains_key(&chunk[0]) {
                    apply_write(s, chunk[0], addr, &chunk[1..], t);
                    take_new_id(s, chunk[0]);
                }
            }
        }
    }
    out
}

fn error_reply(
    s: &Shared,
    protocol: Protocol,
    targets: &[u8],
    broadcast: bool,
) -> Vec<(u8, Vec<u8>)> {
    if broadcast || protocol == Protocol::Feetech {
        return Vec::new();
    }
    targets
        .iter()
        .filter(|id| s.servos.contains_key(id))
        .filter_map(|&id| status(protocol, id, 0x05, &[]).map(|p| (id, p)))
        .collect()
}

fn apply_write(s: &mut Shared, id: u8, addr: u16, data: &[u8], t: f64) -> WriteResult {
    let Some(sv) = s.servos.get_mut(&id) else {
        return WriteResult::AccessError;
    };
    let torque_addr = sv
        .table()
        .iter()
        .find(|r| r.name == "Torque_Enable")
        .map(|r| r.addr);
    let goal_addr = sv
        .table()
        .iter()
        .find(|r| r.name == "Goal_Position")
        .map(|r| r.addr);
    let result = sv.write(addr, data);
    if result != WriteResult::Ok {
        return result;
    }
    let covers = |a: Option<u16>| {
        a.and_then(|a| a.checked_sub(addr))
            .filter(|&o| (o as usize) < data.len())
    };
    let rec = s.torque.entry(id).or_default();
    if let Some(o) = covers(torque_addr) {
        rec.last_torque_write = Some((data[o as usize], t));
        if data[o as usize] == 0 {
            rec.goal_writes_after_torque_off = 0;
        }
    }
    if covers(goal_addr).is_some() {
        rec.last_goal_write = Some(t);
        if matches!(rec.last_torque_write, Some((0, _))) {
            rec.goal_writes_after_torque_off += 1;
        }
    }
    result
}

/// What a write did to a servo's ID register.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum IdChange {
    Unchanged,
    Moved,
    /// Out of range, or another emulated servo has it: the register is put back.
    Refused,
}

/// After a write to servo `id`: if its ID register now holds another id, the servo answers
/// under that id from the next packet on. Returns the servo's id now and what happened. The
/// emulator holds one servo per id, so an id already in use is refused (a real bus would
/// have two servos answering at once).
fn take_new_id(s: &mut Shared, id: u8) -> (u8, IdChange) {
    let protocol = s.config.protocol;
    let Some(sv) = s.servos.get_mut(&id) else {
        return (id, IdChange::Unchanged);
    };
    let new = sv.get("ID");
    if new == id as i32 {
        return (id, IdChange::Unchanged);
    }
    let max = match protocol {
        Protocol::Feetech => 0xFD,
        Protocol::Dynamixel => 0xFC,
    };
    let free = (0..=max).contains(&new) && !s.servos.contains_key(&(new as u8));
    if !free {
        if let Some(sv) = s.servos.get_mut(&id) {
            sv.set("ID", id as i32);
        }
        return (id, IdChange::Refused);
    }
    let new = new as u8;
    if let Some(mut sv) = s.servos.remove(&id) {
        sv.id = new;
        s.servos.insert(new, sv);
    }
    if let Some(rec) = s.torque.remove(&id) {
        s.torque.insert(new, rec);
    }
    (new, IdChange::Moved)
}

fn status(protocol: Protocol, id: u8, err: u8, data: &[u8]) -> Option<Vec<u8>> {
    protocol.status(id, err, data)
}
