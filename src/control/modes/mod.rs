//! The armed modes. Each turns one tick's readings into a goal for the follower (before the
//! safety clamp); the loop clamps, sends, and hands the sent goal back so recording stores
//! what the arm was actually told to do.

pub mod policy;
pub mod record;
pub mod replay;
pub mod teleop;

use crate::camera::Frame;
use crate::dataset::EpisodeSink;
use crate::robot::bench::{TaskOracle, TaskStatus};
use crate::robot::{Joints, Observation};

use super::events::EventLog;

/// What a mode sees at one tick.
pub struct ModeCtx<'a> {
    /// Bench time, seconds.
    pub t: f64,
    /// This tick's follower reading (None when the read failed).
    pub obs: Option<&'a Observation>,
    /// Last observed follower position (this tick's when the read succeeded).
    pub position: Joints,
    /// This tick's leader reading.
    pub leader: Option<Joints>,
    /// Newest frame per camera, by name, in bench order (cameras without a frame are left out).
    pub frames: &'a [(String, Frame)],
    /// The sim's task status (None on hardware).
    pub status: Option<&'a TaskStatus>,
    pub oracle: Option<&'a mut (dyn TaskOracle + 'static)>,
    pub sink: Option<&'a mut (dyn EpisodeSink + 'static)>,
    pub events: &'a mut EventLog,
}

/// A mode's request for this tick.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Proposal {
    /// Goal before clamping; None = hold.
    pub goal: Option<Joints>,
    /// The leader's raw command (teleop / record).
    pub leader_raw: Option<Joints>,
    /// The mode has finished: the loop parks the arm.
    pub finished: bool,
}

impl Proposal {
    pub fn goal(goal: Joints) -> Self {
        Proposal {
            goal: Some(goal),
            ..Default::default()
        }
    }
    pub fn hold() -> Self {
        Proposal::default()
    }
    pub fn finished() -> Self {
        Proposal {
            finished: true,
            ..Default::default()
        }
    }
}
