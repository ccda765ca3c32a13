//! The learning curve of a table run: success vs training steps. The table's trainer keeps a
//! checkpoint every 250 steps (`models/<task>-<arch>-<dim>/checkpoints/<step>/`), so
//! the curve evaluates those of one dim, with the table's trial seeds, and shows whether a
//! cell is limited by its training budget or by the method. Rows are written to
//! `learning_curve.json` after each point, so an interrupted run resumes.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use super::plan::{EvalJob, TeMode, TrainJob, EVAL_SEED_BASE, SEEDS_PER_SLOT};
use super::stages::Evaluator;
use super::ExperimentError;
use crate::report::table::{Arch, TableCell};

/// One point: `successes` of `trials` for a model after `steps` training steps.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurveRow {
    pub task: String,
    pub arch: Arch,
    pub dim: usize,
    pub te: bool,
    pub steps: usize,
    pub trials: usize,
    pub successes: usize,
}

impl CurveRow {
    fn same_point(&self, p: &CurvePoint) -> bool {
        self.task == p.task
            && self.arch == p.arch
            && self.dim == p.dim
            && self.te == p.te
            && self.steps == p.steps
    }
}

/// What to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct CurvePlan {
    /// The table run's results directory (its `models/`), and where the curve is written.
    pub table: PathBuf,
    /// In the table run's order: a task's trial seeds depend on its position.
    pub tasks: Vec<String>,
    pub archs: Vec<Arch>,
    pub dim: usize,
    pub steps: Vec<usize>,
    pub trials: usize,
    pub te: TeMode,
}

/// One point to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct CurvePoint {
    pub task: String,
    pub arch: Arch,
    pub dim: usize,
    pub te: bool,
    pub steps: usize,
    pub checkpoint: PathBuf,
    pub seeds: Vec<u64>,
}

impl std::fmt::Display for CurvePoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} {} d={} at {} steps",
            self.task,
            self.arch.label(self.te),
            self.dim,
            self.steps
        )
    }
}

/// The file the rows go to.
pub fn curve_path(table: &Path) -> PathBuf {
    table.join("learning_curve.json")
}

/// The checkpoint of the model in `model_dir` after `step` steps: the periodic one, or the
/// final model when it stopped at `step`.
pub fn checkpoint_at(model_dir: &Path, step: usize) -> Option<PathBuf> {
    let periodic = model_dir.join("checkpoints").join(format!("{step:06}"));
    if periodic.join("model.safetensors").is_file() {
        return Some(periodic);
    }
    let meta = std::fs::read_to_string(model_dir.join("pact_meta.json")).ok()?;
    let meta: serde_json::Value = serde_json::from_str(&meta).ok()?;
    (meta["steps"].as_u64() == Some(step as u64)).then(|| model_dir.to_path_buf())
}

impl CurvePlan {
    /// Every point, task by task; fails naming the checkpoints that do not exist.
    pub fn points(&self) -> Result<Vec<CurvePoint>, ExperimentError> {
        let bad = |m: String| Err(ExperimentError::Plan(m));
        if self.tasks.is_empty() || self.archs.is_empty() || self.steps.is_empty() {
            return bad("--tasks, --archs and --steps each need at least one value".into());
        }
        if self.trials == 0 {
            return bad("--trials must be at least 1".into());
        }
        let mut points = Vec::new();
        let mut missing = Vec::new();
        for (ti, task) in self.tasks.iter().enumerate() {
            // The table's seeds for this task (plan::TablePlan::eval_jobs).
            let base = EVAL_SEED_BASE + ti as u64 * SEEDS_PER_SLOT;
            let seeds: Vec<u64> = (0..self.trials as u64).map(|k| base + k).collect();
            for arch in &self.archs {
                let model = self
                    .table
                    .join("models")
                    .join(format!("{task}-{arch}-{}", self.dim));
                for &steps in &self.steps {
                    let Some(checkpoint) = checkpoint_at(&model, steps) else {
                        missing.push(format!("{} at step {steps}", model.display()));
                        continue;
                    };
                    for &te in self.te.settings() {
                        points.push(CurvePoint {
                            task: task.clone(),
                            arch: *arch,
                            dim: self.dim,
                            te,
                            steps,
                            checkpoint: checkpoint.clone(),
                            seeds: seeds.clone(),
                        });
                    }
                }
            }
        }
        if !missing.is_empty() {
            return bad(format!(
                "no checkpoint for {} (train the table run further, or pick --steps at its checkpoints)",
                missing.join(", ")
            ));
        }
        Ok(points)
    }
}

/// The table's own cells as curve points: a final model evaluated with the curve's trial
/// count is the curve's point at its step count (same checkpoint, same trial seeds), so it is
/// not evaluated twice. Cells of other dims or trial counts are left out.
pub fn rows_from_table(cells: &[TableCell], dim: usize, trials: usize) -> Vec<CurveRow> {
    cells
        .iter()
        .filter(|c| c.dim == dim && c.trials == trials)
        .map(|c| CurveRow {
            task: c.task.clone(),
            arch: c.arch,
            dim: c.dim,
            te: c.te,
            steps: c.train_steps,
            trials: c.trials,
            successes: c.successes,
        })
        .collect()
}

/// Add `extra` rows for points the curve file does not have yet.
pub fn merge_rows(path: &Path, extra: &[CurveRow]) -> Result<usize, ExperimentError> {
    let mut rows = read_rows(path)?;
    let mut added = 0;
    for r in extra {
        let present = rows.iter().any(|x| {
            (&x.task, x.arch, x.dim, x.te, x.steps) == (&r.task, r.arch, r.dim, r.te, r.steps)
        });
        if !present {
            rows.push(r.clone());
            added += 1;
        }
    }
    if added > 0 {
        write_rows(path, &rows)?;
    }
    Ok(added)
}

/// Rows of an earlier run of the curve (none when the file does not exist).
pub fn read_rows(path: &Path) -> Result<Vec<CurveRow>, ExperimentError> {
    match std::fs::read_to_string(path) {
        Ok(s) => serde_json::from_str(&s).map_err(|e| ExperimentError::State {
            path: path.to_path_buf(),
            message: format!("not a learning-curve file ({e}); move it away to start over"),
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(ExperimentError::State {
            path: path.to_path_buf(),
            message: e.to_string(),
        }),
    }
}

fn write_rows(path: &Path, rows: &[CurveRow]) -> Result<(), ExperimentError> {
    let err = |e: std::io::Error| ExperimentError::State {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let mut sorted = rows.to_vec();
    sorted.sort_by(|a, b| (&a.task, a.arch, a.te, a.steps).cmp(&(&b.task, b.arch, b.te, b.steps)));
    let text = serde_json::to_string_pretty(&sorted).map_err(|e| ExperimentError::State {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, text + "\n").map_err(err)?;
    std::fs::rename(&tmp, path).map_err(err)
}

/// What the curve reports as it goes.
#[derive(Debug, Clone, PartialEq)]
pub enum CurveEvent {
    Skipped(String),
    Started(String),
    Finished(CurveRow),
}

/// Evaluate every point not already in the curve file on `jobs` threads, each point with an
/// evaluator of its own from `evaluator_for` (so each keeps its own rollouts), writing the
/// file after each point. Returns all rows.
pub fn run_curve<E: Evaluator>(
    plan: &CurvePlan,
    jobs: usize,
    evaluator_for: &(dyn Fn(&CurvePoint) -> E + Sync),
    on_event: &(dyn Fn(CurveEvent) + Sync),
) -> Result<Vec<CurveRow>, ExperimentError> {
    let path = curve_path(&plan.table);
    let rows = read_rows(&path)?;
    let mut todo = Vec::new();
    for p in plan.points()? {
        if rows
            .iter()
            .any(|r| r.same_point(&p) && r.trials == plan.trials)
        {
            on_event(CurveEvent::Skipped(p.to_string()));
        } else {
            todo.push(p);
        }
    }
    // A point evaluated with another trial count is redone.
    let rows: Vec<CurveRow> = rows
        .into_iter()
        .filter(|r| !todo.iter().any(|p| r.same_point(p)))
        .collect();
    let rows = Mutex::new(rows);
    let queue = Mutex::new(todo.into_iter());
    let failure: Mutex<Option<ExperimentError>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1) {
            let (rows, queue, failure, path) = (&rows, &queue, &failure, &path);
            scope.spawn(move || loop {
                if lock(failure).is_some() {
                    return;
                }
                let Some(p) = lock(queue).next() else {
                    return;
                };
                on_event(CurveEvent::Started(p.to_string()));
                let job = EvalJob {
                    train: TrainJob {
                        task: p.task.clone(),
                        arch: p.arch,
                        dim: p.dim,
                        steps: p.steps,
                        batch: 0,
                        lr: 0.0,
                        seed: 0,
                    },
                    te: p.te,
                    trials: p.seeds.len(),
                    seeds: p.seeds.clone(),
                };
                match evaluator_for(&p).evaluate(&job, &p.checkpoint) {
                    Ok(s) => {
                        let row = CurveRow {
                            task: p.task.clone(),
                            arch: p.arch,
                            dim: p.dim,
                            te: p.te,
                            steps: p.steps,
                            trials: s.trials,
                            successes: s.successes,
                        };
                        let mut all = lock(rows);
                        all.push(row.clone());
                        if let Err(e) = write_rows(path, &all) {
                            *lock(failure) = Some(e);
                            return;
                        }
                        drop(all);
                        on_event(CurveEvent::Finished(row));
                    }
                    Err(source) => {
                        *lock(failure) = Some(ExperimentError::Eval {
                            job: p.to_string(),
                            checkpoint: p.checkpoint.clone(),
                            source,
                        });
                        return;
                    }
                }
            });
        }
    });
    if let Some(e) = failure.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    Ok(rows.into_inner().unwrap_or_else(|p| p.into_inner()))
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::stages::{ActionTrace, EvalSummary, StageError};

    /// Succeeds in `steps / 1000` of the trials (capped), so the curve rises with steps.
    struct Fake;
    impl Evaluator for Fake {
        fn evaluate(
            &mut self,
            job: &EvalJob,
            checkpoint: &Path,
        ) -> Result<EvalSummary, StageError> {
            assert!(checkpoint.exists());
            Ok(EvalSummary {
                trials: job.trials,
                successes: (job.train.steps / 1000).min(job.trials),
            })
        }
        fn action_trace(
            &mut self,
            _: &TrainJob,
            _: &Path,
            _: u64,
        ) -> Result<ActionTrace, StageError> {
            Err("unused".into())
        }
    }

    fn fake_model(table: &Path, key: &str, periodic: &[usize], last: usize) {
        let m = table.join("models").join(key);
        for s in periodic {
            let d = m.join("checkpoints").join(format!("{s:06}"));
            std::fs::create_dir_all(&d).unwrap();
            std::fs::write(d.join("model.safetensors"), b"x").unwrap();
        }
        std::fs::create_dir_all(&m).unwrap();
        std::fs::write(m.join("pact_meta.json"), format!("{{\"steps\": {last}}}")).unwrap();
    }

    /// The dim-64 models of [`plan`]'s tasks and archs.
    fn fake_models(table: &Path, periodic: &[usize], last: usize) {
        for key in [
            "feeding-act-64",
            "feeding-pact-64",
            "wiping-act-64",
            "wiping-pact-64",
        ] {
            fake_model(table, key, periodic, last);
        }
    }

    fn plan(table: &Path, steps: Vec<usize>) -> CurvePlan {
        CurvePlan {
            table: table.to_path_buf(),
            tasks: vec!["feeding".into(), "wiping".into()],
            archs: vec![Arch::Act, Arch::Pact],
            dim: 64,
            steps,
            trials: 5,
            te: TeMode::Both,
        }
    }

    #[test]
    fn evaluates_each_checkpoint_with_the_tables_seeds_and_resumes() {
        let dir = tempfile::tempdir().unwrap();
        fake_models(dir.path(), &[1000, 2000], 3000);
        let p = plan(dir.path(), vec![1000, 3000]);
        let points = p.points().unwrap();
        assert_eq!(points.len(), 2 * 2 * 2 * 2);
        // Wiping is the second task: its seeds are the table's second slot.
        let w = points.iter().find(|x| x.task == "wiping").unwrap();
        assert_eq!(w.seeds[0], EVAL_SEED_BASE + SEEDS_PER_SLOT);
        assert!(points
            .iter()
            .any(|x| x.steps == 3000 && x.checkpoint == dir.path().join("models/feeding-act-64")));
        let events = Mutex::new(Vec::new());
        let log = |e: CurveEvent| events.lock().unwrap().push(e);
        let rows = run_curve(&p, 2, &|_| Fake, &log).unwrap();
        assert_eq!(rows.len(), 16);
        let on_disk = read_rows(&curve_path(dir.path())).unwrap();
        assert_eq!(on_disk.len(), 16);
        assert!(on_disk
            .iter()
            .all(|r| r.successes == (r.steps / 1000).min(5)));
        // A second run with one more step count evaluates only the new points.
        events.lock().unwrap().clear();
        let p2 = plan(dir.path(), vec![1000, 2000, 3000]);
        let rows = run_curve(&p2, 1, &|_| Fake, &log).unwrap();
        assert_eq!(rows.len(), 24);
        let ev = events.lock().unwrap();
        let started = ev
            .iter()
            .filter(|e| matches!(e, CurveEvent::Started(_)))
            .count();
        let skipped = ev
            .iter()
            .filter(|e| matches!(e, CurveEvent::Skipped(_)))
            .count();
        assert_eq!((started, skipped), (8, 16));
    }

    #[test]
    fn the_tables_final_cells_are_taken_as_points_not_evaluated_again() {
        let dir = tempfile::tempdir().unwrap();
        fake_models(dir.path(), &[1000], 2000);
        let cells = vec![
            TableCell::new("feeding", Arch::Pact, 64, true, 5, 4, 2000, 7),
            TableCell::new("feeding", Arch::Pact, 32, true, 5, 1, 2000, 7),
            TableCell::new("wiping", Arch::Act, 64, false, 10, 1, 2000, 7),
        ];
        let rows = rows_from_table(&cells, 64, 5);
        assert_eq!(rows.len(), 1);
        let path = curve_path(dir.path());
        assert_eq!(merge_rows(&path, &rows).unwrap(), 1);
        assert_eq!(merge_rows(&path, &rows).unwrap(), 0);
        let events = Mutex::new(Vec::new());
        let log = |e: CurveEvent| events.lock().unwrap().push(e);
        let all = run_curve(&plan(dir.path(), vec![1000, 2000]), 1, &|_| Fake, &log).unwrap();
        assert_eq!(all.len(), 16);
        let kept = all
            .iter()
            .find(|r| r.task == "feeding" && r.arch == Arch::Pact && r.te && r.steps == 2000)
            .unwrap();
        assert_eq!(kept.successes, 4, "the table's cell, not a re-evaluation");
        let started = events
            .lock()
            .unwrap()
            .iter()
            .filter(|e| matches!(e, CurveEvent::Started(_)))
            .count();
        assert_eq!(started, 15);
    }

    #[test]
    fn a_missing_checkpoint_is_named() {
        let dir = tempfile::tempdir().unwrap();
        fake_model(dir.path(), "feeding-act-64", &[1000], 2000);
        let mut p = plan(dir.path(), vec![1500]);
        p.tasks = vec!["feeding".into()];
        p.archs = vec![Arch::Act];
        let e = p.points().unwrap_err().to_string();
        assert!(
            e.contains("feeding-act-64") && e.contains("step 1500"),
            "{e}"
        );
    }
}
