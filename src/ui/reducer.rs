//! The reducer: keys → actions (through the keymap) → state changes and the [`Command`]s to
//! send to the control loop. The only place [`App`] state changes in response to input.
//! Ctrl-C is routed first, then the trial-note editor, then Space (E-STOP), then the keymap.
//! The note takes text only while nothing can move (disarmed or e-stopped, torque off, no arm
//! request unanswered): then Space types a space. Otherwise the note is read-only and Space
//! is the e-stop, as everywhere.

use crate::control::snapshot::{ArmedMode, CalibrationArm, Command, SafetyState, TrialOutcome};
use crate::robot::NUM_JOINTS;

use super::action::Action;
use super::app::{App, KeyFeedback, Popup, ScreenId, MAX_NOTE_CHARS};
use super::keymap::{Key, KeyCodeOrd};

impl App {
    /// Route a key press and apply the resulting action. A key that asks the loop for
    /// something starts its feedback on this screen (the loop's answer comes as an event); any
    /// other key clears it.
    pub fn handle_key(&mut self, key: Key) -> Vec<Command> {
        let Some(a) = self.action_for(key) else {
            return Vec::new();
        };
        self.feedback = None;
        let cmds = self.update(a);
        if self.feedback.is_none() && cmds.iter().any(|c| !matches!(c, Command::EStop { .. })) {
            self.feedback = Some(KeyFeedback {
                screen: self.screen,
                since_t: self.snapshot.t,
                note: None,
            });
        }
        cmds
    }

    /// The console's own answer to a key that sends nothing.
    fn note(&mut self, text: impl Into<String>) -> Vec<Command> {
        self.feedback = Some(KeyFeedback {
            screen: self.screen,
            since_t: self.snapshot.t,
            note: Some(text.into()),
        });
        Vec::new()
    }

    /// The action a key means right now: Ctrl-C, then the note editor, then Space, then the
    /// keymap layers.
    pub fn action_for(&self, key: Key) -> Option<Action> {
        if key == Key::CTRL_C {
            return Some(Action::Interrupt);
        }
        if self.scoring().is_some_and(|p| p.editing_note) {
            return self.note_key(key);
        }
        if key == Key::SPACE {
            return Some(Action::EStop);
        }
        self.keymap
            .resolve(self.screen, self.scoring().is_some(), key)
    }

    /// A key while the note is being edited. Every key is taken (so typing never scores or
    /// parks by accident); while anything can move the note is read-only and Space e-stops.
    fn note_key(&self, key: Key) -> Option<Action> {
        let typeable = self.note_typeable();
        if key == Key::SPACE && !typeable {
            return Some(Action::EStop);
        }
        if key.ctrl || key.alt {
            return None;
        }
        match key.code {
            KeyCodeOrd::Enter | KeyCodeOrd::Esc => Some(Action::EditNote),
            _ if !typeable => None,
            KeyCodeOrd::Backspace => Some(Action::NoteBackspace),
            KeyCodeOrd::Char(c) => Some(Action::NoteChar(c)),
            _ => None,
        }
    }

    /// Apply one action; returns the commands for the control loop, in order.
    pub fn update(&mut self, action: Action) -> Vec<Command> {
        let snap = self.snapshot.clone();
        match action {
            Action::EStop => vec![Command::EStop { at: None }],
            Action::Interrupt => {
                self.should_quit = true;
                vec![Command::EStop { at: None }, Command::Shutdown]
            }
            Action::Quit => {
                self.should_quit = true;
                vec![Command::Shutdown]
            }
            Action::AcknowledgeEStop => match &snap.safety {
                SafetyState::EStopped {
                    acknowledged: false,
                    ..
                } => vec![Command::AcknowledgeEStop],
                _ => Vec::new(),
            },
            Action::ResetEStop => match &snap.safety {
                SafetyState::EStopped {
                    acknowledged: true, ..
                } => vec![Command::ResetEStop],
                _ => Vec::new(),
            },
            Action::ShowDashboard
            | Action::ShowTeleop
            | Action::ShowRecord
            | Action::ShowReplay
            | Action::ShowModels
            | Action::ShowRun
            | Action::ShowResults
            | Action::ShowCalibrate
            | Action::ShowHelp => {
                if let Some(s) = action.screen() {
                    self.screen = s;
                }
                Vec::new()
            }
            Action::NextScreen => {
                self.screen = self.screen.next();
                Vec::new()
            }
            Action::PrevScreen => {
                self.screen = self.screen.prev();
                Vec::new()
            }
            Action::Back => {
                if self.popup.is_some() {
                    self.popup = None;
                } else {
                    self.screen = ScreenId::Dashboard;
                }
                Vec::new()
            }
            Action::NextJoint => {
                self.selected_joint = (self.selected_joint + 1) % NUM_JOINTS;
                Vec::new()
            }
            Action::PrevJoint => {
                self.selected_joint = (self.selected_joint + NUM_JOINTS - 1) % NUM_JOINTS;
                Vec::new()
            }
            Action::CursorUp | Action::CursorDown => {
                let down = action == Action::CursorDown;
                let (cursor, len) = match self.screen {
                    ScreenId::Models => (&mut self.model_cursor, snap.models.len()),
                    ScreenId::Replay => (&mut self.replay_cursor, snap.replay_episodes.len()),
                    ScreenId::Record => (&mut self.record_cursor, snap.recorded_episodes.len()),
                    ScreenId::Help => (
                        &mut self.help_scroll,
                        super::screens::help::line_count(&self.keymap),
                    ),
                    _ => return Vec::new(),
                };
                if len > 0 {
                    *cursor = if down {
                        (*cursor + 1).min(len - 1)
                    } else {
                        cursor.saturating_sub(1)
                    };
                }
                Vec::new()
            }
            Action::Select => self.select(),
            Action::Arm => {
                if snap.safety.is_estopped() {
                    return self.note("e-stopped: acknowledge and reset the e-stop before arming");
                }
                let mode = match self.screen {
                    ScreenId::Teleop => ArmedMode::Teleop,
                    ScreenId::Record => ArmedMode::Record,
                    ScreenId::Replay => ArmedMode::Replay,
                    ScreenId::Run => ArmedMode::Policy,
                    _ => return Vec::new(),
                };
                self.pending_arm = Some(snap.seq);
                vec![Command::Arm(mode)]
            }
            Action::Park => match snap.safety {
                SafetyState::Armed(_) | SafetyState::Arming(_) => vec![Command::Park],
                SafetyState::Parking => self.note("already parking"),
                _ => self.note("nothing to park: the arm is not armed"),
            },
            Action::NextEpisode => vec![Command::NextEpisode],
            Action::ReRecord => vec![Command::ReRecord],
            Action::StopRecording => vec![Command::StopRecording],
            Action::MarkFailed => vec![Command::MarkFailed],
            Action::DeleteEpisode | Action::RedoEpisode => {
                // only with the arm disarmed, on an episode the list shows
                let Some(ep) = snap.recorded_episodes.get(self.record_cursor) else {
                    return Vec::new();
                };
                if snap.safety != SafetyState::Disarmed || self.pending_arm.is_some() {
                    return Vec::new();
                }
                if action == Action::DeleteEpisode {
                    vec![Command::DeleteEpisode(ep.index)]
                } else {
                    self.pending_arm = Some(snap.seq);
                    vec![Command::RedoEpisode(ep.index)]
                }
            }
            Action::ToggleTemporalEnsemble => match &snap.policy {
                Some(p) => vec![Command::SetTemporalEnsemble(!p.temporal_ensemble)],
                None => self.note("no policy loaded: pick a checkpoint and press Enter first"),
            },
            Action::ToggleAllJoints => {
                self.all_joints = !self.all_joints;
                Vec::new()
            }
            Action::RefreshModels => vec![Command::RefreshModels],
            Action::CalibrateFollower | Action::CalibrateLeader => {
                let arm = if action == Action::CalibrateFollower {
                    CalibrationArm::Follower
                } else {
                    CalibrationArm::Leader
                };
                let busy = snap.calibration.in_progress();
                if snap.calibration.arms.contains(&arm) && !busy {
                    vec![Command::StartCalibration(arm)]
                } else {
                    Vec::new()
                }
            }
            Action::ConfirmCalibrationStep | Action::CancelCalibration => {
                let busy = snap.calibration.in_progress();
                match (busy, action) {
                    (true, Action::ConfirmCalibrationStep) => vec![Command::ConfirmCalibrationStep],
                    (true, _) => vec![Command::CancelCalibration],
                    (false, _) => Vec::new(),
                }
            }
            Action::OpenScoring => {
                if snap.pending_trial.is_some() {
                    self.last_prompted_trial = None;
                    self.set_snapshot(snap);
                }
                Vec::new()
            }
            Action::AbortTrial => match snap.safety {
                SafetyState::Armed(ArmedMode::Policy) => vec![Command::AbortTrial],
                _ => Vec::new(),
            },
            Action::ScoreSuccess | Action::ScorePartial | Action::ScoreFail => {
                // A stopped trial's outcome is fixed (intervention or aborted failure).
                if let Some(Popup::Scoring(p)) = &mut self.popup {
                    if p.stopped.is_none() {
                        p.outcome = Some(match action {
                            Action::ScoreSuccess => TrialOutcome::Success,
                            Action::ScorePartial => TrialOutcome::Partial,
                            _ => TrialOutcome::Fail,
                        });
                    }
                }
                Vec::new()
            }
            Action::EditNote => {
                if let Some(Popup::Scoring(p)) = &mut self.popup {
                    p.editing_note = !p.editing_note;
                }
                Vec::new()
            }
            // Typed text is refused while anything can move (however the action arrived).
            Action::NoteChar(_) | Action::NoteBackspace if !self.note_typeable() => Vec::new(),
            Action::NoteChar(c) => {
                if let Some(Popup::Scoring(p)) = &mut self.popup {
                    if p.note.chars().count() < MAX_NOTE_CHARS {
                        p.note.push(c);
                    }
                }
                Vec::new()
            }
            Action::NoteBackspace => {
                if let Some(Popup::Scoring(p)) = &mut self.popup {
                    p.note.pop();
                }
                Vec::new()
            }
        }
    }

    fn select(&mut self) -> Vec<Command> {
        if let Some(Popup::Scoring(p)) = &self.popup {
            return match p.outcome {
                Some(outcome) => {
                    let cmd = Command::ScoreTrial {
                        outcome,
                        note: p.note.trim().to_string(),
                    };
                    self.popup = None;
                    vec![cmd]
                }
                None => Vec::new(),
            };
        }
        match self.screen {
            ScreenId::Models => self
                .snapshot
                .models
                .get(self.model_cursor)
                .map(|m| vec![Command::LoadPolicy(m.dir.clone())])
                .unwrap_or_default(),
            ScreenId::Replay => self
                .snapshot
                .replay_episodes
                .get(self.replay_cursor)
                .map(|(ep, _)| vec![Command::SelectReplayEpisode(*ep)])
                .unwrap_or_default(),
            _ => Vec::new(),
        }
    }
}
