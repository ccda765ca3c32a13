//! What the control loop publishes (an immutable [`Snapshot`] per tick, read by the console
//! through a watch channel) and what it accepts ([`Command`]). This file is the whole contract
//! between the loop and any front end.

use std::collections::VecDeque;
use std::sync::Arc;

use crate::camera::Frame;
use crate::robot::{JointLimit, Joints, MotorHealth, NUM_JOINTS};

/// What the arm is being used for while armed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum ArmedMode {
    Teleop,
    Record,
    Replay,
    Policy,
}

/// The safety state machine's state (see `control::safety`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum SafetyState {
    /// Torque off or holding, nothing commanded.
    Disarmed,
    /// Pre-flight checks running for the mode.
    Arming(ArmedMode),
    /// Moving under the mode's commands.
    Armed(ArmedMode),
    /// Ramping to the rest pose, then torque off (controlled stop).
    Parking,
    /// Torque cut at once and latched (uncontrolled stop). `acknowledged` after the first
    /// of the two reset steps.
    EStopped { reason: String, acknowledged: bool },
}

impl SafetyState {
    pub fn is_estopped(&self) -> bool {
        matches!(self, SafetyState::EStopped { .. })
    }
    pub fn is_armed(&self) -> bool {
        matches!(self, SafetyState::Armed(_))
    }
}

/// Recording phases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum RecordPhase {
    Episode,
    Reset,
}

/// Outcome of one scored trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, Hash)]
#[serde(rename_all = "lowercase")]
pub enum TrialOutcome {
    Success,
    Partial,
    Fail,
    /// The trial was e-stopped (by the operator or a watchdog): not a success, counted on its
    /// own next to the failures.
    Intervention,
}

/// Joint panel data.
#[derive(Debug, Clone, PartialEq)]
pub struct JointsView {
    pub follower: Joints,
    pub leader: Option<Joints>,
    pub goal: Option<Joints>,
    pub limits: [JointLimit; NUM_JOINTS],
    pub health: [MotorHealth; NUM_JOINTS],
}

/// Phase clock data.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PhaseView {
    /// Frame index within the episode.
    pub frame: usize,
    /// Maximum episode length in frames.
    pub max_frames: usize,
    /// PACT phase value actually fed to the model (frame / max, clamped).
    pub phase: f32,
    /// Sim sub-task stages and the current one.
    pub stages: Vec<String>,
    pub stage_index: Option<usize>,
}

/// One sample of the action traces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceSample {
    /// Bench time, seconds.
    pub t: f64,
    /// Raw policy action for this tick (first action of the newest chunk).
    pub raw: Option<Joints>,
    /// The action executed (TE-smoothed or chunk element).
    pub smoothed: Option<Joints>,
    /// Measured follower position.
    pub measured: Joints,
    /// A new chunk started at this tick (chunked execution).
    pub seam: bool,
}

/// Episode counters of this console run (trial tallies since it started).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EpisodeView {
    /// Current episode index (0-based) and the planned total.
    pub index: usize,
    pub total: usize,
    pub frame: usize,
    pub elapsed_s: f64,
    pub record_phase: Option<RecordPhase>,
    /// Seconds left in the current phase.
    pub remaining_s: f64,
    pub successes: usize,
    pub failures: usize,
    pub partials: usize,
    pub dataset_episodes: usize,
    pub dataset_frames: usize,
}

/// The episode replay is playing (or last played, until the next replay is armed).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReplayProgress {
    /// Dataset episode index.
    pub episode: usize,
    /// Recorded frame being played, and the episode's length in frames.
    pub frame: usize,
    pub frames: usize,
    /// The recording's frame rate.
    pub fps: u32,
}

/// Loop health for the status line.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LoopStats {
    pub nominal_hz: f64,
    pub achieved_hz: f64,
    pub inference_p50_ms: Option<f64>,
    pub inference_p99_ms: Option<f64>,
    pub inference_overruns: u64,
    pub bus_errors: u64,
    pub per_motor_errors: [u64; NUM_JOINTS],
    pub missed_deadlines: u64,
    /// Time from the e-stop command to the torque-off write, last e-stop.
    pub estop_latency_ms: Option<f64>,
}

/// The loaded policy, as the UI shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyView {
    pub name: String,
    pub arch: String,
    pub dim: usize,
    pub temporal_ensemble: bool,
    pub te_coeff: Option<f32>,
    pub chunk_size: usize,
    pub n_action_steps: usize,
    pub queue_depth: usize,
}

/// One live phase-saliency sample: ∂S/∂φ of the running PACT policy at one frame
/// (S = L2 norm of the predicted chunk).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PhaseSaliencyPoint {
    pub frame: usize,
    pub phase: f32,
    pub gradient: f32,
    /// Time the worker took for this gradient.
    pub ms: f64,
}

/// The live phase-saliency trace of this trial (computed off the loop, about 2 Hz).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PhaseSaliencyView {
    /// Oldest first.
    pub points: Vec<PhaseSaliencyPoint>,
    /// The policy has no phase input (ACT): its phase saliency is exactly 0.
    pub no_phase_input: bool,
    /// The last failure of the worker, if any.
    pub error: Option<String>,
}

/// A finished trial waiting for the operator's score.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PendingTrial {
    pub trial: usize,
    /// The sim's success detector (None on hardware).
    pub auto_outcome: Option<TrialOutcome>,
    pub stages_reached: Vec<String>,
    /// Why the trial was stopped before it ended (an e-stop's cause, or an abort); its
    /// outcome is then fixed and the operator only adds a note.
    pub stopped: Option<(TrialOutcome, String)>,
}

/// Severity of a log line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    Info,
    Warn,
    Error,
}

/// A line in the console's event log (watchdog trips, saves, errors).
#[derive(Debug, Clone, PartialEq)]
pub struct LogEvent {
    /// Bench time of the latest occurrence.
    pub t: f64,
    pub level: Level,
    pub message: String,
    /// Consecutive occurrences folded into this line (1: once; see `control::events`).
    pub count: u32,
}

/// A checkpoint found on disk, for the models screen.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelEntry {
    pub dir: std::path::PathBuf,
    pub name: String,
    pub arch: String,
    pub dim: usize,
    pub num_parameters: usize,
    pub dataset: String,
    pub task: String,
    pub val_loss: Option<f64>,
    /// (successes, trials) scored so far with this checkpoint.
    pub trial_score: Option<(usize, usize)>,
}

/// One cell of the accuracy table (the paper's layout: dims × {ACT, ACT+TE, PACT, PACT+TE}).
/// `trials` counts every trial, interventions and aborts included; the success rate is
/// `successes / trials`.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct ResultCell {
    pub task: String,
    pub arch: String,
    pub dim: usize,
    pub te: bool,
    pub trials: usize,
    pub successes: usize,
    pub partials: usize,
    /// E-stopped trials.
    #[serde(default)]
    pub interventions: usize,
    /// Trials the operator aborted (scored as failures).
    #[serde(default)]
    pub aborted: usize,
}

/// Which arm of the bench a calibration is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CalibrationArm {
    Follower,
    Leader,
}

impl CalibrationArm {
    pub fn label(&self) -> &'static str {
        match self {
            CalibrationArm::Follower => "follower",
            CalibrationArm::Leader => "leader",
        }
    }
}

/// The calibration procedure as the Calibrate screen shows it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CalibrationView {
    /// Arms of this bench that can be calibrated (none on the simulated bench).
    pub arms: Vec<CalibrationArm>,
    /// The procedure in progress (or just finished) and its arm.
    pub procedure: Option<(
        CalibrationArm,
        crate::robot::calibration::procedure::ProcedureView,
    )>,
}

impl CalibrationView {
    /// A procedure is under way (started, not finished).
    pub fn in_progress(&self) -> bool {
        self.procedure
            .as_ref()
            .is_some_and(|(_, p)| p.step != crate::robot::calibration::procedure::Step::Done)
    }
}

/// Everything the console draws, published by the control loop.
#[derive(Debug, Clone)]
pub struct Snapshot {
    pub seq: u64,
    /// Bench time, seconds.
    pub t: f64,
    pub backend: String,
    pub session_name: String,
    pub task: Option<String>,
    pub safety: SafetyState,
    pub joints: JointsView,
    pub phase: PhaseView,
    /// Recent samples, oldest first (a few seconds).
    pub traces: Arc<VecDeque<TraceSample>>,
    pub episode: EpisodeView,
    pub cameras: Vec<Frame>,
    pub stats: LoopStats,
    pub policy: Option<PolicyView>,
    pub events: Arc<VecDeque<LogEvent>>,
    pub pending_trial: Option<PendingTrial>,
    /// Pre-flight diff lines when arming was refused.
    pub preflight_failures: Vec<String>,
    /// Episodes available for replay (index, frames).
    pub replay_episodes: Vec<(usize, usize)>,
    /// The episodes saved in the recording dataset, with their failed-demonstration tags.
    pub recorded_episodes: Vec<crate::dataset::EpisodeSummary>,
    /// The replay in progress (or the last one).
    pub replay: Option<ReplayProgress>,
    /// Checkpoints found in the session's search paths; index of the loaded one.
    pub models: Arc<Vec<ModelEntry>>,
    pub selected_model: Option<usize>,
    /// The trials log's scored trials as accuracy-table cells.
    pub results: Arc<Vec<ResultCell>>,
    /// The Calibrate screen's procedure.
    pub calibration: CalibrationView,
    /// Live phase saliency of the loaded policy (None: no saliency worker).
    pub phase_saliency: Option<Arc<PhaseSaliencyView>>,
}

/// Requests a front end sends to the control loop.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Cut torque now and latch. Never confirmed, always first. `at` is when the operator
    /// asked (the key event's time) so the loop measures the latency to the torque-off write
    /// from there; `None` measures from when the loop takes it. See [`Command::estop_now`].
    EStop {
        at: Option<std::time::Instant>,
    },
    /// First step of leaving an e-stop: acknowledge the cause.
    AcknowledgeEStop,
    /// Second step: back to Disarmed (never straight into motion).
    ResetEStop,
    /// Arm in a mode (runs pre-flight).
    Arm(ArmedMode),
    /// Controlled stop: park at rest, then torque off.
    Park,
    /// Recording controls: save and go on, drop and record again, stop, save tagged as a
    /// failed demonstration.
    NextEpisode,
    ReRecord,
    StopRecording,
    MarkFailed,
    /// Delete a saved episode (disarmed only); later episodes move down by one.
    DeleteEpisode(usize),
    /// Delete a saved episode and arm to record one episode in its place (at the end).
    RedoEpisode(usize),
    /// Pick the episode replay will play.
    SelectReplayEpisode(usize),
    /// Load a policy checkpoint directory.
    LoadPolicy(std::path::PathBuf),
    SetTemporalEnsemble(bool),
    /// End the running policy trial as an aborted failure and park (a controlled stop).
    AbortTrial,
    /// Score the pending trial.
    ScoreTrial {
        outcome: TrialOutcome,
        note: String,
    },
    /// Rescan the checkpoint search paths.
    RefreshModels,
    /// Start LeRobot's calibration procedure on a disarmed arm (torque goes off).
    StartCalibration(CalibrationArm),
    /// The operator has done what the current calibration step asks.
    ConfirmCalibrationStep,
    /// Abandon the calibration in progress; the arm's previous calibration is written back.
    CancelCalibration,
    /// Stop the loop (parks first if armed).
    Shutdown,
}

impl Command {
    /// An e-stop stamped with the current instant (use this from key handlers and signals).
    pub fn estop_now() -> Command {
        Command::EStop {
            at: Some(std::time::Instant::now()),
        }
    }
}
