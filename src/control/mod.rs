//! Control: the loop that owns the bench, the safety state machine and watchdogs, the modes
//! (teleop, record, replay, policy), pre-flight checks, trial scoring and the console's
//! calibration procedure.

pub mod bench;
pub mod clamp;
#[path = "loop/mod.rs"]
pub mod control_loop;
pub mod eval;
pub mod events;
pub mod guard;
pub mod modes;
pub mod preflight;
pub mod runner;
pub mod safety;
pub mod saliency_probe;
pub mod scoring;
pub mod signals;
pub mod snapshot;
pub mod trials;
pub mod watchdog;
pub mod wiring;

pub use control_loop::{
    spawn, spawn_with, ControlError, ControlHandle, ControlLoop, ControlOptions,
};
pub use snapshot::{Command, Snapshot};
