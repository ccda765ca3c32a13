//! The trial book: which policy trial comes next, the one waiting for the operator's score,
//! and the session's trials file with the accuracy-table cells derived from it.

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

/// Scored trials in the book: (successes, failures, partials).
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
            TrialOutcome::Fail => (s, f + 1, p),
            TrialOutcome::Partial => (s, f, p + 1),
        })
    }
}

impl ControlLoop {
    /// A policy trial ended: build its record (auto-scored on the sim), save its episode,
    /// and keep it pending for the operator.
    pub(super) fn end_trial(&mut self, mode: Box<PolicyMode>, end: TrialEnd) {
        let t = self.now();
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
        };
        self.events.info(
            t,
            format!("trial {index} ended ({end:?}) after {frames} frames; auto score {auto:?}"),
        );
        let pending = PendingTrial {
            trial: index,
            auto_outcome: auto,
            stages_reached: stages,
        };
        self.runner = Some(mode.into_runner());
        self.save_trial_episode();
        self.trials.index += 1;
        self.trials.pending = Some((pending, record.clone()));
        if auto.is_some() {
            self.write_trial(record);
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
}
