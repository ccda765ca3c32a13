//! Recording: episodes of `episode_time_s` then a reset phase of `reset_time_s` (teleop, not
//! recorded), for the planned number of episodes. Controls: next (save the episode, or end the
//! reset early), failed (save the episode tagged as a failed demonstration: it stays in the
//! dataset, training skips it), re-record (drop the episode and record it again after a
//! reset), stop (save and finish). A dataset that holds other tasks only is not recorded into
//! unless its sink allows a new task (the sink's `check_task`). Each recorded tick pushes
//! a [`FrameRecord`] with the clamped sent action, the raw leader action and the sim stage.
//! In the sim the scene is reset per episode with seed = session seed + episode index.
//! A failed save (or frame, or episode start) ends the recording with a true count in the
//! event log: "saved 2 of 10 episodes; 8 lost: <reason>".

use super::teleop::TeleopMode;
use super::{ModeCtx, Proposal};
use crate::control::snapshot::{EpisodeView, RecordPhase};
use crate::dataset::FrameRecord;

/// Recording settings from the session.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordPlan {
    pub fps: u32,
    pub episode_time_s: f64,
    pub reset_time_s: f64,
    pub episodes: usize,
    pub task: String,
    pub seed: u64,
    /// Sim: end an episode this many seconds after the task oracle reports success, as an
    /// operator ends a demonstration when the task is done. None: every episode runs
    /// `episode_time_s` (hardware, where the operator presses next; or padded ablations).
    pub end_after_success_s: Option<f64>,
}

/// Operator controls while recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecordControl {
    Next,
    ReRecord,
    Stop,
    MarkFailed,
}

/// The recorder state.
#[derive(Debug)]
pub struct RecordMode {
    plan: RecordPlan,
    teleop: TeleopMode,
    phase: RecordPhase,
    /// Ticks into the current phase.
    phase_ticks: usize,
    /// Frames buffered in the episode in progress.
    frames: usize,
    /// An episode is open in the sink.
    open: bool,
    /// Start a new episode on the next tick (after the scene reset).
    begin_next: bool,
    /// Seed of the scene reset the loop must apply before the next reading.
    scene_reset: Option<u64>,
    saved: usize,
    failures: usize,
    done: bool,
    /// The stop has been handled (and logged).
    stopped: bool,
    /// Why the recording stopped early, losing episodes.
    lost: Option<String>,
    /// The sink's open-time notices (crash recovery) have been logged.
    noticed: bool,
    /// Tick of the current episode at which the task oracle first reported success.
    success_tick: Option<usize>,
}

impl RecordMode {
    pub fn new(plan: RecordPlan) -> Self {
        RecordMode {
            plan,
            teleop: TeleopMode::new(),
            phase: RecordPhase::Episode,
            phase_ticks: 0,
            frames: 0,
            open: false,
            begin_next: true,
            scene_reset: None,
            saved: 0,
            failures: 0,
            done: false,
            stopped: false,
            lost: None,
            noticed: false,
            success_tick: None,
        }
    }

    /// Why the recording stopped before its planned episodes were saved, if it did.
    pub fn lost(&self) -> Option<&str> {
        self.lost.as_deref()
    }

    /// Stop recording after a failure, logging what was saved and what is lost.
    fn fail(&mut self, ctx: &mut ModeCtx<'_>, reason: String) {
        let planned = self.plan.episodes.max(self.saved + 1);
        ctx.events.error(
            ctx.t,
            format!(
                "saved {} of {planned} episodes; {} lost: {reason}",
                self.saved,
                planned - self.saved
            ),
        );
        self.lost = Some(reason);
        self.open = false;
        self.done = true;
    }

    /// The task was done long enough ago that the episode ends (sim, `end_after_success_s`).
    fn settled_after_success(&mut self, success: bool) -> bool {
        let Some(settle_s) = self.plan.end_after_success_s else {
            return false;
        };
        if success && self.success_tick.is_none() {
            self.success_tick = Some(self.phase_ticks);
        }
        let settle = (settle_s * self.plan.fps as f64).round() as usize;
        self.success_tick
            .is_some_and(|t| self.phase_ticks >= t + settle)
    }

    fn episode_ticks(&self) -> usize {
        ((self.plan.episode_time_s * self.plan.fps as f64).round() as usize).max(1)
    }

    fn reset_ticks(&self) -> usize {
        (self.plan.reset_time_s * self.plan.fps as f64).round() as usize
    }

    /// Episodes saved since this recording started.
    pub fn saved(&self) -> usize {
        self.saved
    }

    /// The scene reset the loop must apply before reading (sim), taken once.
    pub fn take_scene_reset(&mut self) -> Option<u64> {
        self.scene_reset.take()
    }

    /// Plan the scene reset for the next episode; `dataset_episodes` already saved.
    pub fn prepare(&mut self, dataset_episodes: usize) {
        self.scene_reset = Some(self.plan.seed.wrapping_add(dataset_episodes as u64));
        self.begin_next = true;
    }

    fn start_reset_phase(&mut self, ctx: &mut ModeCtx<'_>) {
        if self.reset_ticks() == 0 {
            self.start_next_episode(ctx);
            return;
        }
        self.phase = RecordPhase::Reset;
        self.phase_ticks = 0;
    }

    fn start_next_episode(&mut self, ctx: &mut ModeCtx<'_>) {
        let done = ctx.sink.as_ref().map(|s| s.totals().0).unwrap_or(0);
        self.phase = RecordPhase::Episode;
        self.phase_ticks = 0;
        self.prepare(done);
    }

    /// Restrict this recording to `n` more episodes (re-recording one episode).
    pub fn record_only(&mut self, n: usize) {
        self.plan.episodes = n.max(1);
    }

    fn save(&mut self, ctx: &mut ModeCtx<'_>, failed: bool) {
        if !self.open {
            return;
        }
        self.open = false;
        let Some(sink) = ctx.sink.as_deref_mut() else {
            return;
        };
        if self.frames == 0 {
            let _ = sink.discard_episode();
            return;
        }
        let r = if failed {
            sink.save_failed_episode()
        } else {
            sink.save_episode()
        };
        match r {
            Ok(k) => {
                self.saved += 1;
                let tag = if failed {
                    self.failures += 1;
                    ", tagged a failed demonstration"
                } else {
                    ""
                };
                ctx.events.info(
                    ctx.t,
                    format!("saved episode {k} ({} frames{tag})", self.frames),
                );
            }
            Err(e) => {
                let n = self.frames;
                self.fail(ctx, format!("saving an episode of {n} frames failed: {e}"));
            }
        }
        self.frames = 0;
    }

    fn discard(&mut self, ctx: &mut ModeCtx<'_>, why: &str) {
        if self.open {
            if let Some(sink) = ctx.sink.as_deref_mut() {
                if let Err(e) = sink.discard_episode() {
                    ctx.events
                        .error(ctx.t, format!("discarding the episode failed: {e}"));
                }
            }
            ctx.events.info(
                ctx.t,
                format!(
                    "discarded the episode in progress ({} frames): {why}",
                    self.frames
                ),
            );
        }
        self.open = false;
        self.frames = 0;
    }

    fn end_episode(&mut self, ctx: &mut ModeCtx<'_>, failed: bool) {
        self.save(ctx, failed);
        // a failed demonstration is kept but recorded again: it does not count towards the plan
        if self.saved - self.failures >= self.plan.episodes {
            self.done = true;
        } else {
            self.start_reset_phase(ctx);
        }
    }

    /// An operator control.
    pub fn control(&mut self, c: RecordControl, ctx: &mut ModeCtx<'_>) {
        match (c, self.phase) {
            (RecordControl::Next, RecordPhase::Episode) => self.end_episode(ctx, false),
            (RecordControl::Next, RecordPhase::Reset) => self.start_next_episode(ctx),
            (RecordControl::ReRecord, RecordPhase::Episode) => {
                self.discard(ctx, "re-record");
                self.start_reset_phase(ctx);
            }
            (RecordControl::ReRecord, RecordPhase::Reset) => ctx.events.warn(
                ctx.t,
                "the last episode is already saved; re-record works while an episode is recording",
            ),
            // `x` stops, then the park that follows stops again (finish_mode): log it once.
            (RecordControl::Stop, _) if self.stopped => {}
            (RecordControl::Stop, _) => {
                self.stopped = true;
                self.save(ctx, false);
                self.done = true;
                ctx.events.info(
                    ctx.t,
                    format!("recording stopped after {} episodes", self.saved),
                );
            }
            (RecordControl::MarkFailed, RecordPhase::Episode) => self.end_episode(ctx, true),
            (RecordControl::MarkFailed, RecordPhase::Reset) => ctx
                .events
                .warn(ctx.t, "no episode is recording (reset phase)"),
        }
    }

    /// Advance the phase clock and teleoperate.
    pub fn propose(&mut self, ctx: &mut ModeCtx<'_>) -> Proposal {
        if self.done {
            return Proposal::finished();
        }
        if !self.noticed {
            self.noticed = true;
            if let Some(sink) = ctx.sink.as_deref_mut() {
                for n in sink.take_notices() {
                    ctx.events.warn(ctx.t, n);
                }
            }
        }
        match self.phase {
            RecordPhase::Episode => {
                if self.begin_next {
                    self.begin_next = false;
                    let task = self.plan.task.clone();
                    if let Some(Err(why)) = ctx.sink.as_deref().map(|s| s.check_task(&task)) {
                        ctx.events.error(ctx.t, format!("not recording: {why}"));
                        self.done = true;
                        return Proposal::finished();
                    }
                    match ctx.sink.as_deref_mut().map(|s| s.begin_episode(&task)) {
                        Some(Ok(())) => {
                            self.open = true;
                            self.frames = 0;
                            self.phase_ticks = 0;
                            self.success_tick = None;
                        }
                        Some(Err(e)) => {
                            self.fail(ctx, format!("cannot start an episode: {e}"));
                            return Proposal::finished();
                        }
                        None => {
                            ctx.events.error(ctx.t, "no dataset is open to record into");
                            self.done = true;
                            return Proposal::finished();
                        }
                    }
                } else if self.phase_ticks >= self.episode_ticks()
                    || self.settled_after_success(ctx.status.is_some_and(|s| s.success))
                {
                    self.end_episode(ctx, false);
                    if self.done {
                        return Proposal::finished();
                    }
                }
            }
            RecordPhase::Reset => {
                if self.phase_ticks >= self.reset_ticks() {
                    self.start_next_episode(ctx);
                }
            }
        }
        self.phase_ticks += 1;
        self.teleop.propose(ctx)
    }

    /// Store the tick just sent (recording phase only). `state` is the position before the
    /// action; `sent` the clamped goal; `leader_raw` the leader's command.
    pub fn after_send(
        &mut self,
        ctx: &mut ModeCtx<'_>,
        state: &[f32],
        sent: &[f32],
        leader_raw: &[f32],
    ) {
        if !self.open || self.phase != RecordPhase::Episode || self.begin_next {
            return;
        }
        let Some(sink) = ctx.sink.as_deref_mut() else {
            return;
        };
        let record = FrameRecord {
            state: state.to_vec(),
            action: sent.to_vec(),
            leader_action: leader_raw.to_vec(),
            images: ctx.frames.to_vec(),
            wall_time: crate::control::trials::unix_now(),
            stage: ctx.status.map(|s| s.stage_index),
        };
        match sink.push_frame(record) {
            Ok(()) => self.frames += 1,
            Err(e) => {
                let _ = sink.discard_episode();
                self.fail(
                    ctx,
                    format!(
                        "recording frame {} failed, the episode was dropped: {e}",
                        self.frames
                    ),
                );
            }
        }
    }

    /// Abort (e-stop): the episode in progress is dropped, it was cut short.
    pub fn abort(&mut self, ctx: &mut ModeCtx<'_>) {
        self.discard(ctx, "e-stop");
        self.done = true;
    }

    /// Counters for the snapshot.
    pub fn view(&self, totals: (usize, usize)) -> EpisodeView {
        let (phase_len, _) = match self.phase {
            RecordPhase::Episode => (self.episode_ticks(), ()),
            RecordPhase::Reset => (self.reset_ticks(), ()),
        };
        let fps = self.plan.fps.max(1) as f64;
        EpisodeView {
            index: totals.0,
            total: self.plan.episodes,
            frame: self.frames,
            elapsed_s: self.phase_ticks as f64 / fps,
            record_phase: Some(self.phase),
            remaining_s: phase_len.saturating_sub(self.phase_ticks) as f64 / fps,
            // saved good demonstrations, and the failed ones kept beside them
            successes: self.saved - self.failures,
            failures: self.failures,
            partials: 0,
            dataset_episodes: totals.0,
            dataset_frames: totals.1,
        }
    }
}
