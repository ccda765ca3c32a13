//! Parking, the controlled stop: a linear ramp from where the arm was to the rest pose over
//! `park_time_s`, then torque off (the safety machine's `Parking → Disarmed`).

use super::ControlLoop;
use crate::control::modes::Proposal;
use crate::control::safety::{self, SafetyEvent};
use crate::control::snapshot::SafetyState;
use crate::robot::Joints;

/// The ramp in progress.
pub(super) struct Parking {
    from: Joints,
    to: Joints,
    start_t: f64,
}

impl Parking {
    /// The ramp's goal at `t`; finished once it has reached the rest pose.
    pub(super) fn proposal(&self, t: f64, park_time_s: f64) -> Proposal {
        let s = ((t - self.start_t) / park_time_s.max(1e-3)).clamp(0.0, 1.0) as f32;
        let mut g = self.from;
        for (i, v) in g.iter_mut().enumerate() {
            *v = self.from[i] + (self.to[i] - self.from[i]) * s;
        }
        Proposal {
            goal: Some(g),
            leader_raw: None,
            finished: s >= 1.0,
        }
    }
}

impl ControlLoop {
    /// Start parking an armed arm (ending its mode cleanly); an arm still in pre-flight just
    /// disarms. `why` goes in the log; only the operator is told there is nothing to park.
    pub(super) fn park(&mut self, why: &str) {
        let t = self.now();
        match self.safety.state().clone() {
            SafetyState::Armed(_) => {
                self.finish_mode();
                self.safety_event(SafetyEvent::Park);
                let to = self.rest_pose.unwrap_or(self.position);
                self.parking = Some(Parking {
                    from: self.position,
                    to,
                    start_t: t,
                });
                self.events.info(t, format!("parking ({why})"));
            }
            SafetyState::Arming(_) => {
                self.safety_event(SafetyEvent::Park);
            }
            other => {
                if why == "operator" {
                    self.events.warn(
                        t,
                        format!("nothing to park while {}", safety::describe(&other)),
                    );
                }
            }
        }
    }

    /// The mode or the ramp said it is done: a finished ramp disarms with torque off, a
    /// finished mode starts parking.
    pub(super) fn on_finished(&mut self, t: f64) {
        if self.parking.is_some() {
            self.parking = None;
            self.safety_event(SafetyEvent::ParkDone);
            self.events.info(t, "parked: torque off");
        } else {
            self.park("mode finished");
        }
    }
}
