//! Control: the loop that owns the bench, the safety state machine and watchdogs, the modes
//! (teleop, record, replay, policy), pre-flight checks and trial scoring.

pub mod clamp;
pub mod preflight;
pub mod safety;
pub mod scoring;
pub mod snapshot;
pub mod trials;
pub mod watchdog;

pub use snapshot::{Command, Snapshot};
