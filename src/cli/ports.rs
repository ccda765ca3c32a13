//! `pact ports`: list serial ports (stable by-id paths first), ping servo ids on each with both
//! protocols at the usual baud rates, and say which arm each looks like.

use std::time::Duration;

use pact::robot::emulator::parse_ids;
use pact::robot::scan::{guess_arm, list_ports, probe_port};

/// Arguments of `pact ports`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Probe only this port (any path, e.g. an emulator's pty).
    #[arg(long)]
    pub port: Option<String>,
    /// Servo ids to ping.
    #[arg(long, default_value = "1-6")]
    pub ids: String,
    /// Reply deadline per ping, milliseconds.
    #[arg(long, default_value_t = 15)]
    pub timeout_ms: u64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let ids = parse_ids(&args.ids).map_err(anyhow::Error::msg)?;
    let ports: Vec<(String, String)> = match args.port {
        Some(p) => vec![(p.clone(), String::new())],
        None => list_ports()
            .into_iter()
            .map(|p| (p.path, p.description))
            .collect(),
    };
    if ports.is_empty() {
        println!("no serial ports found: plug in the arm's USB adapter (on Linux your user must be in the `dialout` group)");
        return Ok(());
    }
    let timeout = Duration::from_millis(args.timeout_ms.max(1));
    for (path, description) in ports {
        println!("{path}  {description}");
        match probe_port(&path, &ids, timeout) {
            Err(e) => println!("    cannot open: {e}"),
            Ok(None) => println!(
                "    no servo answered ids {ids:?} (Feetech or Dynamixel, usual baud rates)"
            ),
            Ok(Some(r)) => {
                let list: Vec<String> = r
                    .servos
                    .iter()
                    .map(|s| format!("{}:{}", s.id, s.model))
                    .collect();
                println!(
                    "    {} at {} baud: id:model {}",
                    r.protocol.name(),
                    r.baud,
                    list.join(" ")
                );
                println!("    looks like: {}", guess_arm(&r));
            }
        }
    }
    Ok(())
}
