//! Bus round-trip cost against the pty emulator: one control tick = SYNC_READ Present_Position
//! of 6 servos + SYNC_WRITE Goal_Position of 6 servos, for Feetech and Dynamixel. Criterion
//! reports the mean; a plain loop of 2000 ticks first prints p50 / p99 / max (goal: p99 < 2 ms).

use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use pact::robot::bus::{Bus, BusConfig};
use pact::robot::emulator::{Emulator, EmulatorConfig, EmulatorHandle};
use pact::robot::protocol::Protocol;

const IDS: [u8; 6] = [1, 2, 3, 4, 5, 6];

fn setup(protocol: Protocol) -> (EmulatorHandle, Bus) {
    let emu = Emulator::spawn(EmulatorConfig::new(protocol, IDS.to_vec())).expect("emulator");
    let mut bus =
        Bus::open(&emu.port(), 1_000_000, protocol, BusConfig::default()).expect("open pty");
    // Return_Delay_Time = 0, as the arms' configure step writes (Dynamixel's factory 250 =
    // 500 µs per servo would otherwise add 3 ms to every sync read of six).
    let rdt = match protocol {
        Protocol::Feetech => 7,
        Protocol::Dynamixel => 9,
    };
    for id in IDS {
        bus.write(id, rdt, &[0]).expect("write Return_Delay_Time");
    }
    (emu, bus)
}

fn tick(bus: &mut Bus, protocol: Protocol, k: u32) {
    let (pos_addr, goal_addr, size) = match protocol {
        Protocol::Feetech => (56, 42, 2u16),
        Protocol::Dynamixel => (132, 116, 4u16),
    };
    let st = bus.sync_read(&IDS, pos_addr, size).expect("sync read");
    assert_eq!(st.len(), 6);
    let goal = 2000 + (k % 100);
    let bytes = goal.to_le_bytes();
    let items: Vec<(u8, &[u8])> = IDS
        .iter()
        .map(|&id| (id, &bytes[..size as usize]))
        .collect();
    bus.sync_write(goal_addr, size, &items).expect("sync write");
}

fn percentiles(protocol: Protocol) {
    let (_emu, mut bus) = setup(protocol);
    let mut samples: Vec<Duration> = Vec::with_capacity(2000);
    for k in 0..2200u32 {
        let t = Instant::now();
        tick(&mut bus, protocol, k);
        if k >= 200 {
            samples.push(t.elapsed());
        }
    }
    samples.sort();
    let at = |q: f64| samples[((samples.len() as f64 - 1.0) * q) as usize];
    println!(
        "{} sync_read+sync_write x6: p50 {:?}  p99 {:?}  max {:?}  (n={})",
        protocol.name(),
        at(0.5),
        at(0.99),
        samples[samples.len() - 1],
        samples.len()
    );
}

fn bench(c: &mut Criterion) {
    for protocol in [Protocol::Feetech, Protocol::Dynamixel] {
        percentiles(protocol);
        let (_emu, mut bus) = setup(protocol);
        let mut k = 0;
        c.bench_function(&format!("{}_sync_read_write_6", protocol.name()), |b| {
            b.iter(|| {
                k += 1;
                tick(&mut bus, protocol, k)
            })
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(50).measurement_time(Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
