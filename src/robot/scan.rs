//! Port discovery: list serial ports (stable `/dev/serial/by-id` paths first), probe servo ids
//! on each with both protocols at the usual baud rates, and say which arm it looks like.

use std::path::PathBuf;
use std::time::Duration;

use super::bus::{Bus, BusConfig};
use super::dynamixel::table::{XL330_M077, XL330_M288, XL430_W250};
use super::feetech::table::STS3215_MODEL;
use super::protocol::Protocol;

/// A serial port that may host an arm.
#[derive(Debug, Clone, PartialEq)]
pub struct PortInfo {
    /// Path to open (the by-id link when there is one).
    pub path: String,
    /// Device it resolves to.
    pub device: String,
    pub description: String,
}

/// Serial ports, by-id links first, then the remaining devices.
pub fn list_ports() -> Vec<PortInfo> {
    let mut out: Vec<PortInfo> = Vec::new();
    if let Ok(dir) = std::fs::read_dir("/dev/serial/by-id") {
        let mut links: Vec<PathBuf> = dir.flatten().map(|e| e.path()).collect();
        links.sort();
        for l in links {
            let device = std::fs::canonicalize(&l)
                .map(|p| p.display().to_string())
                .unwrap_or_default();
            out.push(PortInfo {
                path: l.display().to_string(),
                device,
                description: l
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
            });
        }
    }
    if let Ok(ports) = serialport::available_ports() {
        for p in ports {
            if out.iter().any(|o| o.device == p.port_name) {
                continue;
            }
            let description = match &p.port_type {
                serialport::SerialPortType::UsbPort(u) => format!(
                    "USB {:04x}:{:04x} {}",
                    u.vid,
                    u.pid,
                    u.product.clone().unwrap_or_default()
                ),
                other => format!("{other:?}"),
            };
            out.push(PortInfo {
                path: p.port_name.clone(),
                device: p.port_name,
                description,
            });
        }
    }
    out
}

/// One servo that answered.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Found {
    pub id: u8,
    pub model: u16,
}

/// What answered on one port at one protocol and baud rate.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProbeResult {
    pub protocol: Protocol,
    pub baud: u32,
    pub servos: Vec<Found>,
}

/// The baud rates tried per protocol (factory and LeRobot's setting first).
pub fn baud_rates(protocol: Protocol) -> &'static [u32] {
    match protocol {
        Protocol::Feetech => &[1_000_000, 500_000, 115_200],
        Protocol::Dynamixel => &[1_000_000, 57_600, 2_000_000],
    }
}

/// Probe `ids` on `path` with every protocol and baud rate; stops at the first combination
/// where servos answer. `Err` only when the port cannot be opened.
pub fn probe_port(
    path: &str,
    ids: &[u8],
    timeout: Duration,
) -> Result<Option<ProbeResult>, String> {
    for protocol in [Protocol::Feetech, Protocol::Dynamixel] {
        for &baud in baud_rates(protocol) {
            let mut bus = Bus::open(
                path,
                baud,
                protocol,
                BusConfig {
                    timeout,
                    retries: 0,
                },
            )
            .map_err(|e| e.to_string())?;
            let mut servos = Vec::new();
            for &id in ids {
                let Ok(st) = bus.probe(id, timeout) else {
                    continue;
                };
                let model = match protocol {
                    Protocol::Dynamixel if st.data.len() >= 2 => {
                        u16::from_le_bytes([st.data[0], st.data[1]])
                    }
                    _ => bus
                        .read(id, 3, 2)
                        .ok()
                        .filter(|s| s.data.len() == 2)
                        .map(|s| u16::from_le_bytes([s.data[0], s.data[1]]))
                        .unwrap_or(0),
                };
                servos.push(Found { id, model });
            }
            if !servos.is_empty() {
                return Ok(Some(ProbeResult {
                    protocol,
                    baud,
                    servos,
                }));
            }
        }
    }
    Ok(None)
}

/// A human guess of which arm a probe result is.
pub fn guess_arm(r: &ProbeResult) -> String {
    let n = r.servos.len();
    let all = |m: &[u16]| r.servos.iter().all(|s| m.contains(&s.model));
    let ids_ok = r.servos.iter().map(|s| s.id).collect::<Vec<_>>() == [1, 2, 3, 4, 5, 6];
    let arm = match r.protocol {
        Protocol::Feetech if all(&[STS3215_MODEL]) => {
            "SO-100/SO-101 arm (STS3215; leader or follower: see the gearing label)"
        }
        Protocol::Dynamixel if all(&[XL330_M077]) => "Koch leader (XL330-M077)",
        Protocol::Dynamixel if all(&[XL430_W250, XL330_M288]) => {
            "Koch follower (XL430-W250 / XL330-M288)"
        }
        Protocol::Feetech => "Feetech servos of another model",
        Protocol::Dynamixel => "Dynamixel servos of another model",
    };
    if ids_ok {
        arm.to_string()
    } else {
        format!("{arm}, but {n} servo(s) answered instead of ids 1–6: set the missing ids up")
    }
}
