//! The console's calibration procedure as the loop drives it: started only on a disarmed
//! arm, confirmed step by step, cancelled with the previous calibration written back.

use super::ControlLoop;
use crate::control::clamp::GoalClamp;
use crate::control::safety;
use crate::control::snapshot::{CalibrationArm, SafetyState};

impl ControlLoop {
    pub(super) fn start_calibration(&mut self, arm: CalibrationArm) {
        let t = self.now();
        if *self.safety.state() != SafetyState::Disarmed {
            self.events.warn(
                t,
                format!(
                    "calibrate a disarmed arm: the loop is {} (park, or reset the e-stop, first)",
                    safety::describe(self.safety.state())
                ),
            );
            return;
        }
        self.calibrator.start(
            arm,
            &mut *self.follower,
            self.leader.as_deref_mut(),
            &self.session,
            &mut self.events,
            t,
        );
    }

    pub(super) fn confirm_calibration_step(&mut self) {
        let t = self.now();
        let done = self.calibrator.confirm(
            &mut *self.follower,
            self.leader.as_deref_mut(),
            &mut self.events,
            t,
        );
        if done == Some(CalibrationArm::Follower) {
            // The driver now normalises with the new calibration: new joint limits.
            self.clamp = GoalClamp::new(
                self.follower.limits(),
                self.session.safety.max_relative_target,
            );
        }
    }

    pub(super) fn cancel_calibration(&mut self) {
        let t = self.now();
        self.calibrator.cancel(
            &mut *self.follower,
            self.leader.as_deref_mut(),
            &mut self.events,
            t,
        );
    }
}
