//! Teleoperation: the follower's goal is the leader's position, every tick. The loop clamps it
//! (`max_relative_target` from the last observed position), so arming never makes the arm
//! jump; pre-flight only arms once the leader is near the follower.

use super::{ModeCtx, Proposal};

/// Leader → follower.
#[derive(Debug, Default, Clone)]
pub struct TeleopMode {
    ticks: u64,
}

impl TeleopMode {
    pub fn new() -> Self {
        TeleopMode { ticks: 0 }
    }

    /// Ticks run so far.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Follow the leader; hold when the leader could not be read this tick.
    pub fn propose(&mut self, ctx: &ModeCtx<'_>) -> Proposal {
        self.ticks += 1;
        match ctx.leader {
            Some(l) => Proposal {
                goal: Some(l),
                leader_raw: Some(l),
                finished: false,
            },
            None => Proposal::hold(),
        }
    }
}
