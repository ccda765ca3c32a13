//! The one [`Action`] enum every key resolves to. Names are stable kebab-case strings shared
//! by the keymap TOML, the help screen and the footer hints.

use serde::{Deserialize, Serialize};

use super::app::ScreenId;

/// Everything the operator can ask the console to do. The reducer (`App::update`) is the only
/// place these are interpreted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Action {
    /// Cut torque now and latch (Space; never confirmed, routed before everything else).
    #[serde(rename = "estop")]
    EStop,
    /// Ctrl-C: e-stop first, then leave the console.
    Interrupt,
    /// First step out of an e-stop: acknowledge the cause.
    #[serde(rename = "ack-estop")]
    AcknowledgeEStop,
    /// Second step: back to Disarmed (never straight into motion).
    #[serde(rename = "reset-estop")]
    ResetEStop,
    /// Park (controlled stop) and leave the console.
    Quit,
    ShowDashboard,
    ShowTeleop,
    ShowRecord,
    ShowReplay,
    ShowModels,
    ShowRun,
    ShowResults,
    ShowCalibrate,
    ShowHelp,
    NextScreen,
    PrevScreen,
    /// Close the open popup, or go back to the dashboard.
    Back,
    /// Joint shown in the action traces (and highlighted in tables).
    NextJoint,
    PrevJoint,
    /// Move the cursor in the screen's list.
    CursorUp,
    CursorDown,
    /// Use the item under the cursor (load a model, pick an episode, submit a score).
    Select,
    /// Arm in the current screen's mode (teleop, record, replay, run).
    Arm,
    /// Controlled stop: ramp to rest, then torque off.
    Park,
    NextEpisode,
    ReRecord,
    StopRecording,
    /// Save the episode tagged as a failed demonstration (kept; training skips it).
    MarkFailed,
    /// Delete the saved episode under the Record screen's cursor (disarmed).
    DeleteEpisode,
    /// Delete the episode under the cursor and record one in its place.
    RedoEpisode,
    #[serde(rename = "toggle-te")]
    ToggleTemporalEnsemble,
    /// The action traces show all six joints, or the selected one.
    ToggleAllJoints,
    RefreshModels,
    /// Open the scoring popup for the pending trial again.
    OpenScoring,
    /// End the running trial as a failure and park (a controlled stop, not an e-stop).
    AbortTrial,
    /// Start LeRobot's calibration procedure on the follower / the leader.
    CalibrateFollower,
    CalibrateLeader,
    /// Done with the current calibration step (homing pose set, ranges moved, joint moved up).
    #[serde(rename = "calibration-next")]
    ConfirmCalibrationStep,
    /// Abandon the calibration in progress (the previous calibration is written back).
    CancelCalibration,
    ScoreSuccess,
    ScorePartial,
    ScoreFail,
    /// Start typing the trial note.
    EditNote,
    /// Typed text while a note is being edited (not bindable).
    #[serde(skip)]
    NoteChar(char),
    #[serde(skip)]
    NoteBackspace,
}

impl Action {
    /// Short label for the footer hints.
    pub fn label(&self) -> &'static str {
        match self {
            Action::EStop => "E-STOP",
            Action::Interrupt => "e-stop+exit",
            Action::AcknowledgeEStop => "ack e-stop",
            Action::ResetEStop => "reset e-stop",
            Action::Quit => "quit",
            Action::ShowDashboard => "dashboard",
            Action::ShowTeleop => "teleop",
            Action::ShowRecord => "record",
            Action::ShowReplay => "replay",
            Action::ShowModels => "models",
            Action::ShowRun => "run",
            Action::ShowResults => "results",
            Action::ShowCalibrate => "calibrate",
            Action::ShowHelp => "help",
            Action::NextScreen => "next screen",
            Action::PrevScreen => "prev screen",
            Action::Back => "back",
            Action::NextJoint => "next joint",
            Action::PrevJoint => "prev joint",
            Action::CursorUp => "up",
            Action::CursorDown => "down",
            Action::Select => "select",
            Action::Arm => "arm",
            Action::Park => "park",
            Action::NextEpisode => "next episode",
            Action::ReRecord => "re-record",
            Action::StopRecording => "stop recording",
            Action::MarkFailed => "keep as failed",
            Action::DeleteEpisode => "delete episode",
            Action::RedoEpisode => "redo episode",
            Action::ToggleTemporalEnsemble => "toggle TE",
            Action::ToggleAllJoints => "all joints",
            Action::RefreshModels => "rescan",
            Action::OpenScoring => "score trial",
            Action::AbortTrial => "abort trial (fail)",
            Action::CalibrateFollower => "calibrate follower",
            Action::CalibrateLeader => "calibrate leader",
            Action::ConfirmCalibrationStep => "step done",
            Action::CancelCalibration => "cancel calibration",
            Action::ScoreSuccess => "success",
            Action::ScorePartial => "partial",
            Action::ScoreFail => "fail",
            Action::EditNote => "note",
            Action::NoteChar(_) => "type",
            Action::NoteBackspace => "delete",
        }
    }

    /// One-sentence description for the help screen.
    pub fn description(&self) -> &'static str {
        match self {
            Action::EStop => {
                "Emergency stop: torque off at once, latched. Works everywhere, except in a note typed with the arm parked (then it types a space)."
            }
            Action::Interrupt => "E-stop, then leave the console.",
            Action::AcknowledgeEStop => "Acknowledge the e-stop cause (first of two reset steps).",
            Action::ResetEStop => "Reset an acknowledged e-stop to Disarmed (no motion).",
            Action::Quit => "Park the arm if armed, then leave the console.",
            Action::ShowDashboard => "Live dashboard: joints, phase, traces, cameras, counters.",
            Action::ShowTeleop => "Teleoperation: the follower mirrors the leader.",
            Action::ShowRecord => "Record demonstrations: episode and reset phases.",
            Action::ShowReplay => "Replay a recorded episode on the follower.",
            Action::ShowModels => "Checkpoints found: load one, toggle temporal ensembling.",
            Action::ShowRun => "Run the loaded policy autonomously and score trials.",
            Action::ShowResults => "Accuracy table of the trials scored in the trials log.",
            Action::ShowCalibrate => "Raw servo ticks per joint and calibration steps.",
            Action::ShowHelp => "All keys, from the keymap.",
            Action::NextScreen => "Cycle to the next screen.",
            Action::PrevScreen => "Cycle to the previous screen.",
            Action::Back => "Close the popup, or return to the dashboard.",
            Action::NextJoint => "Select the next joint for the action traces.",
            Action::PrevJoint => "Select the previous joint for the action traces.",
            Action::CursorUp => "Move the list cursor up.",
            Action::CursorDown => "Move the list cursor down.",
            Action::Select => "Use the item under the cursor.",
            Action::Arm => "Arm in this screen's mode (runs pre-flight checks).",
            Action::Park => "Controlled stop: ramp to the rest pose, then torque off.",
            Action::NextEpisode => "End the episode early and move on.",
            Action::ReRecord => {
                "Drop the episode in progress (not saved) and record it again after the reset."
            }
            Action::StopRecording => {
                "Stop recording: save the episode in progress (if it has frames), then park."
            }
            Action::MarkFailed => {
                "Save the episode in progress tagged as a failed demonstration (kept; training skips it), then record another."
            }
            Action::DeleteEpisode => {
                "Delete the saved episode under the cursor (disarmed); later episodes are renumbered."
            }
            Action::RedoEpisode => {
                "Delete the saved episode under the cursor and record one episode in its place."
            }
            Action::ToggleTemporalEnsemble => "Switch temporal ensembling on or off.",
            Action::ToggleAllJoints => {
                "Action traces of all six joints at once, or of the selected joint only."
            }
            Action::RefreshModels => "Rescan the checkpoint search paths.",
            Action::OpenScoring => "Reopen the scoring popup for the pending trial.",
            Action::AbortTrial => {
                "Abort the running trial: it is logged as a failure (aborted) and the arm parks (a controlled stop; Space is the e-stop)."
            }
            Action::CalibrateFollower => {
                "Calibrate the follower (disarmed; torque goes off, LeRobot's procedure)."
            }
            Action::CalibrateLeader => "Calibrate the leader arm (LeRobot's procedure).",
            Action::ConfirmCalibrationStep => {
                "The calibration step is done: go on to the next one (the last saves)."
            }
            Action::CancelCalibration => {
                "Abandon the calibration; the previous one is written back to the motors."
            }
            Action::ScoreSuccess => "Score the trial a success.",
            Action::ScorePartial => "Score the trial a partial success.",
            Action::ScoreFail => "Score the trial a failure.",
            Action::EditNote => {
                "Type a note for the trial (Enter ends it); with the arm parked, Space types a space."
            }
            Action::NoteChar(_) => "Typed note text.",
            Action::NoteBackspace => "Delete the last note character.",
        }
    }

    /// The screen a `Show*` action opens.
    pub fn screen(&self) -> Option<ScreenId> {
        Some(match self {
            Action::ShowDashboard => ScreenId::Dashboard,
            Action::ShowTeleop => ScreenId::Teleop,
            Action::ShowRecord => ScreenId::Record,
            Action::ShowReplay => ScreenId::Replay,
            Action::ShowModels => ScreenId::Models,
            Action::ShowRun => ScreenId::Run,
            Action::ShowResults => ScreenId::Results,
            Action::ShowCalibrate => ScreenId::Calibrate,
            Action::ShowHelp => ScreenId::Help,
            _ => return None,
        })
    }

    /// The stable name used in keymap files.
    pub fn name(&self) -> String {
        match serde_json::to_value(self) {
            Ok(serde_json::Value::String(s)) => s,
            _ => format!("{self:?}"),
        }
    }

    /// Parse a keymap action name.
    pub fn from_name(name: &str) -> Option<Action> {
        serde_json::from_value(serde_json::Value::String(name.to_string())).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_stable_kebab_case() {
        assert_eq!(Action::EStop.name(), "estop");
        assert_eq!(Action::ToggleTemporalEnsemble.name(), "toggle-te");
        assert_eq!(Action::ShowModels.name(), "show-models");
        assert_eq!(Action::from_name("next-episode"), Some(Action::NextEpisode));
        assert_eq!(
            Action::from_name("ack-estop"),
            Some(Action::AcknowledgeEStop)
        );
        assert_eq!(Action::from_name("fly"), None);
    }
}
