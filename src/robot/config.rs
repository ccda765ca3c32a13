//! The robot's own configuration types, as a session profile names them: which backend a
//! session drives and how a real arm on a serial bus is reached (`[robot]` / `[leader]`).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// Which robot backend a session drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BackendKind {
    Sim,
    So100,
    So101,
    Koch,
}

impl BackendKind {
    pub fn label(&self) -> &'static str {
        match self {
            BackendKind::Sim => "sim",
            BackendKind::So100 => "so100",
            BackendKind::So101 => "so101",
            BackendKind::Koch => "koch",
        }
    }
}

/// `[robot]` / `[leader]`: a real arm on a serial bus.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmConfig {
    /// Serial port (prefer the stable /dev/serial/by-id/... path).
    pub port: String,
    /// Calibration id: the file `<id>.json` in the calibration directory.
    pub id: String,
    /// Override of LeRobot's calibration directory.
    #[serde(default)]
    pub calibration_dir: Option<PathBuf>,
    #[serde(default = "default_baud")]
    pub baud: u32,
}

fn default_baud() -> u32 {
    1_000_000
}
