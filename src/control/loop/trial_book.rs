//! The trial book: which policy trial comes next, the one waiting for the operator's score,
//! and the session's trials file with the accuracy-table cells derived from it. A trial cut
//! short is written at once with a fixed outcome: an e-stop makes it an intervention (the
//! e-stop's cause is its reason), the operator's abort a failure; the operator may add a note.

use std::sync::Arc;

use super::ControlLoop;
use crate::control::events::EventLog;
use crate::control::modes::policy::{PolicyMode, TrialEnd};
use crate::control::snapshot::{PendingTrial, ResultCell, TrialOutcome};
use crate::control::trials::{self, TrialLog, TrialRecord};

/// Trial bookkeeping the loop keeps across runs.
pub(super) struct TrialBook {
    /// The last trial, until it is scored (auto-scored trials stay until the next run).
    pub(super) pending: Option<(PendingTrial, TrialRecord)>,
    /// Index of the next trial (also its offset from the sim's base seed).
    pub(super) index: usize,
    log: Option<TrialLog>,
    /// The scored trials as accuracy-table cells.
    pub(super) results: Arc<Vec<ResultCell>>,
}

/// Scored trials in the book: (successes, failures and interventions, partials).
pub(super) type Tally = (usize, usize, usize);

impl TrialBook {
    /// Open the trials file (if any) and load the cells scored so far.
    pub(super) fn open(log: Option<TrialLog>, events: &mut EventLog) -> TrialBook {
        let results = match log.as_ref().map(TrialLog::load) {
            Some(Ok(t)) => trials::result_cells(&t),
            Some(Err(e)) => {
                events.warn(0.0, format!("trial results not loaded: {e}"));
                Vec::new()
            }
            None => Vec::new(),
        };
        TrialBook {
            pending: None,
            index: 0,
            log,
            results: Arc::new(results),
        }
    }

    /// Append a score and rebuild the cells from the whole file (a later line for the same
    /// trial replaces the earlier score); without a file only this record counts.
    fn write(&mut self, rec: TrialRecord, t: f64, events: &mut EventLog) -> Tally {
        let mut all: Vec<TrialRecord> = Vec::new();
        if let Some(log) = &self.log {
            if let Err(e) = log.append(&rec) {
                events.error(t, format!("cannot save the trial score: {e}"));
            }
            match log.load() {
                Ok(v) => all = v,
                Err(e) => events.error(t, format!("cannot reload trial scores: {e}")),
            }
        } else {
            all.push(rec);
        }
        self.results = Arc::new(trials::result_cells(&all));
        all.iter().fold((0, 0, 0), |(s, f, p), r| match r.outcome {
            TrialOutcome::Success => (s + 1, f, p),
            TrialOutcome::Fail | TrialOutcome::Intervention => (s, f + 1, p),
            TrialOutcome::Partial => (s, f, p + 1),
        })
    }
}

/// How a trial that did not end on its own was stopped.
pub(super) enum Stop {
    /// E-stopped (by the operator or a watchdog), with the e-stop's cause.
    EStop(String),
    /// Aborted by the operator, who parks the arm.
    Abort,
}

impl ControlLoop {
    /// The record and pending entry of the trial `mode` is running (auto-scored on the sim).
    fn trial_record(&self, mode: &PolicyMode) -> (PendingTrial, TrialRecord) {
        let index = self.trials.index;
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
        let seed = self.session.sim.as_ref().map(|s| s.seed + index as u64);
        let record = TrialRecord {
            trial_id: format!(
                "{}/{}",
                self.session.session.name,
                trials::unix_now() as u64 * 1000 + index as u64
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
            reason: None,
            aborted: false,
        };
        let pending = PendingTrial {
            trial: index,
            auto_outcome: auto,
            stages_reached: stages,
            stopped: None,
        };
        (pending, record)
    }

    /// A policy trial ended: build its record (auto-scored on the sim), save its episode,
    /// and keep it pending for the operator.
    pub(super) fn end_trial(&mut self, mode: Box<PolicyMode>, end: TrialEnd) {
        let t = self.now();
        let (pending, record) = self.trial_record(&mode);
        let auto = record.auto_outcome;
        self.events.info(
            t,
            format!(
                "trial {} ended ({end:?}) after {} frames; auto score {auto:?}",
                pending.trial, record.frames
            ),
        );
        self.runner = Some(mode.into_runner());
        self.save_trial_episode();
        self.trials.index += 1;
        self.trials.pending = Some((pending, record.clone()));
        if auto.is_some() {
            self.write_trial(record);
        }
    }

    /// A trial was stopped before it ended: it is written now with its fixed outcome
    /// (intervention or aborted failure) and stays pending for the operator's note. Its
    /// episode, cut short, is not kept.
    pub(super) fn stop_trial(&mut self, mode: Box<PolicyMode>, stop: Stop) {
        let t = self.now();
        let (mut pending, mut record) = self.trial_record(&mode);
        let (outcome, reason, by) = match stop {
            Stop::EStop(cause) => (TrialOutcome::Intervention, cause, "e-stop"),
            Stop::Abort => (
                TrialOutcome::Fail,
                "aborted by the operator".into(),
                "operator",
            ),
        };
        record.outcome = outcome;
        record.reason = Some(reason.clone());
        record.aborted = by == "operator";
        record.scored_by = by.into();
        self.events.info(
            t,
            format!(
                "trial {} stopped after {} frames ({reason}): logged as {outcome:?}",
                pending.trial, record.frames
            ),
        );
        pending.stopped = Some((outcome, reason));
        self.runner = Some(mode.into_runner());
        self.drop_trial_episode();
        self.trials.index += 1;
        self.trials.pending = Some((pending, record.clone()));
        self.write_trial(record);
    }

    /// The operator's abort key: end the running trial as an aborted failure, then park.
    pub(super) fn abort_trial(&mut self) {
        let t = self.now();
        let active = std::mem::replace(&mut self.active, super::Active::None);
        match active {
            super::Active::Policy(p) if self.safety.state().is_armed() => {
                self.stop_trial(p, Stop::Abort);
                self.park("trial aborted");
            }
            other => {
                self.active = other;
                self.events.warn(t, "no policy trial is running to abort");
            }
        }
    }

    fn write_trial(&mut self, rec: TrialRecord) {
        let t = self.now();
        let (s, f, p) = self.trials.write(rec, t, &mut self.events);
        self.episode.successes = s;
        self.episode.failures = f;
        self.episode.partials = p;
    }

    /// Score the pending trial (the operator, or anyone overriding the auto score).
    pub(super) fn score_trial(&mut self, outcome: TrialOutcome, note: String, by: &str) {
        let t = self.now();
        let Some((pending, mut rec)) = self.trials.pending.take() else {
            self.events.warn(t, "no trial is waiting for a score");
            return;
        };
        if let Some((fixed, reason)) = &pending.stopped {
            if outcome != *fixed {
                self.events.warn(
                    t,
                    format!(
                        "trial {} stays {fixed:?} ({reason}); the note is saved",
                        pending.trial
                    ),
                );
            }
        } else {
            rec.outcome = outcome;
        }
        rec.note = note;
        rec.scored_by = by.to_string();
        rec.wall_time = trials::unix_now();
        self.events.info(
            t,
            format!("trial {} scored {outcome:?} by the {by}", pending.trial),
        );
        self.write_trial(rec);
    }
}
