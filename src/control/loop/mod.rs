//! The control loop: one thread that owns the [`Bench`]. Each tick it reads the follower (and
//! leader, cameras), runs the armed mode, applies the watchdogs and the goal clamp, sends, and
//! publishes an `Arc<Snapshot>` on a watch channel — never waiting on the UI, disk or
//! inference. Between ticks it waits on the command channel with a timeout, so an e-stop is
//! handled within about a millisecond even mid-period; e-stops are handled before any other
//! pending command. The follower sits in a [`TorqueGuard`] that cuts torque on any unwind.
//!
//! [`ControlLoop`] is the synchronous core (`handle`, `tick`, `snapshot`) used by tests;
//! [`spawn`] runs it on its own thread behind a [`ControlHandle`].
//!
//! This file holds the loop's state and its construction; each job is a part beside it:
//! `commands` (dispatch, e-stop, safety effects), `tick` (the steps of one tick), `inputs`,
//! `trips` (watchdogs), `propose` (each mode's goal), `parking`, `arming`, `calibrate`,
//! `policy_select`, `replay_select`, `trial_book` and `trial_recording`, `publish` (the
//! snapshot) and `thread` (`run`, `spawn`).

mod arming;
mod calibrate;
mod commands;
mod episode_list;
mod inputs;
mod parking;
mod policy_select;
mod propose;
mod publish;
mod replay_select;
mod thread;
mod tick;
mod trial_book;
mod trial_recording;
mod trips;

#[cfg(test)]
pub(crate) use publish::empty_snapshot;
pub use thread::{spawn, spawn_with, ControlHandle};

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use self::parking::Parking;
use self::trial_book::TrialBook;
use super::clamp::GoalClamp;
use super::events::EventLog;
use super::guard::TorqueGuard;
use super::modes::policy::PolicyMode;
use super::modes::record::RecordMode;
use super::modes::replay::{EpisodeSource, ReplayEpisode, ReplayMode};
use super::modes::teleop::TeleopMode;
use super::runner::Runner;
use super::safety::SafetyMachine;
use super::saliency_probe::PhaseProbe;
use super::snapshot::*;
use super::trials::{self, TrialLog};
use super::watchdog::Watchdogs;
use crate::camera::{Camera, Frame};
use crate::dataset::EpisodeSink;
use crate::policy::Policy;
use crate::robot::bench::{Bench, BenchClock, TaskOracle, TaskStatus};
use crate::robot::{Joints, Leader, RobotError, NUM_JOINTS};
use crate::session::Session;
use calibrate::Calibrator;

/// Loads a policy checkpoint directory (the console passes `policy::load_policy`).
pub type PolicyLoader = Box<dyn FnMut(&std::path::Path) -> Result<Box<dyn Policy>, String> + Send>;
/// Lists checkpoints for the models screen.
pub type ModelLister = Box<dyn FnMut() -> Vec<ModelEntry> + Send>;

/// Control loop failures.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    #[error("cannot connect the follower ({0}): {1}")]
    Connect(String, RobotError),
    #[error("cannot start the control thread: {0}")]
    Spawn(std::io::Error),
    #[error("the control loop panicked: {0} (torque was cut by the drop guard)")]
    Panicked(String),
}

/// What the loop is wired to besides the bench.
#[derive(Default)]
pub struct ControlOptions {
    /// Where recorded episodes go.
    pub sink: Option<Box<dyn EpisodeSink>>,
    /// Where replay episodes come from.
    pub replay: Option<Box<dyn EpisodeSource>>,
    /// A policy loaded up front.
    pub policy: Option<Box<dyn Policy>>,
    /// Display name of that policy (checkpoint directory name).
    pub policy_name: Option<String>,
    pub loader: Option<PolicyLoader>,
    pub models: Option<ModelLister>,
    /// Trial log; default [`trials::session_trials_path`] (beside the recordings).
    pub trials_path: Option<PathBuf>,
    /// Record every policy trial into `sink` as one episode (saved when the trial ends,
    /// dropped when it is cut short) — headless evaluation keeps its rollouts this way.
    pub record_trials: bool,
    /// Run the live phase-saliency worker for loaded PACT policies (the console).
    pub live_saliency: bool,
    /// Checkpoint directory of `policy` (for the live saliency worker).
    pub policy_dir: Option<PathBuf>,
}

/// The armed mode, if any. Parts take it out with `mem::replace` while it runs, so the mode
/// can borrow the rest of the loop (its `ModeCtx`), and put it back after.
enum Active {
    None,
    Teleop(TeleopMode),
    Record(Box<RecordMode>),
    Replay(ReplayMode),
    Policy(Box<PolicyMode>),
}

/// The synchronous control loop.
pub struct ControlLoop {
    session: Session,
    follower: TorqueGuard,
    leader: Option<Box<dyn Leader>>,
    cameras: Vec<Box<dyn Camera>>,
    clock: Box<dyn BenchClock>,
    oracle: Option<Box<dyn TaskOracle>>,
    backend: String,
    opts: ControlOptions,
    safety: SafetyMachine,
    dogs: Watchdogs,
    clamp: GoalClamp,
    events: EventLog,
    active: Active,
    runner: Option<Runner>,
    /// Live phase saliency of the loaded policy (console only).
    probe: Option<PhaseProbe>,
    policy_name: Option<String>,
    temporal_ensemble: bool,
    te_coeff: f32,
    replay_episode: Option<ReplayEpisode>,
    /// Progress of the replay in progress (or the last one).
    replay_view: Option<ReplayProgress>,
    parking: Option<Parking>,
    rest_pose: Option<Joints>,
    fps: u32,
    virtual_time: bool,
    seq: u64,
    position: Joints,
    have_position: bool,
    health: [crate::robot::MotorHealth; NUM_JOINTS],
    leader_pos: Option<Joints>,
    goal: Option<Joints>,
    frames: Vec<Option<Frame>>,
    status: Option<TaskStatus>,
    hold_next: bool,
    traces: Arc<VecDeque<TraceSample>>,
    estop_latency_ms: Option<f64>,
    achieved_hz: f64,
    last_tick_t: Option<f64>,
    preflight_failures: Vec<String>,
    trials: TrialBook,
    models: Arc<Vec<ModelEntry>>,
    episode: EpisodeView,
    phase_view: PhaseView,
    last_policy_latency: (Option<f64>, Option<f64>),
    shutdown: bool,
    /// Wall time spent in follower reads and writes this tick.
    io_wall: Duration,
    calibrator: Calibrator,
    snapshot: Arc<Snapshot>,
}

impl ControlLoop {
    /// Connect the bench with default wiring (no dataset, no replay source).
    pub fn new(bench: Bench, session: Session) -> Result<ControlLoop, ControlError> {
        Self::with_options(bench, session, ControlOptions::default())
    }

    /// Connect the bench with a dataset sink, replay source and policy loader.
    pub fn with_options(
        bench: Bench,
        session: Session,
        mut opts: ControlOptions,
    ) -> Result<ControlLoop, ControlError> {
        let Bench {
            mut follower,
            mut leader,
            cameras,
            clock,
            oracle,
            backend,
        } = bench;
        follower
            .connect()
            .map_err(|e| ControlError::Connect(follower.describe(), e))?;
        // The loop starts DISARMED, and DISARMED is a limp arm on every backend (real drivers
        // connect that way already; the simulator's world starts powered).
        if follower.torque_enabled() {
            follower
                .set_torque(false)
                .map_err(|e| ControlError::Connect(follower.describe(), e))?;
        }
        if let Some(l) = leader.as_mut() {
            l.connect()
                .map_err(|e| ControlError::Connect(l.describe(), e))?;
        }
        let limits = follower.limits();
        let calibrator = Calibrator::new(follower.as_mut(), leader.as_deref_mut());
        let fps = session.session.fps;
        let virtual_time =
            clock.is_simulated() && !session.sim.as_ref().is_some_and(|s| s.realtime);
        let trial_log = opts
            .trials_path
            .clone()
            .or_else(|| trials::session_trials_path(&session))
            .map(TrialLog::new);
        let mut events = EventLog::new();
        let trials = TrialBook::open(trial_log, &mut events);
        let runner = match opts.policy.take() {
            Some(p) => Some(Runner::spawn(p).map_err(ControlError::Spawn)?),
            None => None,
        };
        let te = session.policy.temporal_ensemble;
        let te_coeff = session.policy.temporal_ensemble_coeff;
        let spec_coeff = runner
            .as_ref()
            .and_then(|r| r.spec().temporal_ensemble_coeff);
        let mut lp = ControlLoop {
            follower: TorqueGuard::new(follower),
            leader,
            frames: vec![None; cameras.len()],
            cameras,
            clock,
            oracle,
            backend,
            safety: SafetyMachine::new(),
            dogs: Watchdogs::new(&session.safety, fps),
            clamp: GoalClamp::new(limits, session.safety.max_relative_target),
            events,
            active: Active::None,
            policy_name: opts.policy_name.take(),
            probe: match (&opts.policy_dir, opts.live_saliency, &runner) {
                (Some(dir), true, Some(_)) => PhaseProbe::spawn(dir).ok(),
                _ => None,
            },
            runner,
            temporal_ensemble: te.unwrap_or(spec_coeff.is_some()),
            te_coeff: te_coeff.or(spec_coeff).unwrap_or(0.01),
            replay_episode: None,
            replay_view: None,
            parking: None,
            rest_pose: None,
            fps,
            virtual_time,
            seq: 0,
            position: [0.0; NUM_JOINTS],
            have_position: false,
            health: Default::default(),
            leader_pos: None,
            goal: None,
            status: None,
            hold_next: false,
            traces: Arc::new(VecDeque::new()),
            estop_latency_ms: None,
            achieved_hz: 0.0,
            last_tick_t: None,
            preflight_failures: Vec::new(),
            trials,
            models: Arc::new(Vec::new()),
            episode: EpisodeView {
                total: session.session.episodes,
                ..EpisodeView::default()
            },
            phase_view: PhaseView {
                max_frames: session.max_episode_frames(),
                ..PhaseView::default()
            },
            last_policy_latency: (None, None),
            shutdown: false,
            io_wall: Duration::ZERO,
            calibrator,
            snapshot: Arc::new(publish::empty_snapshot(&session)),
            session,
            opts,
        };
        lp.refresh_models();
        lp.read_inputs();
        lp.publish();
        Ok(lp)
    }

    /// The latest published snapshot.
    pub fn snapshot(&self) -> Arc<Snapshot> {
        Arc::clone(&self.snapshot)
    }

    /// True once a Shutdown has completed (the arm is parked or e-stopped).
    pub fn finished(&self) -> bool {
        self.shutdown
            && !self.safety.state().is_armed()
            && *self.safety.state() != SafetyState::Parking
    }

    /// Control period now, seconds (see [`ControlLoop::rate`]).
    pub fn period(&self) -> f64 {
        1.0 / self.rate().max(1) as f64
    }

    /// The loop's effective rate, frames per second: `session.teleop_fps` while plain Teleop
    /// is armed (not while it parks), `session.fps` otherwise — recording, replay, policy runs,
    /// parking and idle all run at the session rate, which is also the dataset's fps.
    pub fn rate(&self) -> u32 {
        match (&self.active, &self.parking) {
            (Active::Teleop(_), None) => self.session.session.teleop_fps,
            _ => self.fps,
        }
    }

    /// The events logged so far.
    pub fn events(&self) -> &EventLog {
        &self.events
    }

    fn now(&self) -> f64 {
        self.clock.now()
    }

    /// Armed or parking: the states in which the loop commands the arm.
    fn moving(&self) -> bool {
        matches!(
            self.safety.state(),
            SafetyState::Armed(_) | SafetyState::Parking
        )
    }
}
