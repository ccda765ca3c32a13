//! Subcommand front ends: argument parsing, progress output and error context. The work
//! itself lives in the library modules.

pub mod calibrate;
pub mod cameras;
pub mod console;
pub mod dataset;
pub mod emulate;
pub mod eval;
pub mod experiment;
pub mod models;
pub mod policy;
pub mod ports;
pub mod record;
pub mod replay;
pub mod saliency;
pub mod sim;
pub mod train;
