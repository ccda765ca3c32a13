//! The recorded episodes as a list the operator edits: delete one, or delete it and record
//! one episode in its place. Only while nothing moves (disarmed): a deletion rewrites the
//! later episodes' files, which the loop must not do mid-motion.

use super::{Active, ControlLoop};
use crate::control::snapshot::{ArmedMode, SafetyState};

impl ControlLoop {
    /// Delete saved episode `k` from the recording dataset; true when it was deleted.
    pub(super) fn delete_episode(&mut self, k: usize) -> bool {
        let t = self.now();
        if *self.safety.state() != SafetyState::Disarmed {
            self.events
                .warn(t, "episodes are deleted with the arm disarmed (park first)");
            return false;
        }
        let Some(sink) = self.opts.sink.as_deref_mut() else {
            self.events.warn(t, "no dataset is open to delete from");
            return false;
        };
        match sink.delete_episode(k) {
            Ok(d) => {
                self.events.info(t, d.to_string());
                // the replay list and a picked episode refer to the old numbering
                self.replay_episode = None;
                if let Some(r) = self.opts.replay.as_deref_mut() {
                    if let Err(e) = r.refresh() {
                        self.events
                            .warn(t, format!("replay list not refreshed: {e}"));
                    }
                }
                true
            }
            Err(e) => {
                self.events
                    .error(t, format!("episode {k} not deleted: {e}"));
                false
            }
        }
    }

    /// Delete episode `k`, then arm to record one episode in its place (appended at the end).
    pub(super) fn redo_episode(&mut self, k: usize) {
        if !self.delete_episode(k) {
            return;
        }
        self.arm(ArmedMode::Record);
        if let Active::Record(r) = &mut self.active {
            r.record_only(1);
        }
    }
}
