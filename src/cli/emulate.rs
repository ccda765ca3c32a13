//! `pact emulate`: serve an emulated Feetech or Dynamixel servo chain on a pseudo-terminal
//! until Ctrl-C, printing the device path (and making a symlink) for clients to open.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context;
use pact::robot::emulator::{parse_ids, Emulator, EmulatorConfig};
use pact::robot::protocol::Protocol;

/// Which protocol to emulate.
#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum BusKind {
    Feetech,
    Dynamixel,
}

/// Arguments of `pact emulate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Servo protocol: feetech (SO-100/SO-101, STS3215) or dynamixel (Koch, Protocol 2.0).
    #[arg(long, value_enum)]
    pub bus: BusKind,
    /// Servo ids on the bus, e.g. `1-6` or `1,2,3`.
    #[arg(long, default_value = "1-6", value_parser = parse_id_list)]
    pub ids: IdList,
    /// Make a symlink at this path pointing at the pty (e.g. /tmp/so101).
    #[arg(long)]
    pub link: Option<PathBuf>,
    /// Probability (0–1) that a servo does not answer a packet.
    #[arg(long, default_value_t = 0.0)]
    pub drop_rate: f64,
    /// Probability (0–1) that a reply has one bit flipped.
    #[arg(long, default_value_t = 0.0)]
    pub corrupt_rate: f64,
    /// Probability (0–1) that a reply is replaced by random bytes.
    #[arg(long, default_value_t = 0.0)]
    pub garbage_rate: f64,
    /// Error bits every servo reports, e.g. 0x20 (overload) or 0x04 (overheat).
    #[arg(long, default_value = "0", value_parser = parse_byte)]
    pub error_bits: u8,
    /// Close the pty after this many seconds, as if the cable were pulled.
    #[arg(long)]
    pub unplug_after: Option<f64>,
    /// Model number every servo reports (default 777 STS3215 / 1200 XL330-M288).
    #[arg(long)]
    pub model: Option<u16>,
    /// Seed of the fault injection.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// A parsed `--ids` list.
#[derive(Clone, Debug)]
pub struct IdList(pub Vec<u8>);

fn parse_id_list(s: &str) -> Result<IdList, String> {
    parse_ids(s).map(IdList)
}

fn parse_byte(s: &str) -> Result<u8, String> {
    let r = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(h) => u8::from_str_radix(h, 16),
        None => s.parse(),
    };
    r.map_err(|_| format!("`{s}` is not a byte; use e.g. 32 or 0x20"))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let protocol = match args.bus {
        BusKind::Feetech => Protocol::Feetech,
        BusKind::Dynamixel => Protocol::Dynamixel,
    };
    let mut cfg = EmulatorConfig::new(protocol, args.ids.0.clone());
    cfg.link = args.link.clone();
    cfg.drop_rate = args.drop_rate;
    cfg.corrupt_rate = args.corrupt_rate;
    cfg.garbage_rate = args.garbage_rate;
    cfg.error_bits = args.error_bits;
    cfg.model_number = args.model;
    cfg.seed = args.seed;
    if let Some(s) = args.unplug_after {
        anyhow::ensure!(
            s.is_finite() && s >= 0.0,
            "--unplug-after must be a number of seconds >= 0"
        );
        cfg.unplug_after = Some(Duration::from_secs_f64(s));
    }
    let emu = Emulator::spawn(cfg).context("starting the emulator")?;
    println!("{}", emu.path().display());
    match &args.link {
        Some(l) => eprintln!(
            "emulating {} servos {:?} on {} (link {})",
            protocol.name(),
            args.ids.0,
            emu.path().display(),
            l.display()
        ),
        None => eprintln!(
            "emulating {} servos {:?} on {}",
            protocol.name(),
            args.ids.0,
            emu.path().display()
        ),
    }
    eprintln!("Ctrl-C to stop");
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone()).context("installing the signal handler")?;
    }
    while !stop.load(Ordering::SeqCst) && emu.is_running() {
        std::thread::sleep(Duration::from_millis(50));
    }
    let stats = emu.stats();
    eprintln!(
        "stopped: {} packets, {} replies, {} dropped, {} corrupted{}",
        stats.packets,
        stats.replies,
        stats.dropped,
        stats.corrupted,
        if stats.unplugged { ", unplugged" } else { "" }
    );
    emu.stop();
    Ok(())
}
