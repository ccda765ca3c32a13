//! Trial records: one autonomous episode, scored success / partial / fail with a note, by the
//! sim's success detector (`scored_by = "auto"`) or the operator (who may override the auto
//! score). A trial cut short keeps a fixed outcome and says why in `reason`: an e-stop is an
//! `intervention` (`scored_by = "e-stop"`), an operator's abort a `fail` with `aborted`.
//! Persisted as JSON lines next to the session file (`<session>.trials.jsonl`); a later
//! line for the same trial id replaces the earlier score, so the file is append-only.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::scoring::{tally, ScoredTrial};
use super::snapshot::{ResultCell, TrialOutcome};

/// One line of the trials file.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrialRecord {
    /// Unique within the file: `<run id>/<trial index>`.
    pub trial_id: String,
    pub model: String,
    pub task: String,
    pub arch: String,
    pub dim: usize,
    pub te: bool,
    pub outcome: TrialOutcome,
    #[serde(default)]
    pub note: String,
    /// "auto" (success detector) or "operator".
    pub scored_by: String,
    /// What the success detector said, when there is one.
    #[serde(default)]
    pub auto_outcome: Option<TrialOutcome>,
    #[serde(default)]
    pub seed: Option<u64>,
    pub frames: usize,
    #[serde(default)]
    pub stages_reached: Vec<String>,
    /// UNIX seconds when scored.
    pub wall_time: f64,
    /// Why the trial was stopped before it ended: the e-stop's cause, or the abort.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// The operator aborted the trial (its outcome is `fail`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub aborted: bool,
}

/// Trials file failures; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum TrialError {
    #[error("{path}: I/O error: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}:{line}: not a trial record: {message}")]
    Parse {
        path: String,
        line: usize,
        message: String,
    },
}

/// The trials file of a session: `sessions/sim-feeding.toml` → `sessions/sim-feeding.trials.jsonl`.
pub fn trials_path_for(session_file: &Path) -> PathBuf {
    session_file.with_extension("trials.jsonl")
}

/// Where a session's scored trials go: beside its recordings, `<[dataset] root>.trials.jsonl`
/// (`data/sim-feeding.trials.jsonl`), as `pact eval` keeps its trials beside its rollouts;
/// beside the session file when it records nothing; `None` for a built-in session with
/// neither.
pub fn session_trials_path(session: &crate::session::Session) -> Option<PathBuf> {
    match &session.dataset {
        Some(d) => {
            let mut name = d.root.file_name().unwrap_or_default().to_os_string();
            name.push(".trials.jsonl");
            Some(d.root.with_file_name(name))
        }
        None if !session.source.as_os_str().is_empty() => Some(trials_path_for(&session.source)),
        None => None,
    }
}

/// An append-only JSON-lines log of trial scores.
#[derive(Debug, Clone)]
pub struct TrialLog {
    path: PathBuf,
}

impl TrialLog {
    pub fn new(path: PathBuf) -> Self {
        TrialLog { path }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    fn io(&self, source: std::io::Error) -> TrialError {
        TrialError::Io {
            path: self.path.display().to_string(),
            source,
        }
    }

    /// Append one record (one line, flushed and synced so a crash keeps it).
    pub fn append(&self, rec: &TrialRecord) -> Result<(), TrialError> {
        if let Some(dir) = self.path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| self.io(e))?;
        }
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.path)
            .map_err(|e| self.io(e))?;
        let mut line = serde_json::to_string(rec).map_err(|e| self.io(std::io::Error::other(e)))?;
        line.push('\n');
        f.write_all(line.as_bytes()).map_err(|e| self.io(e))?;
        f.sync_data().map_err(|e| self.io(e))
    }

    /// All trials, the latest score per trial id, in first-seen order. A missing file is empty.
    pub fn load(&self) -> Result<Vec<TrialRecord>, TrialError> {
        let text = match std::fs::read_to_string(&self.path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(self.io(e)),
        };
        let mut out: Vec<TrialRecord> = Vec::new();
        let lines: Vec<&str> = text.lines().collect();
        for (i, line) in lines.iter().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let rec: TrialRecord = match serde_json::from_str(line) {
                Ok(r) => r,
                // A torn last line from a crash mid-write is skipped; anything else is an error.
                Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => continue,
                Err(e) => {
                    return Err(TrialError::Parse {
                        path: self.path.display().to_string(),
                        line: i + 1,
                        message: e.to_string(),
                    })
                }
            };
            match out.iter_mut().find(|r| r.trial_id == rec.trial_id) {
                Some(slot) => *slot = rec,
                None => out.push(rec),
            }
        }
        Ok(out)
    }
}

/// Accuracy-table cells of a set of trials.
pub fn result_cells(trials: &[TrialRecord]) -> Vec<ResultCell> {
    let scored: Vec<ScoredTrial> = trials
        .iter()
        .map(|t| ScoredTrial {
            task: t.task.clone(),
            arch: t.arch.clone(),
            dim: t.dim,
            te: t.te,
            outcome: t.outcome,
            aborted: t.aborted,
        })
        .collect();
    tally(&scored)
}

/// The sim success detector's verdict: success, partial when some stage was reached or
/// progress was made, fail otherwise.
pub fn auto_outcome(success: bool, stages_reached: usize, progress: f32) -> TrialOutcome {
    if success {
        TrialOutcome::Success
    } else if stages_reached > 0 || progress > 0.0 {
        TrialOutcome::Partial
    } else {
        TrialOutcome::Fail
    }
}

/// UNIX time now, seconds.
pub fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sessions_trials_go_beside_its_recordings_else_beside_its_file() {
        let base = "[session]\nname = \"t\"\nbackend = \"sim\"\n[sim]\ntask = \"feeding\"\n";
        let with_dataset = format!("{base}[dataset]\nroot = \"data/sim-feeding\"\n");
        let s =
            crate::session::Session::parse(&with_dataset, Path::new("sessions/x.toml")).unwrap();
        assert_eq!(
            session_trials_path(&s),
            Some(PathBuf::from("data/sim-feeding.trials.jsonl"))
        );
        let s = crate::session::Session::parse(base, Path::new("sessions/x.toml")).unwrap();
        assert_eq!(
            session_trials_path(&s),
            Some(PathBuf::from("sessions/x.trials.jsonl"))
        );
        let s = crate::session::Session::parse(base, Path::new("")).unwrap();
        assert_eq!(session_trials_path(&s), None);
    }

    fn rec(id: &str, outcome: TrialOutcome, by: &str) -> TrialRecord {
        TrialRecord {
            trial_id: id.into(),
            model: "m".into(),
            task: "feeding".into(),
            arch: "pact".into(),
            dim: 64,
            te: true,
            outcome,
            note: String::new(),
            scored_by: by.into(),
            auto_outcome: Some(TrialOutcome::Fail),
            seed: Some(1),
            frames: 10,
            stages_reached: vec![],
            wall_time: 0.0,
            reason: None,
            aborted: false,
        }
    }

    #[test]
    fn operator_override_replaces_the_auto_score() {
        let dir = tempfile::tempdir().unwrap();
        let log = TrialLog::new(trials_path_for(&dir.path().join("s.toml")));
        assert_eq!(log.path().file_name().unwrap(), "s.trials.jsonl");
        log.append(&rec("r/0", TrialOutcome::Fail, "auto")).unwrap();
        log.append(&rec("r/1", TrialOutcome::Success, "auto"))
            .unwrap();
        let mut o = rec("r/0", TrialOutcome::Partial, "operator");
        o.note = "spilled at the mouth".into();
        log.append(&o).unwrap();
        let all = log.load().unwrap();
        assert_eq!(all.len(), 2);
        assert_eq!(all[0].outcome, TrialOutcome::Partial);
        assert_eq!(all[0].note, "spilled at the mouth");
        let cells = result_cells(&all);
        assert_eq!(
            (cells[0].trials, cells[0].successes, cells[0].partials),
            (2, 1, 1)
        );
    }

    #[test]
    fn interventions_and_aborts_are_logged_and_counted_apart() {
        let dir = tempfile::tempdir().unwrap();
        let log = TrialLog::new(dir.path().join("t.trials.jsonl"));
        let mut stop = rec("r/0", TrialOutcome::Intervention, "e-stop");
        stop.reason = Some("operator e-stop".into());
        log.append(&stop).unwrap();
        let mut abort = rec("r/1", TrialOutcome::Fail, "operator");
        abort.reason = Some("aborted by the operator".into());
        abort.aborted = true;
        log.append(&abort).unwrap();
        log.append(&rec("r/2", TrialOutcome::Success, "auto"))
            .unwrap();
        let text = std::fs::read_to_string(log.path()).unwrap();
        let first = text.lines().next().unwrap();
        assert!(
            first.contains(r#""outcome":"intervention""#)
                && first.contains(r#""reason":"operator e-stop""#)
                && !first.contains("aborted"),
            "{first}"
        );
        let all = log.load().unwrap();
        assert_eq!(all[1].reason.as_deref(), Some("aborted by the operator"));
        assert!(all[1].aborted);
        let c = &result_cells(&all)[0];
        assert_eq!(
            (c.trials, c.successes, c.interventions, c.aborted),
            (3, 1, 1, 1)
        );
    }

    #[test]
    fn torn_last_line_is_skipped_but_corruption_elsewhere_is_reported() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.trials.jsonl");
        let good = serde_json::to_string(&rec("a", TrialOutcome::Success, "auto")).unwrap();
        std::fs::write(&path, format!("{good}\n{{\"trial_id\": \"b\", \"mo")).unwrap();
        assert_eq!(TrialLog::new(path.clone()).load().unwrap().len(), 1);
        std::fs::write(&path, format!("garbage\n{good}\n")).unwrap();
        let e = TrialLog::new(path).load().unwrap_err().to_string();
        assert!(e.contains("t.trials.jsonl:1:"), "{e}");
    }

    #[test]
    fn auto_outcome_rules() {
        assert_eq!(auto_outcome(true, 0, 0.0), TrialOutcome::Success);
        assert_eq!(auto_outcome(false, 1, 0.0), TrialOutcome::Partial);
        assert_eq!(auto_outcome(false, 0, 0.0), TrialOutcome::Fail);
    }
}
