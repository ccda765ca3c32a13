//! Control: the loop that owns the bench, the safety state machine and watchdogs, the modes
//! (teleop, record, replay, policy), pre-flight checks and trial scoring.

pub mod snapshot;

pub use snapshot::{Command, Snapshot};
