//! pact: an operator console for low-cost imitation-learning robot arms.
//!
//! Layers, with dependencies pointing one way: `ui` → `control` → `robot` / `policy` /
//! `dataset` / `camera`. Nothing below `ui` knows it exists.

pub mod alloc;
pub mod camera;
pub mod control;
pub mod dataset;
pub mod experiment;
pub mod policy;
pub mod report;
pub mod robot;
pub mod session;
pub mod stats;
pub mod threads;
pub mod ui;
pub mod utc;
