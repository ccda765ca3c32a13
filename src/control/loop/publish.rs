//! The snapshot publisher: the episode and phase views brought up to date after every
//! command and tick, and the immutable `Arc<Snapshot>` the front ends read.

use std::collections::VecDeque;
use std::sync::Arc;

use super::{Active, ControlLoop};
use crate::control::snapshot::*;
use crate::robot::NUM_JOINTS;
use crate::session::Session;

impl ControlLoop {
    pub(super) fn update_views(&mut self) {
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
                // The episode's own progress; the session's episode count stays as it is.
                let (f, n) = r.progress();
                let fps = r.fps().max(1);
                self.replay_view = Some(ReplayProgress {
                    episode: r.episode_index(),
                    frame: f,
                    frames: n,
                    fps,
                });
                self.episode.frame = f;
                self.episode.record_phase = None;
                self.episode.elapsed_s = f as f64 / fps as f64;
                self.episode.remaining_s = n.saturating_sub(f) as f64 / fps as f64;
                let max = self.phase_view.max_frames.max(1);
                self.phase_view.frame = f;
                self.phase_view.phase = (f as f32 / max as f32).clamp(0.0, 1.0);
            }
            Active::Policy(p) => {
                self.episode.index = self.trials.index;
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

    pub(super) fn publish(&mut self) {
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
            pending_trial: self.trials.pending.as_ref().map(|(p, _)| p.clone()),
            preflight_failures: self.preflight_failures.clone(),
            replay_episodes: self
                .opts
                .replay
                .as_ref()
                .map(|r| r.episodes())
                .unwrap_or_default(),
            recorded_episodes: self
                .opts
                .sink
                .as_ref()
                .map(|s| s.episode_list())
                .unwrap_or_default(),
            replay: self.replay_view,
            models: Arc::clone(&self.models),
            selected_model: self
                .policy_name
                .as_ref()
                .and_then(|n| self.models.iter().position(|m| &m.name == n)),
            results: Arc::clone(&self.trials.results),
            calibration: self.calibrator.view(),
            phase_saliency: self.probe.as_mut().map(|p| {
                p.poll();
                p.view()
            }),
        };
        self.snapshot = Arc::new(snap);
    }
}

/// The snapshot before the first reading.
pub(crate) fn empty_snapshot(session: &Session) -> Snapshot {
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
        recorded_episodes: Vec::new(),
        replay: None,
        models: Arc::new(Vec::new()),
        selected_model: None,
        results: Arc::new(Vec::new()),
        calibration: CalibrationView::default(),
        phase_saliency: None,
    }
}
