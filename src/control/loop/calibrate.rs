//! The console's calibration: the control loop runs `robot::calibration::procedure::Procedure`
//! on the follower or leader it owns — one step per operator command, live raw ticks every
//! tick — and publishes its view. Only a disarmed arm is calibrated (arming waits until the
//! procedure is finished or cancelled), and a cancelled procedure writes the previous
//! calibration back. The file goes where the session's `[robot]` / `[leader]` section (`id`,
//! `calibration_dir`) makes the bench and pre-flight look for it.

use super::ControlLoop;
use crate::control::clamp::GoalClamp;
use crate::control::events::EventLog;
use crate::control::safety;
use crate::control::snapshot::{CalibrationArm, CalibrationView, SafetyState};
use crate::robot::calibration::procedure::{calibration_path, CalibrationBus, Procedure, Step};
use crate::robot::{Follower, Leader};
use crate::session::Session;

/// The calibration procedure of the loop, if one runs.
pub struct Calibrator {
    arms: Vec<CalibrationArm>,
    active: Option<(CalibrationArm, Procedure)>,
}

fn bus<'a>(
    arm: CalibrationArm,
    follower: &'a mut dyn Follower,
    leader: Option<&'a mut (dyn Leader + 'static)>,
) -> Option<&'a mut dyn CalibrationBus> {
    match arm {
        CalibrationArm::Follower => follower.calibration_bus(),
        CalibrationArm::Leader => leader.and_then(|l| l.calibration_bus()),
    }
}

impl Calibrator {
    /// Which of the bench's arms can be calibrated.
    pub fn new(follower: &mut dyn Follower, leader: Option<&mut (dyn Leader + 'static)>) -> Self {
        let mut arms = Vec::new();
        if follower.calibration_bus().is_some() {
            arms.push(CalibrationArm::Follower);
        }
        if leader.is_some_and(|l| l.calibration_bus().is_some()) {
            arms.push(CalibrationArm::Leader);
        }
        Calibrator { arms, active: None }
    }

    /// A procedure is under way (started, not finished).
    pub fn in_progress(&self) -> bool {
        self.active
            .as_ref()
            .is_some_and(|(_, p)| p.step() != Step::Done)
    }

    /// Start on `arm`: its calibration registers are reset (torque off). The caller checks
    /// that the arm is disarmed.
    #[allow(clippy::too_many_arguments)]
    pub fn start(
        &mut self,
        arm: CalibrationArm,
        follower: &mut dyn Follower,
        leader: Option<&mut (dyn Leader + 'static)>,
        session: &Session,
        events: &mut EventLog,
        t: f64,
    ) {
        if let Some((other, _)) = self.active.as_ref().filter(|_| self.in_progress()) {
            events.warn(
                t,
                format!(
                    "the {} calibration is in progress: finish or cancel it first",
                    other.label()
                ),
            );
            return;
        }
        let section = match arm {
            CalibrationArm::Follower => session.robot.as_ref(),
            CalibrationArm::Leader => session.leader.as_ref(),
        };
        let (Some(section), Some(bus)) = (section, bus(arm, follower, leader)) else {
            events.warn(
                t,
                format!(
                    "the {} needs no calibration on this bench ({} backend)",
                    arm.label(),
                    session.session.backend.label()
                ),
            );
            return;
        };
        let path = calibration_path(
            section.calibration_dir.as_deref(),
            bus.arm_spec(),
            &section.id,
        );
        match Procedure::begin(bus, path, true) {
            Ok(p) => {
                events.info(
                    t,
                    format!(
                        "calibrating the {} ({}): torque off; {}",
                        arm.label(),
                        p.path().display(),
                        p.step().instruction()
                    ),
                );
                self.active = Some((arm, p));
            }
            Err(e) => events.error(
                t,
                format!("cannot start calibrating the {}: {e}", arm.label()),
            ),
        }
    }

    /// Read the live ticks of the arm being calibrated (every tick).
    pub fn poll(
        &mut self,
        follower: &mut dyn Follower,
        leader: Option<&mut (dyn Leader + 'static)>,
    ) {
        if !self.in_progress() {
            return;
        }
        if let Some((arm, p)) = self.active.as_mut() {
            if let Some(bus) = bus(*arm, follower, leader) {
                // A failed read is shown as the procedure's problem; the next tick retries.
                let _ = p.poll(bus);
            }
        }
    }

    /// The operator confirms the current step. Returns the arm when its calibration has just
    /// been written and saved.
    pub fn confirm(
        &mut self,
        follower: &mut dyn Follower,
        leader: Option<&mut (dyn Leader + 'static)>,
        events: &mut EventLog,
        t: f64,
    ) -> Option<CalibrationArm> {
        let Some((arm, p)) = self.active.as_mut().filter(|(_, p)| p.step() != Step::Done) else {
            events.warn(
                t,
                "no calibration is in progress (press f or l to start one)",
            );
            return None;
        };
        let arm = *arm;
        let bus = bus(arm, follower, leader)?;
        match p.confirm(bus) {
            Ok(Step::Done) => {
                events.info(
                    t,
                    format!(
                        "{} calibrated: written into the motors and saved to {}",
                        arm.label(),
                        p.path().display()
                    ),
                );
                Some(arm)
            }
            Ok(step) => {
                events.info(
                    t,
                    format!(
                        "calibration step {}/3: {}",
                        step.number(),
                        step.instruction()
                    ),
                );
                None
            }
            Err(e) => {
                events.warn(t, format!("calibration: {e}"));
                None
            }
        }
    }

    /// Abandon the procedure, writing the previous calibration back.
    pub fn cancel(
        &mut self,
        follower: &mut dyn Follower,
        leader: Option<&mut (dyn Leader + 'static)>,
        events: &mut EventLog,
        t: f64,
    ) {
        if !self.in_progress() {
            events.warn(t, "no calibration is in progress");
            return;
        }
        let Some((arm, p)) = self.active.take() else {
            return;
        };
        let result = bus(arm, follower, leader).map(|b| p.cancel(b));
        match result {
            Some(Err(e)) => events.error(
                t,
                format!(
                    "calibration cancelled, but writing the previous calibration back failed: {e}; calibrate the {} again before arming",
                    arm.label()
                ),
            ),
            _ => events.info(
                t,
                format!(
                    "{} calibration cancelled; its previous calibration was written back",
                    arm.label()
                ),
            ),
        }
    }

    pub fn view(&self) -> CalibrationView {
        CalibrationView {
            arms: self.arms.clone(),
            procedure: self.active.as_ref().map(|(a, p)| (*a, p.view())),
        }
    }
}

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
