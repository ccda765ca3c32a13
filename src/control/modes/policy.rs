//! Autonomous mode: the policy runs on its own thread ([`Runner`]); every tick the loop asks
//! for a chunk when the [`ActionSelector`] needs one (every tick with temporal ensembling,
//! once per `n_action_steps` when chunked) and takes whatever has arrived, never waiting.
//! A late chunk is shifted by its lag so its first action lines up with the tick it is used
//! at. No chunk in time is an inference overrun: the ensemble's history (or the chunk queue)
//! is reused when it has an action, else the arm holds; both are counted.
//!
//! PACT's phase is frame / the maximum episode length the checkpoint was trained with (the
//! session's max_episode_frames when the checkpoint does not say), clamped to [0, 1]: the
//! same denominator as in training, whatever the session's time limit. On a simulated clock that
//! is not paced to the wall (headless evaluation), simulated time stands still while the
//! model thinks, so the loop waits for each chunk: results are reproducible for a seed.
//!
//! A trial ends when the sim's success detector fires, its time limit passes, or the episode
//! reaches max_episode_frames.

use std::time::Duration;

use super::{ModeCtx, Proposal};
use crate::control::runner::{LatencyWindow, Runner};
use crate::policy::ensemble::{ActionSelector, Execution};
use crate::policy::PolicyInput;
use crate::robot::{Joints, NUM_JOINTS};

/// How long a virtual-time inference may take before it counts as an overrun.
const VIRTUAL_WAIT: Duration = Duration::from_secs(30);

/// Why a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrialEnd {
    Success,
    TimeLimit,
    MaxFrames,
}

/// What one policy tick produced, for the loop's traces and counters.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PolicyTick {
    pub proposal: Proposal,
    /// First action of the newest chunk (aligned to this tick).
    pub raw: Option<Joints>,
    /// The action executed (TE-smoothed or chunk element).
    pub smoothed: Option<Joints>,
    /// A new chunk started at this tick (chunked execution).
    pub seam: bool,
    /// Some(reused) when inference overran this tick.
    pub overrun: Option<bool>,
    /// An inference error to report.
    pub error: Option<String>,
    pub end: Option<TrialEnd>,
}

/// Policy-mode state for one trial.
pub struct PolicyMode {
    runner: Runner,
    selector: ActionSelector,
    max_frames: usize,
    /// Denominator of PACT's phase.
    phase_len: usize,
    frame: usize,
    tick: u64,
    virtual_time: bool,
    chunks_received: u64,
    pub latency: LatencyWindow,
}

fn to_joints(v: &[f32]) -> Option<Joints> {
    let j: Joints = v.try_into().ok()?;
    j.iter().all(|x| x.is_finite()).then_some(j)
}

impl PolicyMode {
    /// `te`: Some(coeff) for temporal ensembling, None for chunked execution.
    pub fn new(runner: Runner, te: Option<f32>, max_frames: usize, virtual_time: bool) -> Self {
        let spec = runner.spec().clone();
        let execution = match te {
            Some(coeff) => Execution::TemporalEnsemble { coeff },
            None => Execution::Chunked {
                n_action_steps: spec.n_action_steps,
            },
        };
        PolicyMode {
            selector: ActionSelector::new(execution, spec.chunk_size.max(1)),
            runner,
            max_frames: max_frames.max(1),
            phase_len: spec.max_episode_length.unwrap_or(max_frames).max(1),
            frame: 0,
            tick: 0,
            virtual_time,
            chunks_received: 0,
            latency: LatencyWindow::default(),
        }
    }

    pub fn frame(&self) -> usize {
        self.frame
    }
    pub fn max_frames(&self) -> usize {
        self.max_frames
    }
    pub fn phase(&self) -> f32 {
        crate::policy::phase::phase_of(self.frame, self.phase_len)
    }
    pub fn selector(&self) -> &ActionSelector {
        &self.selector
    }
    pub fn runner(&self) -> &Runner {
        &self.runner
    }
    /// Give the runner back (to reuse the loaded model for the next trial).
    pub fn into_runner(self) -> Runner {
        self.runner
    }

    /// The policy input of this tick (None while a camera the model needs has no frame, or
    /// the model needs this tick's environment state and the follower read failed).
    pub fn input(&self, ctx: &ModeCtx<'_>) -> Option<PolicyInput> {
        let spec = self.runner.spec();
        let mut images = Vec::new();
        for (name, _) in &spec.cameras {
            let (_, f) = ctx.frames.iter().find(|(n, _)| n == name)?;
            images.push((name.clone(), f.clone()));
        }
        let env_state = match spec.env_state_dim {
            0 => None,
            // Pre-flight checked that the bench publishes it; a failed read skips the tick.
            _ => Some(ctx.obs?.env_state.clone()?),
        };
        Some(PolicyInput {
            state: ctx.position.to_vec(),
            images,
            phase: self.phase(),
            env_state,
        })
    }

    /// Check a chunk and drop its first `lag` actions, padding with the last one so TE still
    /// sees `chunk_size` steps.
    fn align(&self, chunk: Vec<Vec<f32>>, lag: usize) -> Result<Vec<Vec<f32>>, String> {
        let c = self.selector.chunk_size();
        if chunk.len() != c || chunk.iter().any(|a| a.len() != NUM_JOINTS) {
            return Err(format!(
                "policy returned a {}-step chunk of {}-dim actions; expected {c} × {NUM_JOINTS}",
                chunk.len(),
                chunk.first().map_or(0, Vec::len)
            ));
        }
        let lag = lag.min(c - 1);
        let mut out: Vec<Vec<f32>> = chunk[lag..].to_vec();
        let last = out.last().cloned().unwrap_or_default();
        while out.len() < c {
            out.push(last.clone());
        }
        Ok(out)
    }

    fn trial_end(&self, ctx: &ModeCtx<'_>) -> Option<TrialEnd> {
        if let Some(s) = ctx.status {
            if s.success {
                return Some(TrialEnd::Success);
            }
            if s.timed_out() {
                return Some(TrialEnd::TimeLimit);
            }
        }
        (self.frame >= self.max_frames).then_some(TrialEnd::MaxFrames)
    }

    pub fn propose(&mut self, ctx: &ModeCtx<'_>) -> PolicyTick {
        let mut out = PolicyTick::default();
        if let Some(end) = self.trial_end(ctx) {
            out.end = Some(end);
            out.proposal = Proposal::finished();
            return out;
        }
        let tick = self.tick;
        self.tick += 1;
        let Some(input) = self.input(ctx) else {
            // A camera the model needs has no frame: the stale-frame watchdog reports it.
            return out;
        };
        let mut reply = None;
        let mut pending_input = None;
        if self.virtual_time {
            if self.selector.needs_inference() && self.runner.submit(tick, input) {
                reply = self.runner.wait(VIRTUAL_WAIT);
            }
        } else {
            reply = self.runner.poll();
            pending_input = Some(input);
        }
        let mut action = None;
        if let Some(r) = reply {
            self.latency.push(r.elapsed.as_secs_f64() * 1000.0);
            let lag = (tick - r.tick.min(tick)) as usize;
            match r.chunk.and_then(|c| self.align(c, lag)) {
                Ok(chunk) => {
                    out.raw = to_joints(&chunk[0]);
                    action = Some(self.selector.push_chunk(&chunk));
                    self.chunks_received += 1;
                    out.seam = matches!(self.selector.execution(), Execution::Chunked { .. });
                }
                Err(e) => out.error = Some(e),
            }
        }
        if action.is_none() {
            let due = self.selector.needs_inference();
            action = self.selector.next_without_inference();
            // Before the first chunk the arm simply waits; after it, a missing chunk is an overrun.
            if due && self.chunks_received > 0 {
                out.overrun = Some(action.is_some());
            }
        }
        if let Some(input) = pending_input {
            let te = matches!(
                self.selector.execution(),
                Execution::TemporalEnsemble { .. }
            );
            // Chunked: ask one tick ahead so the next chunk is there when the queue runs dry.
            if !self.runner.busy() && (te || self.selector.queue_depth() <= 1) {
                self.runner.submit(tick, input);
            }
        }
        self.frame += 1;
        out.smoothed = action.as_deref().and_then(to_joints);
        out.proposal = match out.smoothed {
            Some(g) => Proposal::goal(g),
            None => Proposal::hold(),
        };
        out
    }
}
