//! The drop guard around the follower: whatever unwinds the control thread (a panic, an early
//! return), dropping the guard cuts torque on every servo. Normal code uses it as the
//! follower itself (`Deref`).

use std::ops::{Deref, DerefMut};

use crate::robot::Follower;

/// Owns the follower; torque off on drop.
pub struct TorqueGuard {
    follower: Box<dyn Follower>,
}

impl TorqueGuard {
    pub fn new(follower: Box<dyn Follower>) -> Self {
        TorqueGuard { follower }
    }
}

impl Deref for TorqueGuard {
    type Target = dyn Follower;
    fn deref(&self) -> &Self::Target {
        self.follower.as_ref()
    }
}

impl DerefMut for TorqueGuard {
    fn deref_mut(&mut self) -> &mut Self::Target {
        self.follower.as_mut()
    }
}

impl Drop for TorqueGuard {
    fn drop(&mut self) {
        // Always write torque off (the cached flag may be wrong after a bus error); retry once.
        if self.follower.set_torque(false).is_err() {
            if let Err(e) = self.follower.set_torque(false) {
                tracing::error!(target: "pact::control", "drop guard: torque off failed: {e}");
            }
        }
    }
}
