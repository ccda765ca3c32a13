//! The safety state machine, independent of any front end:
//! `Disarmed → Arming(pre-flight) → Armed(mode) → Parking → Disarmed`, and `EStopped` (torque
//! cut at once, latched) reachable from every state. Leaving an e-stop takes two deliberate
//! steps (acknowledge, then reset) and always lands in `Disarmed`, never in motion.
//!
//! Pure logic: [`SafetyMachine::apply`] returns the [`Effect`] the caller must carry out on
//! the hardware; it never touches a bus itself.

use super::snapshot::{ArmedMode, SafetyState};

/// Something that asks the state machine to change state.
#[derive(Debug, Clone, PartialEq)]
pub enum SafetyEvent {
    /// The operator asks to arm in a mode: pre-flight starts.
    Arm(ArmedMode),
    /// Pre-flight passed: start moving.
    PreflightPassed,
    /// Pre-flight refused (the diff is reported separately).
    PreflightFailed,
    /// Controlled stop: ramp to rest, then torque off.
    Park,
    /// The parking ramp finished and torque is off.
    ParkDone,
    /// Cut torque now (operator, signal, panic or a watchdog), with the cause.
    EStop(String),
    /// First reset step.
    Acknowledge,
    /// Second reset step.
    Reset,
}

/// What the caller must do on the hardware after a transition.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Effect {
    /// Nothing to do on the hardware.
    None,
    /// Run the pre-flight checks for the mode.
    RunPreflight,
    /// Enable torque and start the mode.
    StartMode,
    /// Start the parking ramp.
    StartParking,
    /// Disable torque (end of parking or aborted arming).
    TorqueOff,
    /// Disable torque immediately, before anything else.
    EmergencyTorqueOff,
}

/// An event that is not allowed in the current state; the state is unchanged.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{event} is not allowed while {state}")]
pub struct Refused {
    pub state: String,
    pub event: String,
}

/// The state machine. Holds only the state; every transition goes through [`Self::apply`].
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyMachine {
    state: SafetyState,
}

impl Default for SafetyMachine {
    fn default() -> Self {
        Self::new()
    }
}

/// Short human name of a state for messages.
pub fn describe(state: &SafetyState) -> String {
    match state {
        SafetyState::Disarmed => "disarmed".into(),
        SafetyState::Arming(m) => format!("arming {m:?}"),
        SafetyState::Armed(m) => format!("armed in {m:?}"),
        SafetyState::Parking => "parking".into(),
        SafetyState::EStopped {
            acknowledged: false,
            ..
        } => "e-stopped".into(),
        SafetyState::EStopped {
            acknowledged: true, ..
        } => "e-stopped (acknowledged)".into(),
    }
}

fn event_name(ev: &SafetyEvent) -> String {
    match ev {
        SafetyEvent::Arm(m) => format!("arm {m:?}"),
        SafetyEvent::PreflightPassed => "pre-flight passed".into(),
        SafetyEvent::PreflightFailed => "pre-flight failed".into(),
        SafetyEvent::Park => "park".into(),
        SafetyEvent::ParkDone => "park done".into(),
        SafetyEvent::EStop(_) => "e-stop".into(),
        SafetyEvent::Acknowledge => "acknowledge e-stop".into(),
        SafetyEvent::Reset => "reset e-stop".into(),
    }
}

impl SafetyMachine {
    pub fn new() -> Self {
        SafetyMachine {
            state: SafetyState::Disarmed,
        }
    }

    pub fn state(&self) -> &SafetyState {
        &self.state
    }

    /// The mode while arming or armed.
    pub fn mode(&self) -> Option<ArmedMode> {
        match self.state {
            SafetyState::Arming(m) | SafetyState::Armed(m) => Some(m),
            _ => None,
        }
    }

    /// Apply an event. On success the state has changed (or, for a repeated e-stop, stayed
    /// latched) and the returned effect must be carried out; on refusal nothing changed.
    pub fn apply(&mut self, ev: SafetyEvent) -> Result<Effect, Refused> {
        use SafetyEvent as E;
        use SafetyState as S;
        let (next, effect) = match (&self.state, &ev) {
            // The e-stop wins from every state. A repeated e-stop keeps the first cause and
            // re-latches (clears a pending acknowledgement), and still cuts torque.
            (S::EStopped { reason, .. }, E::EStop(_)) => (
                S::EStopped {
                    reason: reason.clone(),
                    acknowledged: false,
                },
                Effect::EmergencyTorqueOff,
            ),
            (_, E::EStop(reason)) => (
                S::EStopped {
                    reason: reason.clone(),
                    acknowledged: false,
                },
                Effect::EmergencyTorqueOff,
            ),
            (
                S::EStopped {
                    reason,
                    acknowledged: false,
                },
                E::Acknowledge,
            ) => (
                S::EStopped {
                    reason: reason.clone(),
                    acknowledged: true,
                },
                Effect::None,
            ),
            (
                S::EStopped {
                    acknowledged: true, ..
                },
                E::Reset,
            ) => (S::Disarmed, Effect::None),
            (S::Disarmed, E::Arm(m)) => (S::Arming(*m), Effect::RunPreflight),
            (S::Arming(m), E::PreflightPassed) => (S::Armed(*m), Effect::StartMode),
            (S::Arming(_), E::PreflightFailed) => (S::Disarmed, Effect::TorqueOff),
            (S::Armed(_), E::Park) => (S::Parking, Effect::StartParking),
            (S::Arming(_), E::Park) => (S::Disarmed, Effect::TorqueOff),
            (S::Parking, E::ParkDone) => (S::Disarmed, Effect::TorqueOff),
            (state, ev) => {
                return Err(Refused {
                    state: describe(state),
                    event: event_name(ev),
                })
            }
        };
        self.state = next;
        Ok(effect)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ArmedMode::*;
    use SafetyEvent as E;

    fn estopped(ack: bool) -> SafetyState {
        SafetyState::EStopped {
            reason: "key".into(),
            acknowledged: ack,
        }
    }

    /// (from, event, Some((to, effect)) or None = refused).
    fn table() -> Vec<(SafetyState, SafetyEvent, Option<(SafetyState, Effect)>)> {
        use SafetyState as S;
        let stop = || E::EStop("key".into());
        let mut rows = vec![
            (
                S::Disarmed,
                E::Arm(Teleop),
                Some((S::Arming(Teleop), Effect::RunPreflight)),
            ),
            (
                S::Disarmed,
                E::Arm(Policy),
                Some((S::Arming(Policy), Effect::RunPreflight)),
            ),
            (S::Disarmed, E::PreflightPassed, None),
            (S::Disarmed, E::Park, None),
            (S::Disarmed, E::ParkDone, None),
            (S::Disarmed, E::Acknowledge, None),
            (S::Disarmed, E::Reset, None),
            (
                S::Disarmed,
                stop(),
                Some((estopped(false), Effect::EmergencyTorqueOff)),
            ),
            (
                S::Arming(Record),
                E::PreflightPassed,
                Some((S::Armed(Record), Effect::StartMode)),
            ),
            (
                S::Arming(Record),
                E::PreflightFailed,
                Some((S::Disarmed, Effect::TorqueOff)),
            ),
            (
                S::Arming(Record),
                E::Park,
                Some((S::Disarmed, Effect::TorqueOff)),
            ),
            (S::Arming(Record), E::Arm(Teleop), None),
            (S::Arming(Record), E::Reset, None),
            (
                S::Arming(Record),
                stop(),
                Some((estopped(false), Effect::EmergencyTorqueOff)),
            ),
            (
                S::Armed(Replay),
                E::Park,
                Some((S::Parking, Effect::StartParking)),
            ),
            (S::Armed(Replay), E::Arm(Teleop), None),
            (S::Armed(Replay), E::PreflightPassed, None),
            (S::Armed(Replay), E::Acknowledge, None),
            (S::Armed(Replay), E::Reset, None),
            (
                S::Armed(Replay),
                stop(),
                Some((estopped(false), Effect::EmergencyTorqueOff)),
            ),
            (
                S::Parking,
                E::ParkDone,
                Some((S::Disarmed, Effect::TorqueOff)),
            ),
            (S::Parking, E::Arm(Teleop), None),
            (S::Parking, E::Park, None),
            (
                S::Parking,
                stop(),
                Some((estopped(false), Effect::EmergencyTorqueOff)),
            ),
            (
                estopped(false),
                E::Acknowledge,
                Some((estopped(true), Effect::None)),
            ),
            // Latched: no shortcut out of the e-stop, and never straight into motion.
            (estopped(false), E::Reset, None),
            (estopped(false), E::Arm(Teleop), None),
            (estopped(false), E::PreflightPassed, None),
            (estopped(false), E::Park, None),
            (estopped(false), E::ParkDone, None),
            (estopped(true), E::Reset, Some((S::Disarmed, Effect::None))),
            (estopped(true), E::Arm(Teleop), None),
            (estopped(true), E::Acknowledge, None),
            (estopped(true), E::PreflightPassed, None),
            (
                estopped(true),
                stop(),
                Some((estopped(false), Effect::EmergencyTorqueOff)),
            ),
        ];
        rows.push((
            estopped(false),
            stop(),
            Some((estopped(false), Effect::EmergencyTorqueOff)),
        ));
        rows
    }

    #[test]
    fn every_transition_matches_the_table() {
        for (from, ev, expected) in table() {
            let mut m = SafetyMachine {
                state: from.clone(),
            };
            let got = m.apply(ev.clone());
            match expected {
                Some((to, effect)) => {
                    assert_eq!(got, Ok(effect), "{from:?} + {ev:?}");
                    assert_eq!(m.state(), &to, "{from:?} + {ev:?}");
                }
                None => {
                    assert!(
                        got.is_err(),
                        "{from:?} + {ev:?} should be refused, got {got:?}"
                    );
                    assert_eq!(m.state(), &from, "refusal must not change the state");
                }
            }
        }
    }

    #[test]
    fn repeated_estop_keeps_the_first_cause() {
        let mut m = SafetyMachine::new();
        m.apply(E::Arm(Teleop)).unwrap();
        m.apply(E::EStop("bus failure".into())).unwrap();
        m.apply(E::EStop("operator".into())).unwrap();
        assert_eq!(
            m.state(),
            &SafetyState::EStopped {
                reason: "bus failure".into(),
                acknowledged: false
            }
        );
    }

    #[test]
    fn leaving_an_estop_takes_two_steps_and_lands_disarmed() {
        let mut m = SafetyMachine::new();
        m.apply(E::Arm(Policy)).unwrap();
        m.apply(E::PreflightPassed).unwrap();
        m.apply(E::EStop("key".into())).unwrap();
        assert!(m.apply(E::Reset).is_err());
        m.apply(E::Acknowledge).unwrap();
        m.apply(E::Reset).unwrap();
        assert_eq!(m.state(), &SafetyState::Disarmed);
        assert_eq!(m.mode(), None);
        let e = m.apply(E::PreflightPassed).unwrap_err();
        assert_eq!(
            e.to_string(),
            "pre-flight passed is not allowed while disarmed"
        );
    }
}
