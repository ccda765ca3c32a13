//! Console state: the current screen, the selected joint, list cursors, the open popup and the
//! newest [`Snapshot`]. Changed only by the reducer (`App::update`, in `reducer.rs`) and by
//! [`App::set_snapshot`]; drawing borrows it immutably.

use std::sync::Arc;

use crate::control::snapshot::{SafetyState, Snapshot, TrialOutcome};

use super::keymap::Keymap;

/// The console's screens, in Tab order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ScreenId {
    Dashboard,
    Teleop,
    Record,
    Replay,
    Models,
    Run,
    Results,
    Calibrate,
    Help,
}

impl ScreenId {
    pub const ALL: [ScreenId; 9] = [
        ScreenId::Dashboard,
        ScreenId::Teleop,
        ScreenId::Record,
        ScreenId::Replay,
        ScreenId::Models,
        ScreenId::Run,
        ScreenId::Results,
        ScreenId::Calibrate,
        ScreenId::Help,
    ];

    /// Name in keymap files and snapshot names.
    pub fn name(&self) -> &'static str {
        match self {
            ScreenId::Dashboard => "dashboard",
            ScreenId::Teleop => "teleop",
            ScreenId::Record => "record",
            ScreenId::Replay => "replay",
            ScreenId::Models => "models",
            ScreenId::Run => "run",
            ScreenId::Results => "results",
            ScreenId::Calibrate => "calibrate",
            ScreenId::Help => "help",
        }
    }

    /// Title shown in the tab bar.
    pub fn title(&self) -> &'static str {
        match self {
            ScreenId::Dashboard => "Dashboard",
            ScreenId::Teleop => "Teleop",
            ScreenId::Record => "Record",
            ScreenId::Replay => "Replay",
            ScreenId::Models => "Models",
            ScreenId::Run => "Run",
            ScreenId::Results => "Results",
            ScreenId::Calibrate => "Calibrate",
            ScreenId::Help => "Help",
        }
    }

    fn position(&self) -> usize {
        ScreenId::ALL.iter().position(|s| s == self).unwrap_or(0)
    }

    pub fn next(&self) -> ScreenId {
        ScreenId::ALL[(self.position() + 1) % ScreenId::ALL.len()]
    }

    pub fn prev(&self) -> ScreenId {
        let n = ScreenId::ALL.len();
        ScreenId::ALL[(self.position() + n - 1) % n]
    }
}

/// The trial-scoring popup.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoringPopup {
    pub trial: usize,
    /// The sim's success detector, shown as the default.
    pub auto_outcome: Option<TrialOutcome>,
    pub outcome: Option<TrialOutcome>,
    pub note: String,
    pub editing_note: bool,
    /// Why the trial was stopped (e-stop cause or abort): its outcome is fixed.
    pub stopped: Option<String>,
}

/// Modal layers drawn over the screen.
#[derive(Debug, Clone, PartialEq)]
pub enum Popup {
    Scoring(ScoringPopup),
}

/// The answer to the operator's last command, shown on the screen where its key was pressed:
/// the loop's newest event since then (a refusal, "armed", a save), or the console's own note.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyFeedback {
    pub screen: ScreenId,
    /// Bench time of the snapshot on screen when the key was pressed.
    pub since_t: f64,
    /// What the console itself says about the key (it sent nothing).
    pub note: Option<String>,
}

/// Seconds of bench time a key's feedback stays in the footer.
pub const FEEDBACK_S: f64 = 6.0;

/// Longest trial note accepted.
pub const MAX_NOTE_CHARS: usize = 200;

/// Snapshots after an arm request by which the loop has answered it: it publishes one right
/// after handling a command, and up to two more may already be on their way.
pub const ARM_ANSWER_SNAPSHOTS: u64 = 3;

/// The console's whole state.
#[derive(Debug, Clone)]
pub struct App {
    pub screen: ScreenId,
    /// Joint shown in the traces and highlighted in the tables.
    pub selected_joint: usize,
    pub popup: Option<Popup>,
    pub snapshot: Arc<Snapshot>,
    pub model_cursor: usize,
    pub replay_cursor: usize,
    /// Row of the Record screen's list of saved episodes.
    pub record_cursor: usize,
    /// First line shown on the help screen.
    pub help_scroll: usize,
    pub keymap: Keymap,
    /// Camera names in the order of `Snapshot::cameras` (from the session).
    pub camera_names: Vec<String>,
    pub should_quit: bool,
    /// Checkpoint search directories (the session's `[policy] search` and `--models`).
    pub model_search: Vec<std::path::PathBuf>,
    /// Where recordings go (the session's `[dataset] root`).
    pub dataset_root: Option<std::path::PathBuf>,
    /// Where scored trials go.
    pub trials_path: Option<std::path::PathBuf>,
    /// The Run and Dashboard traces show all six joints instead of the selected one.
    pub all_joints: bool,
    /// The answer to the last command key (see [`KeyFeedback`]).
    pub feedback: Option<KeyFeedback>,
    /// The last trial whose popup was opened (so a dismissed popup does not reopen).
    pub(super) last_prompted_trial: Option<usize>,
    /// Sequence number of the snapshot shown when this console last asked to arm, until the
    /// loop's answer arrives (the arm may be starting to move although the snapshot is older).
    pub(super) pending_arm: Option<u64>,
}

impl App {
    pub fn new(snapshot: Arc<Snapshot>, keymap: Keymap) -> App {
        let mut app = App {
            screen: ScreenId::Dashboard,
            selected_joint: 0,
            popup: None,
            model_cursor: snapshot.selected_model.unwrap_or(0),
            snapshot: snapshot.clone(),
            replay_cursor: 0,
            record_cursor: 0,
            help_scroll: 0,
            keymap,
            camera_names: Vec::new(),
            should_quit: false,
            model_search: Vec::new(),
            dataset_root: None,
            trials_path: None,
            all_joints: false,
            feedback: None,
            last_prompted_trial: None,
            pending_arm: None,
        };
        app.set_snapshot(snapshot);
        app
    }

    /// Take the newest snapshot: opens the scoring popup for a new pending trial, closes it
    /// once the trial is scored, keeps cursors inside their lists.
    pub fn set_snapshot(&mut self, snapshot: Arc<Snapshot>) {
        if let Some(seq) = self.pending_arm {
            if snapshot.seq >= seq + ARM_ANSWER_SNAPSHOTS
                || snapshot.safety != SafetyState::Disarmed
            {
                self.pending_arm = None;
            }
        }
        match &snapshot.pending_trial {
            Some(p) if self.last_prompted_trial != Some(p.trial) => {
                self.last_prompted_trial = Some(p.trial);
                self.popup = Some(Popup::Scoring(ScoringPopup {
                    trial: p.trial,
                    auto_outcome: p.auto_outcome,
                    outcome: p.stopped.as_ref().map(|s| s.0).or(p.auto_outcome),
                    note: String::new(),
                    editing_note: false,
                    stopped: p.stopped.as_ref().map(|s| s.1.clone()),
                }));
            }
            None => {
                if matches!(self.popup, Some(Popup::Scoring(_))) {
                    self.popup = None;
                }
            }
            _ => {}
        }
        self.model_cursor = self
            .model_cursor
            .min(snapshot.models.len().saturating_sub(1));
        self.replay_cursor = self
            .replay_cursor
            .min(snapshot.replay_episodes.len().saturating_sub(1));
        self.record_cursor = self
            .record_cursor
            .min(snapshot.recorded_episodes.len().saturating_sub(1));
        self.snapshot = snapshot;
    }

    /// Name of camera `i` (falls back to `camera i`).
    pub fn camera_name(&self, i: usize) -> String {
        self.camera_names
            .get(i)
            .cloned()
            .unwrap_or_else(|| format!("camera {i}"))
    }

    /// Anything can move: torque may be on (armed, arming, parking) or an arm request is
    /// unanswered. Only a disarmed or e-stopped arm has torque off and nothing commanded.
    pub fn motion_possible(&self) -> bool {
        self.pending_arm.is_some()
            || !matches!(
                self.snapshot.safety,
                SafetyState::Disarmed | SafetyState::EStopped { .. }
            )
    }

    /// The trial note takes typed text, Space included: only while nothing can move, so
    /// Space is the e-stop whenever it could be needed.
    pub fn note_typeable(&self) -> bool {
        !self.motion_possible()
    }

    pub fn scoring(&self) -> Option<&ScoringPopup> {
        match &self.popup {
            Some(Popup::Scoring(p)) => Some(p),
            None => None,
        }
    }
}
