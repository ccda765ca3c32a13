//! The serial bus against the in-process emulator through a real pty: ping, read, write,
//! sync read/write for both protocols, and the fault flags (drop, corrupt, error bits, unplug).

use std::time::Duration;

use pact::robot::bus::{Bus, BusConfig};
use pact::robot::emulator::{Emulator, EmulatorConfig, EmulatorHandle};
use pact::robot::protocol::Protocol;
use pact::robot::RobotError;

const IDS: [u8; 6] = [1, 2, 3, 4, 5, 6];

fn start(protocol: Protocol, tweak: impl FnOnce(&mut EmulatorConfig)) -> (EmulatorHandle, Bus) {
    let mut cfg = EmulatorConfig::new(protocol, IDS.to_vec());
    tweak(&mut cfg);
    let emu = Emulator::spawn(cfg).expect("emulator");
    let bus = Bus::open(
        &emu.port(),
        1_000_000,
        protocol,
        BusConfig {
            timeout: Duration::from_millis(20),
            retries: 2,
        },
    )
    .expect("open pty");
    (emu, bus)
}

#[test]
fn feetech_ping_read_write_sync() {
    let (emu, mut bus) = start(Protocol::Feetech, |_| {});
    for id in IDS {
        assert_eq!(bus.ping(id).unwrap().error, 0);
    }
    assert!(matches!(
        bus.ping(9),
        Err(RobotError::Timeout { id: 9, .. })
    ));
    let model = bus.read(1, 3, 2).unwrap();
    assert_eq!(u16::from_le_bytes([model.data[0], model.data[1]]), 777);
    bus.write(3, 40, &[1]).unwrap();
    assert_eq!(emu.servo(3).unwrap().get("Torque_Enable"), 1);
    let goals: [u16; 6] = [2048, 1024, 3072, 2047, 100, 4000];
    let data: Vec<[u8; 2]> = goals.iter().map(|g| g.to_le_bytes()).collect();
    let items: Vec<(u8, &[u8])> = IDS
        .iter()
        .copied()
        .zip(data.iter().map(|d| &d[..]))
        .collect();
    bus.sync_write(42, 2, &items).unwrap();
    let back = bus.sync_read(&IDS, 42, 2).unwrap();
    let got: Vec<u16> = back
        .iter()
        .map(|s| u16::from_le_bytes([s.data[0], s.data[1]]))
        .collect();
    assert_eq!(got, goals);
    // Servo 3 has torque on and moves toward its goal; the others stay at 2048.
    std::thread::sleep(Duration::from_millis(700));
    let pos = bus.sync_read(&IDS, 56, 2).unwrap();
    let p: Vec<u16> = pos
        .iter()
        .map(|s| u16::from_le_bytes([s.data[0], s.data[1]]))
        .collect();
    assert!((p[2] as i32 - 3072).abs() < 30, "servo 3 at {}", p[2]);
    assert_eq!(p[0], 2048);
    assert_eq!(p[4], 2048, "torque off: goal ignored");
    assert_eq!(bus.counters(9).timeouts, 3);
}

#[test]
fn dynamixel_ping_read_write_sync() {
    let (emu, mut bus) = start(Protocol::Dynamixel, |_| {});
    let ping = bus.ping(2).unwrap();
    assert_eq!(u16::from_le_bytes([ping.data[0], ping.data[1]]), 1200);
    bus.write(1, 64, &[1]).unwrap();
    // EEPROM with torque on: access error.
    assert_eq!(
        bus.write(1, 11, &[4]),
        Err(RobotError::ServoStatus { id: 1, bits: 0x07 })
    );
    let items: Vec<(u8, Vec<u8>)> = IDS
        .iter()
        .map(|&id| (id, (1000 + id as i32 * 100).to_le_bytes().to_vec()))
        .collect();
    let refs: Vec<(u8, &[u8])> = items.iter().map(|(i, d)| (*i, d.as_slice())).collect();
    bus.sync_write(116, 4, &refs).unwrap();
    let back = bus.sync_read(&IDS, 116, 4).unwrap();
    for (id, st) in IDS.iter().zip(&back) {
        assert_eq!(
            i32::from_le_bytes(st.data[..4].try_into().unwrap()),
            1000 + *id as i32 * 100
        );
    }
    std::thread::sleep(Duration::from_millis(700));
    let p = bus.read(1, 132, 4).unwrap();
    assert!((i32::from_le_bytes(p.data[..4].try_into().unwrap()) - 1100).abs() < 30);
    assert_eq!(
        emu.torque_records()[&1].last_torque_write.map(|t| t.0),
        Some(1)
    );
}

#[test]
fn dropped_and_corrupted_replies_are_retried_and_counted() {
    let (emu, mut bus) = start(Protocol::Feetech, |c| {
        c.drop_rate = 0.2;
        c.corrupt_rate = 0.2;
        c.seed = 7;
    });
    let mut ok = 0;
    for _ in 0..40 {
        if bus.sync_read(&IDS, 56, 2).is_ok() {
            ok += 1;
        }
    }
    let stats = emu.stats();
    assert!(stats.dropped > 0 && stats.corrupted > 0, "{stats:?}");
    let errors: u64 = IDS.iter().map(|&id| bus.counters(id).total()).sum();
    assert!(errors > 0);
    assert!(ok > 0, "retries recover some reads");
}

#[test]
fn total_drop_is_a_typed_timeout() {
    let (_emu, mut bus) = start(Protocol::Dynamixel, |c| c.drop_rate = 1.0);
    assert!(matches!(
        bus.sync_read(&IDS, 132, 4),
        Err(RobotError::Timeout { id: 1, .. })
    ));
    assert!(matches!(
        bus.read(4, 132, 4),
        Err(RobotError::Timeout { id: 4, .. })
    ));
    assert_eq!(bus.counters(4).timeouts, 3 + 3);
}

#[test]
fn error_bits_reach_the_host() {
    let (_emu, mut bus) = start(Protocol::Feetech, |c| c.error_bits = 0x20);
    let st = bus.sync_read(&IDS, 56, 2).unwrap();
    assert!(st.iter().all(|s| s.error == 0x20));
    assert_eq!(
        bus.write(1, 40, &[1]),
        Err(RobotError::ServoStatus { id: 1, bits: 0x20 })
    );
    assert_eq!(bus.counters(1).last_error_bits, 0x20);
    assert!(bus.counters(1).status >= 2);
}

#[test]
fn unplug_is_a_disconnect() {
    let (emu, mut bus) = start(Protocol::Feetech, |c| {
        c.unplug_after = Some(Duration::from_millis(150))
    });
    assert!(bus.sync_read(&IDS, 56, 2).is_ok());
    std::thread::sleep(Duration::from_millis(250));
    assert!(emu.stats().unplugged);
    let mut saw_disconnect = false;
    for _ in 0..3 {
        if let Err(RobotError::Disconnected(_)) = bus.sync_read(&IDS, 56, 2) {
            saw_disconnect = true;
            break;
        }
    }
    assert!(saw_disconnect);
    assert!(matches!(bus.ping(1), Err(RobotError::Disconnected(_))));
}

#[test]
fn emulator_records_goal_writes_after_torque_off() {
    let (emu, mut bus) = start(Protocol::Feetech, |_| {});
    bus.write(2, 40, &[1]).unwrap();
    bus.write(2, 42, &2100u16.to_le_bytes()).unwrap();
    bus.write(2, 40, &[0]).unwrap();
    let two = 2100u16.to_le_bytes();
    bus.sync_write(42, 2, &[(2, &two[..]), (3, &two[..])])
        .unwrap();
    bus.ping(2).unwrap(); // the sync write has no reply: a ping orders it before the check
    let rec = emu.torque_records();
    let r2 = &rec[&2];
    assert_eq!(r2.last_torque_write.map(|t| t.0), Some(0));
    assert_eq!(r2.goal_writes_after_torque_off, 1);
    assert!(r2.last_goal_write.unwrap() >= r2.last_torque_write.unwrap().1);
    assert_eq!(
        rec[&3].last_torque_write, None,
        "servo 3 never got a torque command"
    );
    let seen = emu.observed();
    assert!(seen.iter().any(|p| p.id == 0xFE && p.instruction == 0x83));
}

/// Bytes of a packet cut off after its header, whose length field promises far more.
fn cut_off_packet(protocol: Protocol) -> Vec<u8> {
    match protocol {
        // LEN 240: 244 bytes would complete it.
        Protocol::Feetech => vec![0xFF, 0xFF, 0x01, 0xF0, 0x03, 0x2A],
        // LEN 0x0200: 519 bytes would complete it.
        Protocol::Dynamixel => vec![0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x00, 0x02, 0x03],
    }
}

#[test]
fn the_emulator_drops_a_cut_off_packet_after_the_packet_timeout() {
    use std::io::Write;
    for protocol in [Protocol::Feetech, Protocol::Dynamixel] {
        let emu = Emulator::spawn(EmulatorConfig::new(protocol, IDS.to_vec())).unwrap();
        {
            let mut raw = serialport::new(emu.port(), 1_000_000)
                .timeout(Duration::from_millis(50))
                .open()
                .unwrap();
            raw.write_all(&cut_off_packet(protocol)).unwrap();
            raw.flush().unwrap();
        }
        // A ping right behind it: without the timeout its bytes would be swallowed into the
        // cut-off packet and the servos would stay deaf.
        let mut bus = Bus::open(
            &emu.port(),
            1_000_000,
            protocol,
            BusConfig {
                timeout: Duration::from_millis(300),
                retries: 0,
            },
        )
        .unwrap();
        bus.ping(1)
            .unwrap_or_else(|e| panic!("{protocol:?}: the servos stayed deaf: {e}"));
        assert!(emu.stats().abandoned_bytes > 0, "{protocol:?}");
        assert_eq!(emu.stats().bad_packets, 0, "{protocol:?}");
    }
}

/// A transport that answers every packet with fixed bytes, all at once.
struct Scripted {
    reply: Vec<u8>,
    queued: Vec<u8>,
}

impl pact::robot::bus::Transport for Scripted {
    fn send(&mut self, _bytes: &[u8]) -> std::io::Result<()> {
        self.queued = self.reply.clone();
        Ok(())
    }
    fn recv(&mut self, buf: &mut [u8], timeout: Duration) -> std::io::Result<usize> {
        if self.queued.is_empty() {
            std::thread::sleep(timeout);
            return Ok(0);
        }
        let n = self.queued.len().min(buf.len());
        buf[..n].copy_from_slice(&self.queued[..n]);
        self.queued.drain(..n);
        Ok(n)
    }
    fn clear_input(&mut self) -> std::io::Result<()> {
        self.queued.clear();
        Ok(())
    }
}

#[test]
fn the_host_resynchronises_after_a_cut_off_reply_header() {
    for protocol in [Protocol::Feetech, Protocol::Dynamixel] {
        // A status header promising a long packet, then the real reply straight behind it.
        let mut reply = cut_off_packet(protocol);
        if protocol == Protocol::Dynamixel {
            reply[7] = 0x55; // a status packet's instruction byte
        }
        let data: &[u8] = match protocol {
            Protocol::Feetech => &[],
            Protocol::Dynamixel => &[0xB0, 0x04, 0x2E],
        };
        reply.extend(protocol.status(1, 0, data).unwrap());
        let transport = Scripted {
            reply,
            queued: Vec::new(),
        };
        let config = BusConfig {
            timeout: Duration::from_millis(300),
            retries: 0,
        };
        let mut bus = Bus::with_transport(Box::new(transport), protocol, config, "scripted");
        let started = std::time::Instant::now();
        let st = bus
            .ping(1)
            .unwrap_or_else(|e| panic!("{protocol:?}: reply lost behind the cut-off header: {e}"));
        assert_eq!(st.data, data, "{protocol:?}");
        assert!(
            started.elapsed() < Duration::from_millis(300),
            "{protocol:?}"
        );
    }
}

#[test]
fn a_new_id_is_honoured_and_a_taken_one_refused() {
    for (protocol, id_addr) in [(Protocol::Feetech, 5), (Protocol::Dynamixel, 7)] {
        let (emu, mut bus) = start(protocol, |_| {});
        bus.write(1, id_addr, &[9])
            .unwrap_or_else(|e| panic!("{protocol:?}: the write is acknowledged: {e}"));
        bus.ping(9)
            .unwrap_or_else(|e| panic!("{protocol:?}: servo answers at its new id: {e}"));
        assert!(
            matches!(
                bus.probe(1, Duration::from_millis(30)),
                Err(RobotError::Timeout { id: 1, .. })
            ),
            "{protocol:?}: nothing answers at the old id"
        );
        let model = bus.read(9, if protocol == Protocol::Feetech { 3 } else { 0 }, 2);
        assert!(model.is_ok(), "{protocol:?}: {model:?}");
        assert_eq!(emu.servo(9).map(|s| s.get("ID")), Some(9));
        assert!(emu.servo(1).is_none());
        // Another servo's id: the emulator holds one servo per id and refuses it.
        let taken = bus.write(2, id_addr, &[3]);
        if protocol == Protocol::Dynamixel {
            assert_eq!(taken, Err(RobotError::ServoStatus { id: 2, bits: 0x04 }));
        }
        assert!(bus.ping(2).is_ok(), "{protocol:?}: servo 2 keeps its id");
        assert_eq!(emu.servo(2).map(|s| s.get("ID")), Some(2));
    }
}
