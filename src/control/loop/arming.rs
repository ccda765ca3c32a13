//! Arming: pre-flight against the bench's facts, torque on, and starting the requested
//! mode; and ending a mode cleanly when the arm parks.

use super::{Active, ControlLoop};
use crate::control::modes::policy::PolicyMode;
use crate::control::modes::record::{RecordControl, RecordMode, RecordPlan};
use crate::control::modes::replay::ReplayMode;
use crate::control::modes::teleop::TeleopMode;
use crate::control::preflight::{self, BenchFacts, CalibrationStatus, PreflightInput};
use crate::control::runner::Runner;
use crate::control::safety::SafetyEvent;
use crate::control::snapshot::ArmedMode;
use crate::robot::NUM_JOINTS;

impl ControlLoop {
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
            // The sim publishes its task's object positions when the session asks for them.
            env_state_dim: self
                .session
                .sim
                .as_ref()
                .filter(|s| s.environment_state)
                .map(|s| crate::robot::sim::tasks::environment_state_names(s.task).len()),
            fps: self.fps,
            follower: self.have_position.then_some(self.position),
            leader: self.leader_pos,
            has_leader: self.leader.is_some(),
        }
    }

    pub(super) fn arm(&mut self, mode: ArmedMode) {
        let t = self.now();
        if self.calibrator.in_progress() {
            self.events.warn(
                t,
                "a calibration is in progress: finish it (Enter) or cancel it (x) before arming",
            );
            return;
        }
        if self.trials.pending.is_some() && mode == ArmedMode::Policy && self.oracle.is_none() {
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
        self.trials.pending = self
            .trials
            .pending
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
            ArmedMode::Teleop => {
                // The sim's operator starts a demonstration now and keeps demonstrating.
                if let Some(o) = self.oracle.as_mut() {
                    o.demonstrate_continuously();
                }
                Active::Teleop(TeleopMode::new())
            }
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
                        self.session.sim.as_ref().map_or(0, |x| x.seed) + self.trials.index as u64;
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

    /// End the active mode cleanly (saving what must be saved).
    pub(super) fn finish_mode(&mut self) {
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
}
