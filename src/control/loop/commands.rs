//! Command dispatch: each [`Command`] from a front end to the method that carries it out,
//! e-stops before anything else in a batch, and the safety transitions with their effects
//! on the hardware.

use std::time::Instant;

use super::{Active, ControlLoop};
use crate::control::modes::record::RecordControl;
use crate::control::safety::{Effect, SafetyEvent};
use crate::control::snapshot::Command;
use crate::robot::RobotError;

fn estop_reason_operator() -> String {
    "operator e-stop".to_string()
}

impl ControlLoop {
    /// Handle one command now.
    pub fn handle(&mut self, cmd: Command) {
        let t = self.now();
        match cmd {
            Command::EStop { at } => {
                self.estop(estop_reason_operator(), at.unwrap_or_else(Instant::now))
            }
            Command::AcknowledgeEStop => {
                self.safety_event(SafetyEvent::Acknowledge);
            }
            Command::ResetEStop => {
                if self.safety_event(SafetyEvent::Reset) {
                    self.events
                        .info(t, "e-stop reset: disarmed (arm again to move)");
                }
            }
            Command::Arm(mode) => self.arm(mode),
            Command::Park => self.park("operator"),
            Command::NextEpisode => self.record_control(RecordControl::Next),
            Command::ReRecord => self.record_control(RecordControl::ReRecord),
            Command::StopRecording => self.record_control(RecordControl::Stop),
            Command::MarkFailed => self.record_control(RecordControl::MarkFailed),
            Command::DeleteEpisode(k) => {
                self.delete_episode(k);
            }
            Command::RedoEpisode(k) => self.redo_episode(k),
            Command::SelectReplayEpisode(k) => self.select_replay(k),
            Command::LoadPolicy(dir) => self.load_policy(dir),
            Command::SetTemporalEnsemble(on) => self.set_temporal_ensemble(on),
            Command::ScoreTrial { outcome, note } => self.score_trial(outcome, note, "operator"),
            Command::AbortTrial => self.abort_trial(),
            Command::RefreshModels => self.refresh_models(),
            Command::StartCalibration(arm) => self.start_calibration(arm),
            Command::ConfirmCalibrationStep => self.confirm_calibration_step(),
            Command::CancelCalibration => self.cancel_calibration(),
            Command::Shutdown => {
                self.shutdown = true;
                if self.safety.state().is_armed() {
                    self.park("shutdown");
                }
            }
        }
        self.update_views();
        self.publish();
    }

    /// Handle a batch: e-stops first, then the rest in order.
    pub fn handle_all(&mut self, cmds: Vec<Command>) {
        let (stops, rest): (Vec<Command>, Vec<Command>) = cmds
            .into_iter()
            .partition(|c| matches!(c, Command::EStop { .. }));
        for c in stops.into_iter().chain(rest) {
            self.handle(c);
        }
    }

    /// Apply a safety event and carry out its effect; a refusal is logged. True if applied.
    pub(super) fn safety_event(&mut self, ev: SafetyEvent) -> bool {
        let t = self.now();
        match self.safety.apply(ev) {
            Ok(effect) => {
                if let Some(Err(e)) = self.carry_out(effect) {
                    self.torque_off_failed(e);
                }
                true
            }
            Err(refused) => {
                self.events.warn(t, refused.to_string());
                false
            }
        }
    }

    /// The hardware side of a transition: the torque write's result when it makes one.
    /// Pre-flight, starting a mode and the parking ramp are run by the caller (`arm`, `park`).
    fn carry_out(&mut self, effect: Effect) -> Option<Result<(), RobotError>> {
        match effect {
            Effect::TorqueOff | Effect::EmergencyTorqueOff => Some(self.follower.set_torque(false)),
            Effect::None | Effect::RunPreflight | Effect::StartMode | Effect::StartParking => None,
        }
    }

    /// Cut torque (the tick retries while e-stopped with torque still on).
    pub(super) fn torque_off(&mut self) {
        if let Err(e) = self.follower.set_torque(false) {
            self.torque_off_failed(e);
        }
    }

    fn torque_off_failed(&mut self, e: RobotError) {
        let t = self.now();
        self.events.error(
            t,
            format!("torque off failed: {e} (retrying on the next tick)"),
        );
    }

    /// Latch the e-stop and carry out its effect (torque off) before anything else, then log
    /// the latency from `issued`. The machine is pure, so applying it first costs nothing.
    pub(super) fn estop(&mut self, reason: String, issued: Instant) {
        // Every state accepts an e-stop with EmergencyTorqueOff; should that ever change,
        // an e-stop still cuts torque.
        let effect = self
            .safety
            .apply(SafetyEvent::EStop(reason.clone()))
            .unwrap_or(Effect::EmergencyTorqueOff);
        let result = self
            .carry_out(effect)
            .unwrap_or_else(|| self.follower.set_torque(false));
        let latency_ms = issued.elapsed().as_secs_f64() * 1000.0;
        let t = self.now();
        self.estop_latency_ms = Some(latency_ms);
        match result {
            Ok(()) => self.events.error(
                t,
                format!("E-STOP ({reason}): torque off in {latency_ms:.2} ms"),
            ),
            Err(e) => self.events.error(
                t,
                format!("E-STOP ({reason}): torque-off write failed: {e}; retrying"),
            ),
        }
        self.abort_mode(&reason);
        self.parking = None;
        self.goal = None;
    }

    /// Drop the active mode without finishing it: a recording's episode is abandoned and a
    /// policy trial is logged as an intervention with the e-stop's `reason`.
    fn abort_mode(&mut self, reason: &str) {
        let active = std::mem::replace(&mut self.active, Active::None);
        match active {
            Active::Record(mut r) => {
                let mut ctx = self.ctx_parts();
                r.abort(&mut ctx.ctx());
            }
            Active::Policy(p) => {
                self.stop_trial(p, super::trial_book::Stop::EStop(reason.to_string()));
            }
            _ => {}
        }
    }

    fn record_control(&mut self, c: RecordControl) {
        let active = std::mem::replace(&mut self.active, Active::None);
        if let Active::Record(mut r) = active {
            {
                let mut parts = self.ctx_parts();
                r.control(c, &mut parts.ctx());
            }
            self.active = Active::Record(r);
        } else {
            self.active = active;
            let t = self.now();
            self.events.warn(t, "not recording");
        }
    }
}
