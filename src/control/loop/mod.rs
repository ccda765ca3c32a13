//! The control loop: one thread that owns the [`Bench`]. Each tick it reads the follower (and
//! leader, cameras), runs the armed mode, applies the watchdogs and the goal clamp, sends, and
//! publishes an `Arc<Snapshot>` on a watch channel — never waiting on the UI, disk or
//! inference. Between ticks it waits on the command channel with a timeout, so an e-stop is
//! handled within about a millisecond even mid-period; e-stops are handled before any other
//! pending command. The follower sits in a [`TorqueGuard`] that cuts torque on any unwind.
//!
//! [`ControlLoop`] is the synchronous core (`handle`, `tick`, `snapshot`) used by tests;
//! [`spawn`] runs it on its own thread behind a [`ControlHandle`].

use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::watch;

use super::calibration::Calibrator;
use super::clamp::GoalClamp;
use super::events::EventLog;
use super::guard::TorqueGuard;
use super::modes::policy::{PolicyMode, TrialEnd};
use super::modes::record::{RecordControl, RecordMode, RecordPlan};
use super::modes::replay::{EpisodeSource, ReplayEpisode, ReplayMode};
use super::modes::teleop::TeleopMode;
use super::modes::{ModeCtx, Proposal};
use super::preflight::{self, BenchFacts, CalibrationStatus, PreflightInput};
use super::runner::Runner;
use super::safety::{Effect, SafetyEvent, SafetyMachine};
use super::saliency_probe::PhaseProbe;
use super::snapshot::*;
use super::trials::{self, TrialLog, TrialRecord};
use super::watchdog::{Response, Trip, Watchdogs};
use crate::camera::{Camera, Frame};
use crate::dataset::EpisodeSink;
use crate::policy::Policy;
use crate::robot::bench::{Bench, BenchClock, TaskOracle, TaskStatus};
use crate::robot::{Joints, Leader, Observation, RobotError, NUM_JOINTS};
use crate::session::Session;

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
    /// Trial log; default `<session>.trials.jsonl` next to the session file.
    pub trials_path: Option<PathBuf>,
    /// Record every policy trial into `sink` as one episode (saved when the trial ends,
    /// dropped when it is cut short) — headless evaluation keeps its rollouts this way.
    pub record_trials: bool,
    /// Run the live phase-saliency worker for loaded PACT policies (the console).
    pub live_saliency: bool,
    /// Checkpoint directory of `policy` (for the live saliency worker).
    pub policy_dir: Option<PathBuf>,
}

enum Active {
    None,
    Teleop(TeleopMode),
    Record(Box<RecordMode>),
    Replay(ReplayMode),
    Policy(Box<PolicyMode>),
}

struct Parking {
    from: Joints,
    to: Joints,
    start_t: f64,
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
    pending_trial: Option<(PendingTrial, TrialRecord)>,
    trial_index: usize,
    trial_log: Option<TrialLog>,
    results: Arc<Vec<ResultCell>>,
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

fn estop_reason_operator() -> String {
    "operator e-stop".to_string()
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
            .or_else(|| {
                (!session.source.as_os_str().is_empty())
                    .then(|| trials::trials_path_for(&session.source))
            })
            .map(TrialLog::new);
        let mut events = EventLog::new();
        let results = match trial_log.as_ref().map(TrialLog::load) {
            Some(Ok(t)) => trials::result_cells(&t),
            Some(Err(e)) => {
                events.warn(0.0, format!("trial results not loaded: {e}"));
                Vec::new()
            }
            None => Vec::new(),
        };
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
            pending_trial: None,
            trial_index: 0,
            trial_log,
            results: Arc::new(results),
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
            snapshot: Arc::new(empty_snapshot(&session)),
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

    // ---------------------------------------------------------------- commands

    /// Handle one command now.
    pub fn handle(&mut self, cmd: Command) {
        let t = self.now();
        match cmd {
            Command::EStop => self.estop(estop_reason_operator(), Instant::now()),
            Command::EStopAt(issued) => self.estop(estop_reason_operator(), issued),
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
            Command::DiscardEpisode => self.record_control(RecordControl::Discard),
            Command::SelectReplayEpisode(k) => self.select_replay(k),
            Command::LoadPolicy(dir) => self.load_policy(dir),
            Command::SetTemporalEnsemble(on) => {
                self.temporal_ensemble = on;
                self.events.info(
                    t,
                    format!(
                        "temporal ensembling {} (from the next run)",
                        if on { "on" } else { "off" }
                    ),
                );
            }
            Command::ScoreTrial { outcome, note } => self.score_trial(outcome, note, "operator"),
            Command::RefreshModels => self.refresh_models(),
            Command::StartCalibration(arm) => self.start_calibration(arm),
            Command::ConfirmCalibrationStep => {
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
            Command::CancelCalibration => self.calibrator.cancel(
                &mut *self.follower,
                self.leader.as_deref_mut(),
                &mut self.events,
                t,
            ),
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
            .partition(|c| matches!(c, Command::EStop | Command::EStopAt(_)));
        for c in stops.into_iter().chain(rest) {
            self.handle(c);
        }
    }

    fn safety_event(&mut self, ev: SafetyEvent) -> bool {
        let t = self.now();
        match self.safety.apply(ev) {
            Ok(effect) => {
                self.apply_effect(effect);
                true
            }
            Err(refused) => {
                self.events.warn(t, refused.to_string());
                false
            }
        }
    }

    fn apply_effect(&mut self, effect: Effect) {
        match effect {
            Effect::TorqueOff | Effect::EmergencyTorqueOff => self.torque_off(),
            Effect::None | Effect::RunPreflight | Effect::StartMode | Effect::StartParking => {}
        }
    }

    fn torque_off(&mut self) {
        if let Err(e) = self.follower.set_torque(false) {
            let t = self.now();
            self.events.error(
                t,
                format!("torque off failed: {e} (retrying on the next tick)"),
            );
        }
    }

    /// Cut torque first, then update the state and log the latency.
    fn estop(&mut self, reason: String, issued: Instant) {
        let result = self.follower.set_torque(false);
        let latency_ms = issued.elapsed().as_secs_f64() * 1000.0;
        let t = self.now();
        let _ = self.safety.apply(SafetyEvent::EStop(reason.clone()));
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
        self.abort_mode();
        self.parking = None;
        self.goal = None;
    }

    fn abort_mode(&mut self) {
        let active = std::mem::replace(&mut self.active, Active::None);
        match active {
            Active::Record(mut r) => {
                let mut ctx = self.ctx_parts();
                r.abort(&mut ctx.ctx());
            }
            Active::Policy(p) => {
                // The trial was cut short: scored by the operator, if at all.
                self.runner = Some(p.into_runner());
                self.drop_trial_episode();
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

    fn start_calibration(&mut self, arm: CalibrationArm) {
        let t = self.now();
        if *self.safety.state() != SafetyState::Disarmed {
            self.events.warn(
                t,
                format!(
                    "calibrate a disarmed arm: the loop is {} (park, or reset the e-stop, first)",
                    super::safety::describe(self.safety.state())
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

    fn select_replay(&mut self, k: usize) {
        let t = self.now();
        if matches!(self.active, Active::Replay(_)) {
            self.events
                .warn(t, "cannot change the episode while replaying");
            return;
        }
        let Some(src) = self.opts.replay.as_mut() else {
            self.events.warn(t, "no dataset is open for replay");
            return;
        };
        match src.load(k) {
            Ok(ep) => {
                self.events.info(
                    t,
                    format!(
                        "replay: episode {k} ({} frames at {} fps)",
                        ep.actions.len(),
                        ep.fps
                    ),
                );
                self.replay_episode = Some(ep);
            }
            Err(e) => self
                .events
                .error(t, format!("replay: cannot load episode {k}: {e}")),
        }
    }

    fn load_policy(&mut self, dir: PathBuf) {
        let t = self.now();
        if matches!(self.active, Active::Policy(_)) {
            self.events
                .warn(t, "cannot load a policy while one is running; park first");
            return;
        }
        let Some(loader) = self.opts.loader.as_mut() else {
            self.events.warn(t, "this build has no policy loader");
            return;
        };
        match loader(&dir) {
            Ok(p) => match Runner::spawn(p) {
                Ok(r) => {
                    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned());
                    self.events
                        .info(t, format!("loaded policy {}", dir.display()));
                    if let Some(c) = r.spec().temporal_ensemble_coeff {
                        self.te_coeff = self.session.policy.temporal_ensemble_coeff.unwrap_or(c);
                    }
                    self.runner = Some(r);
                    self.probe = if self.opts.live_saliency {
                        PhaseProbe::spawn(&dir).ok()
                    } else {
                        None
                    };
                    self.policy_name = name;
                    self.refresh_models();
                }
                Err(e) => self
                    .events
                    .error(t, format!("cannot start the inference thread: {e}")),
            },
            Err(e) => self
                .events
                .error(t, format!("cannot load {}: {e}", dir.display())),
        }
    }

    fn refresh_models(&mut self) {
        if let Some(list) = self.opts.models.as_mut() {
            let mut m = list();
            for entry in &mut m {
                let trials = self
                    .results
                    .iter()
                    .filter(|c| c.arch == entry.arch && c.dim == entry.dim);
                let (s, n) = trials.fold((0, 0), |(s, n), c| (s + c.successes, n + c.trials));
                if n > 0 {
                    entry.trial_score = Some((s, n));
                }
            }
            self.models = Arc::new(m);
        }
    }

    // ---------------------------------------------------------------- arming

    fn bench_facts(&self) -> BenchFacts {
        BenchFacts {
            cameras: self
                .cameras
                .iter()
                .map(|c| {
                    let (h, w) = c.shape();
                    (c.name().to_string(), h, w)
                })
                .collect(),
            state_dim: NUM_JOINTS,
            fps: self.fps,
            follower: self.have_position.then_some(self.position),
            leader: self.leader_pos,
            has_leader: self.leader.is_some(),
        }
    }

    fn arm(&mut self, mode: ArmedMode) {
        let t = self.now();
        if self.calibrator.in_progress() {
            self.events.warn(
                t,
                "a calibration is in progress: finish it (Enter) or cancel it (x) before arming",
            );
            return;
        }
        if self.pending_trial.is_some() && mode == ArmedMode::Policy && self.oracle.is_none() {
            self.events
                .warn(t, "score the last trial before starting another");
            return;
        }
        if !self.safety_event(SafetyEvent::Arm(mode)) {
            return;
        }
        if mode == ArmedMode::Record {
            // Sim: the scene (and the demonstrator) start from the episode's seed before the checks.
            let seed = self.session.sim.as_ref().map_or(0, |x| x.seed)
                + self.opts.sink.as_ref().map_or(0, |k| k.totals().0) as u64;
            if let Some(o) = self.oracle.as_mut() {
                o.reset_episode(seed);
            }
        }
        self.read_inputs();
        let calibration = preflight::calibration_status(&self.session);
        // The sim's scripted demonstrator cannot be moved by hand: the first goals ramp from
        // the follower through max_relative_target instead of requiring the leader nearby.
        let arm_distance = if self.oracle.is_some() {
            f32::INFINITY
        } else {
            self.session.safety.arm_distance
        };
        let facts = self.bench_facts();
        let input = PreflightInput {
            mode,
            bench: &facts,
            policy: self.runner.as_ref().map(Runner::spec),
            calibration: &calibration,
            arm_distance,
            replay_ready: self.replay_episode.is_some(),
            sink_ready: self.opts.sink.is_some(),
        };
        if let Err(lines) = preflight::check(&input) {
            self.events.warn(
                t,
                format!("pre-flight refused to arm {mode:?}: {}", lines.join("; ")),
            );
            self.preflight_failures = lines;
            self.safety_event(SafetyEvent::PreflightFailed);
            return;
        }
        if let CalibrationStatus::Ok(p) = &calibration {
            self.events.info(t, format!("calibration {}", p.display()));
        }
        self.preflight_failures.clear();
        if let Err(e) = self.follower.set_torque(true) {
            self.events.error(t, format!("cannot enable torque: {e}"));
            self.safety_event(SafetyEvent::PreflightFailed);
            return;
        }
        self.rest_pose = Some(match &self.oracle {
            Some(o) => o.rest_pose(),
            None => self.position,
        });
        self.dogs.reset_streaks();
        self.hold_next = false;
        self.goal = None;
        self.pending_trial = self
            .pending_trial
            .take()
            .filter(|_| mode != ArmedMode::Policy);
        self.start_mode(mode);
        if matches!(self.active, Active::None) {
            // The mode could not start (reported); back off safely.
            self.safety_event(SafetyEvent::PreflightFailed);
            return;
        }
        self.safety_event(SafetyEvent::PreflightPassed);
        self.events
            .info(t, format!("armed: {mode:?} at {} fps", self.rate()));
    }

    fn start_mode(&mut self, mode: ArmedMode) {
        self.active = match mode {
            ArmedMode::Teleop => Active::Teleop(TeleopMode::new()),
            ArmedMode::Record => {
                let s = &self.session;
                let mut r = RecordMode::new(RecordPlan {
                    fps: self.fps,
                    episode_time_s: s.session.episode_time_s,
                    reset_time_s: s.session.reset_time_s,
                    episodes: s.session.episodes,
                    task: s.task_string(),
                    seed: s.sim.as_ref().map_or(0, |x| x.seed),
                    end_after_success_s: s.sim.as_ref().and_then(|x| x.end_after_success_s()),
                });
                r.prepare(self.opts.sink.as_ref().map_or(0, |k| k.totals().0));
                Active::Record(Box::new(r))
            }
            ArmedMode::Replay => match self.replay_episode.clone() {
                Some(ep) => Active::Replay(ReplayMode::new(ep)),
                None => Active::None,
            },
            ArmedMode::Policy => match self.runner.take() {
                Some(r) => {
                    let te = self.temporal_ensemble.then_some(self.te_coeff);
                    let seed =
                        self.session.sim.as_ref().map_or(0, |x| x.seed) + self.trial_index as u64;
                    if let Some(o) = self.oracle.as_mut() {
                        o.reset_episode(seed);
                        self.read_inputs();
                    }
                    self.begin_trial_episode();
                    if let Some(p) = self.probe.as_mut() {
                        p.reset();
                    }
                    Active::Policy(Box::new(PolicyMode::new(
                        r,
                        te,
                        self.session.max_episode_frames(),
                        self.virtual_time,
                    )))
                }
                None => Active::None,
            },
        };
    }

    fn park(&mut self, why: &str) {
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
                        format!("nothing to park while {}", super::safety::describe(&other)),
                    );
                }
            }
        }
    }

    /// End the active mode cleanly (saving what must be saved).
    fn finish_mode(&mut self) {
        let active = std::mem::replace(&mut self.active, Active::None);
        match active {
            Active::Record(mut r) => {
                let mut parts = self.ctx_parts();
                r.control(RecordControl::Stop, &mut parts.ctx());
            }
            Active::Policy(p) => {
                self.runner = Some(p.into_runner());
                self.drop_trial_episode();
            }
            _ => {}
        }
    }

    /// Whether policy trials are being recorded into the sink.
    fn recording_trials(&self) -> bool {
        self.opts.record_trials && self.opts.sink.is_some()
    }

    /// Open the sink's episode for a policy trial.
    fn begin_trial_episode(&mut self) {
        if !self.recording_trials() {
            return;
        }
        let t = self.now();
        let task = self.session.task_string();
        if let Some(sink) = self.opts.sink.as_deref_mut() {
            if let Err(e) = sink.begin_episode(&task) {
                self.events
                    .error(t, format!("cannot record the trial: {e}"));
            }
        }
    }

    /// Store one trial tick: the observed state and the clamped action sent.
    fn record_trial_frame(&mut self, state: &Joints, sent: &Joints) {
        if !self.recording_trials() {
            return;
        }
        let parts = self.ctx_parts();
        let record = crate::dataset::FrameRecord {
            state: state.to_vec(),
            action: sent.to_vec(),
            leader_action: sent.to_vec(),
            images: parts.frames,
            wall_time: trials::unix_now(),
            stage: parts.status.map(|s| s.stage_index),
        };
        let t = parts.t;
        if let Some(sink) = parts.sink {
            if let Err(e) = sink.push_frame(record) {
                parts
                    .events
                    .error(t, format!("recording a trial frame failed: {e}"));
            }
        }
    }

    /// Save the finished trial's episode.
    fn save_trial_episode(&mut self) {
        if !self.recording_trials() {
            return;
        }
        let t = self.now();
        if let Some(sink) = self.opts.sink.as_deref_mut() {
            match sink.save_episode() {
                Ok(i) => self.events.info(t, format!("trial saved as episode {i}")),
                Err(e) => self
                    .events
                    .error(t, format!("cannot save the trial episode: {e}")),
            }
        }
    }

    /// Drop the episode of a trial that was cut short.
    fn drop_trial_episode(&mut self) {
        if !self.recording_trials() {
            return;
        }
        let t = self.now();
        if let Some(sink) = self.opts.sink.as_deref_mut() {
            if let Err(e) = sink.discard_episode() {
                self.events
                    .warn(t, format!("cannot discard the trial episode: {e}"));
            }
        }
    }

    // ---------------------------------------------------------------- trials

    fn end_trial(&mut self, mode: Box<PolicyMode>, end: TrialEnd) {
        let t = self.now();
        let spec = mode.runner().spec().clone();
        let frames = mode.frame();
        let te = matches!(
            mode.selector().execution(),
            crate::policy::ensemble::Execution::TemporalEnsemble { .. }
        );
        let status = self.status.clone();
        let auto = status
            .as_ref()
            .map(|s| trials::auto_outcome(s.success, s.stages_reached.len(), s.progress));
        let stages = status
            .as_ref()
            .map(|s| s.stages_reached.clone())
            .unwrap_or_default();
        let task = status
            .as_ref()
            .map(|s| s.task.clone())
            .or_else(|| self.session.sim.as_ref().map(|s| s.task.name().to_string()))
            .unwrap_or_else(|| self.session.task_string());
        let seed = self
            .session
            .sim
            .as_ref()
            .map(|s| s.seed + self.trial_index as u64);
        let record = TrialRecord {
            trial_id: format!(
                "{}/{}",
                self.session.session.name,
                trials::unix_now() as u64 * 1000 + self.trial_index as u64
            ),
            model: self.policy_name.clone().unwrap_or_else(|| "policy".into()),
            task,
            arch: spec.arch.clone(),
            dim: spec.dim,
            te,
            outcome: auto.unwrap_or(TrialOutcome::Fail),
            note: String::new(),
            scored_by: "auto".into(),
            auto_outcome: auto,
            seed,
            frames,
            stages_reached: stages.clone(),
            wall_time: trials::unix_now(),
        };
        self.events.info(
            t,
            format!(
                "trial {} ended ({end:?}) after {frames} frames; auto score {auto:?}",
                self.trial_index
            ),
        );
        let pending = PendingTrial {
            trial: self.trial_index,
            auto_outcome: auto,
            stages_reached: stages,
        };
        self.runner = Some(mode.into_runner());
        self.save_trial_episode();
        self.trial_index += 1;
        self.pending_trial = Some((pending, record.clone()));
        if auto.is_some() {
            self.write_trial(record);
        }
    }

    fn write_trial(&mut self, rec: TrialRecord) {
        let t = self.now();
        let mut all: Vec<TrialRecord> = Vec::new();
        if let Some(log) = &self.trial_log {
            if let Err(e) = log.append(&rec) {
                self.events
                    .error(t, format!("cannot save the trial score: {e}"));
            }
            match log.load() {
                Ok(v) => all = v,
                Err(e) => self
                    .events
                    .error(t, format!("cannot reload trial scores: {e}")),
            }
        } else {
            all.push(rec);
        }
        self.results = Arc::new(trials::result_cells(&all));
        let (s, f, p) = all.iter().fold((0, 0, 0), |(s, f, p), r| match r.outcome {
            TrialOutcome::Success => (s + 1, f, p),
            TrialOutcome::Fail => (s, f + 1, p),
            TrialOutcome::Partial => (s, f, p + 1),
        });
        self.episode.successes = s;
        self.episode.failures = f;
        self.episode.partials = p;
    }

    fn score_trial(&mut self, outcome: TrialOutcome, note: String, by: &str) {
        let t = self.now();
        let Some((pending, mut rec)) = self.pending_trial.take() else {
            self.events.warn(t, "no trial is waiting for a score");
            return;
        };
        rec.outcome = outcome;
        rec.note = note;
        rec.scored_by = by.to_string();
        rec.wall_time = trials::unix_now();
        self.events.info(
            t,
            format!("trial {} scored {outcome:?} by the {by}", pending.trial),
        );
        self.write_trial(rec);
    }

    // ---------------------------------------------------------------- ticks

    /// Read follower, leader and cameras into the loop's state. Returns the bus error text.
    fn read_inputs(&mut self) -> (Option<Observation>, Option<String>) {
        let io0 = Instant::now();
        let read = self.follower.read();
        self.io_wall += io0.elapsed();
        let (obs, err) = match read {
            Ok(o) => {
                self.position = o.position;
                self.have_position = true;
                self.health = o.health;
                (Some(o), None)
            }
            Err(e) => (None, Some(e.to_string())),
        };
        self.leader_pos = self.leader.as_mut().and_then(|l| l.read().ok());
        for (slot, cam) in self.frames.iter_mut().zip(self.cameras.iter_mut()) {
            if let Some(f) = cam.latest() {
                *slot = Some(f);
            }
        }
        self.status = self.oracle.as_ref().map(|o| o.status());
        (obs, err)
    }

    fn ctx_parts(&mut self) -> CtxParts<'_> {
        let frames: Vec<(String, Frame)> = self
            .cameras
            .iter()
            .zip(self.frames.iter())
            .filter_map(|(c, f)| f.clone().map(|f| (c.name().to_string(), f)))
            .collect();
        CtxParts {
            t: self.clock.now(),
            position: self.position,
            leader: self.leader_pos,
            frames,
            status: self.status.as_ref(),
            oracle: self.oracle.as_deref_mut(),
            sink: self.opts.sink.as_deref_mut(),
            events: &mut self.events,
        }
    }

    fn on_trip(&mut self, trip: &Trip) -> Response {
        let t = self.now();
        if trip.fresh {
            let msg = format!("watchdog {:?}: {}", trip.kind, trip.cause);
            match trip.response {
                Response::Hold => self.events.warn(t, msg),
                _ => self.events.error(t, msg),
            }
        }
        trip.response
    }

    /// One control tick followed by advancing the bench clock by one period (no waiting):
    /// the deterministic entry point for tests and headless runs.
    pub fn tick(&mut self) {
        let work = self.step();
        self.after_step(work);
        let next = self.clock.now() + self.period();
        self.clock.advance_to(next);
    }

    /// The tick's work; returns the time the deadline watchdog judges: the whole tick's wall
    /// time on a paced clock, and only the bus I/O on an unpaced simulated clock (where
    /// rendering, disk and inference cost no control time, but an injected slow bus does).
    fn step(&mut self) -> Duration {
        self.io_wall = Duration::ZERO;
        // The deadline watchdog judges this tick against the period it runs at.
        self.dogs.set_fps(self.rate());
        let work = self.step_inner();
        if self.virtual_time {
            self.io_wall
        } else {
            work
        }
    }

    fn step_inner(&mut self) -> Duration {
        let wall0 = Instant::now();
        let t = self.now();
        if let Some(prev) = self.last_tick_t {
            let dt = t - prev;
            if dt > 0.0 {
                let hz = 1.0 / dt;
                self.achieved_hz = if self.achieved_hz == 0.0 {
                    hz
                } else {
                    0.9 * self.achieved_hz + 0.1 * hz
                };
            }
        }
        self.last_tick_t = Some(t);

        // Apply a pending scene reset (sim) before reading.
        if let Active::Record(r) = &mut self.active {
            if let Some(seed) = r.take_scene_reset() {
                if let Some(o) = self.oracle.as_mut() {
                    o.reset_episode(seed);
                }
            }
        }
        let (obs, bus_err) = self.read_inputs();
        self.calibrator
            .poll(&mut *self.follower, self.leader.as_deref_mut());
        let moving = matches!(
            self.safety.state(),
            SafetyState::Armed(_) | SafetyState::Parking
        );
        if moving && !self.follower.torque_enabled() {
            // The driver cut torque itself (a bus that stopped answering properly): the arm
            // is limp, so the state shown must say so — latch an e-stop now.
            let cause = match &bus_err {
                Some(e) => format!("bus fault, follower torque cut by the driver: {e}"),
                None => "follower torque went off under a moving mode".to_string(),
            };
            self.estop(cause, Instant::now());
            self.update_views();
            return wall0.elapsed();
        }
        if !moving {
            if self.safety.state().is_estopped() && self.follower.torque_enabled() {
                // Keep insisting until the torque-off write gets through.
                self.torque_off();
            }
            self.update_views();
            return wall0.elapsed();
        }

        let mut response: Option<(Response, String)> = None;
        let escalate = |r: Response, cause: &str, response: &mut Option<(Response, String)>| {
            if response.as_ref().is_none_or(|(w, _)| r > *w) {
                *response = Some((r, cause.to_string()));
            }
        };
        if let Some(trip) = self.dogs.check_bus(bus_err.as_deref()) {
            let r = self.on_trip(&trip);
            escalate(r, &trip.cause, &mut response);
        }
        if obs.is_some() {
            if let Some(trip) = self.dogs.check_health(&self.health) {
                let r = self.on_trip(&trip);
                escalate(r, &trip.cause, &mut response);
            }
        }
        if matches!(self.active, Active::Record(_) | Active::Policy(_)) {
            let needed: Vec<String> = match &self.active {
                Active::Policy(p) => p
                    .runner()
                    .spec()
                    .cameras
                    .iter()
                    .map(|(n, _)| n.clone())
                    .collect(),
                _ => self.cameras.iter().map(|c| c.name().to_string()).collect(),
            };
            let frames: Vec<(String, Option<&Frame>)> = needed
                .iter()
                .map(|n| {
                    let f = self
                        .cameras
                        .iter()
                        .position(|c| c.name() == n)
                        .and_then(|i| self.frames[i].as_ref());
                    (n.clone(), f)
                })
                .collect();
            if let Some(trip) = self.dogs.check_frames(t, &frames) {
                let r = self.on_trip(&trip);
                escalate(r, &trip.cause, &mut response);
            }
        }
        if self.hold_next {
            self.hold_next = false;
            escalate(Response::Hold, "missed deadline", &mut response);
        }
        match &response {
            Some((Response::EStop, cause)) => {
                let cause = cause.clone();
                self.estop(cause, Instant::now());
                self.update_views();
                return wall0.elapsed();
            }
            Some((Response::Park, cause)) if self.parking.is_none() => {
                let cause = cause.clone();
                self.park(&cause);
            }
            _ => {}
        }
        // Without a fresh reading nothing new is commanded (the servos keep their last goal).
        let hold = matches!(response, Some((Response::Hold, _))) || obs.is_none();

        // The mode (or the parking ramp) proposes a goal.
        let mut virtual_wait = Duration::ZERO;
        let mut trace: Option<TraceSample> = None;
        let mut finished_trial: Option<TrialEnd> = None;
        let proposal = if let Some(p) = &self.parking {
            let s = ((t - p.start_t) / self.session.safety.park_time_s.max(1e-3)).clamp(0.0, 1.0)
                as f32;
            let mut g = p.from;
            for (i, v) in g.iter_mut().enumerate() {
                *v = p.from[i] + (p.to[i] - p.from[i]) * s;
            }
            Proposal {
                goal: Some(g),
                leader_raw: None,
                finished: s >= 1.0,
            }
        } else {
            let active = std::mem::replace(&mut self.active, Active::None);
            let (prop, back) = match active {
                Active::Teleop(mut m) => {
                    let mut parts = self.ctx_parts();
                    let p = m.propose(&parts.view(obs.as_ref()));
                    (p, Active::Teleop(m))
                }
                Active::Record(mut m) => {
                    let p = {
                        let mut parts = self.ctx_parts();
                        let mut ctx = parts.ctx();
                        ctx.obs = obs.as_ref();
                        m.propose(&mut ctx)
                    };
                    (p, Active::Record(m))
                }
                Active::Replay(mut m) => {
                    let mut parts = self.ctx_parts();
                    let p = m.propose(&parts.view(obs.as_ref()));
                    (p, Active::Replay(m))
                }
                Active::Policy(mut m) => {
                    let w0 = Instant::now();
                    let probe_due = self.probe.as_ref().is_some_and(|p| p.due(w0));
                    let frame = m.frame();
                    let (out, probe_input) = {
                        let mut parts = self.ctx_parts();
                        let ctx = parts.view(obs.as_ref());
                        let input = if probe_due { m.input(&ctx) } else { None };
                        (m.propose(&ctx), input)
                    };
                    if let (Some(p), Some(input)) = (self.probe.as_mut(), probe_input) {
                        p.offer(frame, input, w0);
                    }
                    if self.virtual_time {
                        virtual_wait = w0.elapsed();
                    }
                    if let Some(e) = &out.error {
                        self.events.error(t, format!("inference failed: {e}"));
                    }
                    match out.overrun {
                        Some(reused) => {
                            let trip = self.dogs.inference_overrun(reused);
                            self.on_trip(&trip);
                        }
                        None if out.raw.is_some() => self.dogs.inference_ok(),
                        None => {}
                    }
                    self.last_policy_latency =
                        (m.latency.percentile(50.0), m.latency.percentile(99.0));
                    self.phase_view.frame = m.frame();
                    self.phase_view.max_frames = m.max_frames();
                    self.phase_view.phase = m.phase();
                    trace = out.end.is_none().then_some(TraceSample {
                        t,
                        raw: out.raw,
                        smoothed: out.smoothed,
                        measured: self.position,
                        seam: out.seam,
                    });
                    finished_trial = out.end;
                    (out.proposal, Active::Policy(m))
                }
                Active::None => (Proposal::hold(), Active::None),
            };
            self.active = back;
            prop
        };

        if let Some(end) = finished_trial {
            if let Active::Policy(m) = std::mem::replace(&mut self.active, Active::None) {
                self.end_trial(m, end);
            }
        }

        // Hold = command the observed position (when we have one); else send nothing.
        let wanted = if hold {
            obs.as_ref().map(|o| o.position)
        } else {
            proposal.goal
        };
        let mut sent: Option<Joints> = None;
        if let Some(goal) = wanted {
            if self.have_position {
                let clamped = self.clamp.apply(&goal, &self.position);
                let io0 = Instant::now();
                let result = self.follower.send_action(&clamped.goal);
                self.io_wall += io0.elapsed();
                match result {
                    Ok(actual) => {
                        sent = Some(actual);
                        self.goal = Some(actual);
                    }
                    Err(e) => {
                        if let Some(trip) = self.dogs.check_bus(Some(&e.to_string())) {
                            if self.on_trip(&trip) == Response::EStop {
                                self.estop(trip.cause.clone(), Instant::now());
                                self.update_views();
                                return wall0.elapsed();
                            }
                        }
                    }
                }
            }
        }

        // Recording stores exactly what was sent.
        if let (Some(sent), Active::Record(_)) = (sent, &self.active) {
            if !hold {
                let raw = proposal.leader_raw.unwrap_or(sent);
                let state = obs.as_ref().map(|o| o.position).unwrap_or(self.position);
                if let Active::Record(mut r) = std::mem::replace(&mut self.active, Active::None) {
                    {
                        let mut parts = self.ctx_parts();
                        r.after_send(&mut parts.ctx(), &state, &sent, &raw);
                    }
                    self.active = Active::Record(r);
                }
            }
        }

        if let (Some(sent), Active::Policy(_)) = (sent, &self.active) {
            if !hold {
                let state = obs.as_ref().map(|o| o.position).unwrap_or(self.position);
                self.record_trial_frame(&state, &sent);
            }
        }

        if let Some(mut s) = trace {
            s.measured = self.position;
            let cap = (self.fps as usize * 5).max(10);
            let tr = Arc::make_mut(&mut self.traces);
            if tr.len() >= cap {
                tr.pop_front();
            }
            tr.push_back(s);
        }

        if proposal.finished || finished_trial.is_some() {
            if self.parking.is_some() {
                self.parking = None;
                self.safety_event(SafetyEvent::ParkDone);
                self.events.info(t, "parked: torque off");
            } else {
                self.park("mode finished");
            }
        }
        self.update_views();
        wall0.elapsed().saturating_sub(virtual_wait)
    }

    /// Deadline watchdog and publishing after a tick's work.
    fn after_step(&mut self, work: Duration) {
        let moving = matches!(
            self.safety.state(),
            SafetyState::Armed(_) | SafetyState::Parking
        );
        if moving {
            if let Some(trip) = self.dogs.check_deadline(work.as_secs_f64()) {
                match self.on_trip(&trip) {
                    Response::EStop => self.estop(trip.cause.clone(), Instant::now()),
                    _ => self.hold_next = true,
                }
            }
        }
        self.publish();
    }

    fn update_views(&mut self) {
        let totals = self
            .opts
            .sink
            .as_ref()
            .map(|s| s.totals())
            .unwrap_or((0, 0));
        match &self.active {
            Active::Record(r) => {
                self.episode = r.view(totals);
                // The phase clock runs during recordings too: the phase a PACT model trained on
                // this dataset will be fed at this frame.
                let max = self.phase_view.max_frames.max(1);
                self.phase_view.frame = self.episode.frame;
                self.phase_view.phase = (self.episode.frame as f32 / max as f32).clamp(0.0, 1.0);
            }
            Active::Replay(r) => {
                let (f, n) = r.progress();
                self.episode.frame = f;
                self.episode.total = n;
                self.episode.record_phase = None;
                self.episode.elapsed_s = f as f64 / r.fps().max(1) as f64;
                self.episode.remaining_s = n.saturating_sub(f) as f64 / r.fps().max(1) as f64;
            }
            Active::Policy(p) => {
                self.episode.index = self.trial_index;
                self.episode.frame = p.frame();
                self.episode.record_phase = None;
                self.episode.elapsed_s = p.frame() as f64 / self.fps.max(1) as f64;
                self.episode.remaining_s =
                    p.max_frames().saturating_sub(p.frame()) as f64 / self.fps.max(1) as f64;
            }
            _ => {
                self.episode.dataset_episodes = totals.0;
                self.episode.dataset_frames = totals.1;
            }
        }
        if let Some(s) = &self.status {
            self.phase_view.stages = s.stages.clone();
            self.phase_view.stage_index = Some(s.stage_index);
        }
    }

    fn publish(&mut self) {
        self.seq += 1;
        let policy = self.runner_spec().map(|spec| PolicyView {
            name: self.policy_name.clone().unwrap_or_else(|| "policy".into()),
            arch: spec.arch.clone(),
            dim: spec.dim,
            temporal_ensemble: self.temporal_ensemble,
            te_coeff: self.temporal_ensemble.then_some(self.te_coeff),
            chunk_size: spec.chunk_size,
            n_action_steps: if self.temporal_ensemble {
                1
            } else {
                spec.n_action_steps
            },
            queue_depth: match &self.active {
                Active::Policy(p) => p.selector().queue_depth(),
                _ => 0,
            },
        });
        let snap = Snapshot {
            seq: self.seq,
            t: self.clock.now(),
            backend: self.backend.clone(),
            session_name: self.session.session.name.clone(),
            task: self.status.as_ref().map(|s| s.task.clone()),
            safety: self.safety.state().clone(),
            joints: JointsView {
                follower: self.position,
                leader: self.leader_pos,
                goal: self.goal,
                limits: *self.clamp.limits(),
                health: self.health,
            },
            phase: self.phase_view.clone(),
            traces: Arc::clone(&self.traces),
            episode: self.episode.clone(),
            cameras: self.frames.iter().flatten().cloned().collect(),
            stats: LoopStats {
                nominal_hz: self.rate() as f64,
                achieved_hz: self.achieved_hz,
                inference_p50_ms: self.last_policy_latency.0,
                inference_p99_ms: self.last_policy_latency.1,
                inference_overruns: self.dogs.inference_overruns,
                bus_errors: self.dogs.bus_errors,
                per_motor_errors: self.follower.error_counters(),
                missed_deadlines: self.dogs.missed_deadlines,
                estop_latency_ms: self.estop_latency_ms,
            },
            policy,
            events: self.events.shared(),
            pending_trial: self.pending_trial.as_ref().map(|(p, _)| p.clone()),
            preflight_failures: self.preflight_failures.clone(),
            replay_episodes: self
                .opts
                .replay
                .as_ref()
                .map(|r| r.episodes())
                .unwrap_or_default(),
            models: Arc::clone(&self.models),
            selected_model: self
                .policy_name
                .as_ref()
                .and_then(|n| self.models.iter().position(|m| &m.name == n)),
            results: Arc::clone(&self.results),
            calibration: self.calibrator.view(),
            phase_saliency: self.probe.as_mut().map(|p| {
                p.poll();
                p.view()
            }),
        };
        self.snapshot = Arc::new(snap);
    }

    fn runner_spec(&self) -> Option<&crate::policy::PolicySpec> {
        match &self.active {
            Active::Policy(p) => Some(p.runner().spec()),
            _ => self.runner.as_ref().map(Runner::spec),
        }
    }

    /// Final shutdown: stop recording, torque off, flush the dataset, disconnect. `run` calls
    /// it at the end; synchronous users call it once when done.
    pub fn close(&mut self) {
        self.finish_mode();
        self.torque_off();
        let t = self.now();
        if let Some(sink) = self.opts.sink.as_mut() {
            if let Err(e) = sink.finish() {
                self.events
                    .error(t, format!("finishing the dataset failed: {e}"));
            }
        }
        if let Err(e) = self.follower.disconnect() {
            self.events.error(t, format!("disconnect failed: {e}"));
        }
        if let Some(l) = self.leader.as_mut() {
            let _ = l.disconnect();
        }
        self.events.info(t, "control loop stopped");
        self.publish();
    }

    /// Run until Shutdown (or the command channel closes), publishing every tick. Between
    /// ticks wait on the command channel until the next period starts; on an unpaced
    /// simulated clock only drain it.
    pub fn run(
        mut self,
        commands: mpsc::Receiver<Command>,
        snapshots: watch::Sender<Arc<Snapshot>>,
    ) {
        let mut next_wall = Instant::now();
        loop {
            // The rate changes with the armed mode (teleop_fps for plain teleop).
            let period = Duration::from_secs_f64(self.period());
            let work = self.step();
            self.after_step(work);
            let _ = snapshots.send(self.snapshot());
            if self.finished() {
                break;
            }
            next_wall += period;
            let now = Instant::now();
            if next_wall + period < now {
                next_wall = now; // far behind: do not race to catch up
            }
            let mut disconnected = false;
            if self.virtual_time {
                let mut batch = Vec::new();
                loop {
                    match commands.try_recv() {
                        Ok(c) => batch.push(c),
                        Err(mpsc::TryRecvError::Empty) => break,
                        Err(mpsc::TryRecvError::Disconnected) => {
                            disconnected = true;
                            break;
                        }
                    }
                }
                if !batch.is_empty() {
                    self.handle_all(batch);
                    let _ = snapshots.send(self.snapshot());
                }
            } else {
                loop {
                    let wait = next_wall.saturating_duration_since(Instant::now());
                    match commands.recv_timeout(wait) {
                        Ok(c) => {
                            let mut batch = vec![c];
                            while let Ok(c) = commands.try_recv() {
                                batch.push(c);
                            }
                            self.handle_all(batch);
                            let _ = snapshots.send(self.snapshot());
                        }
                        Err(mpsc::RecvTimeoutError::Timeout) => break,
                        Err(mpsc::RecvTimeoutError::Disconnected) => {
                            disconnected = true;
                            break;
                        }
                    }
                }
            }
            if disconnected && !self.shutdown {
                // The front end is gone: stop safely.
                self.handle(Command::Shutdown);
            }
            let next = self.clock.now() + self.period();
            self.clock.advance_to(next);
        }
        self.close();
        let _ = snapshots.send(self.snapshot());
    }
}

/// Borrowed pieces of the loop a mode may touch.
struct CtxParts<'a> {
    t: f64,
    position: Joints,
    leader: Option<Joints>,
    frames: Vec<(String, Frame)>,
    status: Option<&'a TaskStatus>,
    oracle: Option<&'a mut (dyn TaskOracle + 'static)>,
    sink: Option<&'a mut (dyn EpisodeSink + 'static)>,
    events: &'a mut EventLog,
}

impl<'a> CtxParts<'a> {
    fn ctx(&mut self) -> ModeCtx<'_> {
        ModeCtx {
            t: self.t,
            obs: None,
            position: self.position,
            leader: self.leader,
            frames: &self.frames,
            status: self.status,
            oracle: self.oracle.as_deref_mut(),
            sink: self.sink.as_deref_mut(),
            events: &mut *self.events,
        }
    }

    fn view(&mut self, obs: Option<&'a Observation>) -> ModeCtx<'_> {
        let mut c = self.ctx();
        c.obs = obs;
        c
    }
}

fn empty_snapshot(session: &Session) -> Snapshot {
    Snapshot {
        seq: 0,
        t: 0.0,
        backend: String::new(),
        session_name: session.session.name.clone(),
        task: None,
        safety: SafetyState::Disarmed,
        joints: JointsView {
            follower: [0.0; NUM_JOINTS],
            leader: None,
            goal: None,
            limits: [crate::robot::JointLimit { min: 0.0, max: 0.0 }; NUM_JOINTS],
            health: Default::default(),
        },
        phase: PhaseView::default(),
        traces: Arc::new(VecDeque::new()),
        episode: EpisodeView::default(),
        cameras: Vec::new(),
        stats: LoopStats::default(),
        policy: None,
        events: Arc::new(VecDeque::new()),
        pending_trial: None,
        preflight_failures: Vec::new(),
        replay_episodes: Vec::new(),
        models: Arc::new(Vec::new()),
        selected_model: None,
        results: Arc::new(Vec::new()),
        calibration: CalibrationView::default(),
        phase_saliency: None,
    }
}

/// The running loop, seen from a front end.
pub struct ControlHandle {
    /// The newest snapshot (1-deep: stale ones are dropped).
    pub snapshots: watch::Receiver<Arc<Snapshot>>,
    /// Commands to the loop. Prefer [`Command::estop_now`] for e-stops (latency measured
    /// from the key press).
    pub commands: mpsc::Sender<Command>,
    thread: std::thread::JoinHandle<()>,
}

impl ControlHandle {
    /// Wait for the loop thread to end (after a Shutdown).
    pub fn join(self) -> Result<(), ControlError> {
        self.thread.join().map_err(|p| {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            ControlError::Panicked(msg)
        })
    }
}

/// Connect the bench and run the loop on its own thread with default wiring.
pub fn spawn(bench: Bench, session: Session) -> Result<ControlHandle, ControlError> {
    spawn_with(bench, session, ControlOptions::default())
}

/// Connect the bench and run the loop on its own thread.
pub fn spawn_with(
    bench: Bench,
    session: Session,
    opts: ControlOptions,
) -> Result<ControlHandle, ControlError> {
    let lp = ControlLoop::with_options(bench, session, opts)?;
    let (tx, rx) = mpsc::channel();
    let (snap_tx, snap_rx) = watch::channel(lp.snapshot());
    let thread = std::thread::Builder::new()
        .name("pact-control".into())
        .spawn(move || lp.run(rx, snap_tx))
        .map_err(ControlError::Spawn)?;
    Ok(ControlHandle {
        snapshots: snap_rx,
        commands: tx,
        thread,
    })
}
