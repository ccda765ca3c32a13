//! Policy trials recorded into the dataset sink (`ControlOptions::record_trials`): one
//! episode per trial, saved when it ends and dropped when it is cut short.

use super::ControlLoop;
use crate::control::trials;
use crate::robot::Joints;

impl ControlLoop {
    /// Whether policy trials are being recorded into the sink.
    fn recording_trials(&self) -> bool {
        self.opts.record_trials && self.opts.sink.is_some()
    }

    /// Open the sink's episode for a policy trial.
    pub(super) fn begin_trial_episode(&mut self) {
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
    pub(super) fn record_trial_frame(&mut self, state: &Joints, sent: &Joints) {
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
    pub(super) fn save_trial_episode(&mut self) {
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
    pub(super) fn drop_trial_episode(&mut self) {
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
}
