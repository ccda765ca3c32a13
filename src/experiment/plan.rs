//! The table grid: which (task, arch, dim) models to train, which (…, TE) cells to evaluate,
//! with how many demos / steps / trials, and the seeds. Recording, training and evaluation
//! seeds live in disjoint ranges, so no evaluation episode repeats a demonstration or a
//! training draw.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::ExperimentError;
use crate::report::table::Arch;

/// Which temporal-ensembling settings to evaluate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TeMode {
    On,
    Off,
    Both,
}

impl TeMode {
    pub fn parse(s: &str) -> Option<TeMode> {
        match s {
            "on" | "true" => Some(TeMode::On),
            "off" | "false" => Some(TeMode::Off),
            "both" => Some(TeMode::Both),
            _ => None,
        }
    }
    /// The settings, raw first (the paper's column order).
    pub fn settings(self) -> &'static [bool] {
        match self {
            TeMode::On => &[true],
            TeMode::Off => &[false],
            TeMode::Both => &[false, true],
        }
    }
}

/// Default settings of a run.
///
/// Sized by measurement on the 2-core CPU this project runs on (`pact experiment table --jobs 2`:
/// two models at once, one thread each; two 48×64 cameras, small backbone, chunk 50,
/// batch 8). Seconds per training step with two models training side by side (a release
/// build of an earlier trainer, `pact train … --steps N` pairs, validation and loading
/// included): 0.065–0.10 / 0.125 / 0.15 / 0.38 / 1.2–1.45 at dims 32 / 64 / 128 / 256 / 512.
/// One TE control step (the model runs every tick, `pact policy latency`): 2 ms at dim 32,
/// 28 ms at 512.
/// Evaluation with TE at dim 512 is the largest single cost (10 trials × up to 900 ticks ×
/// 28 ms ≈ 4–5 min per cell, about 100 CPU-minutes of evaluation in all), so training gets
/// about 200 CPU-minutes: 5–10 minutes per model. The per-step cost grows about 15× from dim
/// 32 to 512, so the wide models get fewer steps: every model gets a comparable share of the
/// CPU, not the same number of steps, and the small models (the paper's case) the most.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Profile {
    /// The whole table: 5 dims × 2 archs × 3 tasks, 50 demos per task, 10 trials per cell,
    /// 6000 → 200 training steps from dim 32 to 512: about 2 h with `--jobs 2` (measured:
    /// 1 h 58 min on a machine shared with builds, docs/results.md).
    Full,
    /// Dims 32 and 128, 10 demos, 10 trials, 300 steps: about 12 minutes with `--jobs 2`.
    Quick,
}

impl Profile {
    pub fn dims(self) -> Vec<usize> {
        match self {
            Profile::Full => vec![32, 64, 128, 256, 512],
            Profile::Quick => vec![32, 128],
        }
    }
    pub fn demos(self) -> usize {
        match self {
            Profile::Full => 50,
            Profile::Quick => 10,
        }
    }
    pub fn trials(self) -> usize {
        match self {
            Profile::Full => 10,
            Profile::Quick => 10,
        }
    }
    /// AdamW learning rate for a model of width `dim` (backbone included): 1e-3 at dim 32,
    /// LeRobot's 1e-4 above. Measured on the feeding demos (PACT, batch 8, seed 2 000 000,
    /// validation loss, docs/results.md): dim 32, 1000 steps: 0.382 /
    /// 0.354 / 0.331 / 0.667 (diverged) with lr 1e-4 / 3e-4 / 1e-3 / 3e-3; dim 64, 800 steps:
    /// 0.393 / 0.396 with 1e-4 / 1e-3; dim 128, 500 steps: 0.399 / 0.403 / 0.668 (diverged)
    /// with 1e-4 / 3e-4 / 1e-3. Only the smallest model gains from the larger rate.
    pub fn train_lr(self, dim: usize) -> f64 {
        match dim {
            0..=32 => 1e-3,
            _ => 1e-4,
        }
    }

    /// Training steps for a model of width `dim` (batch 8).
    pub fn train_steps(self, dim: usize) -> usize {
        match self {
            Profile::Full => match dim {
                0..=32 => 6000,
                33..=64 => 5000,
                65..=128 => 2000,
                129..=256 => 700,
                _ => 200,
            },
            Profile::Quick => 300,
        }
    }
}

/// The learning rate of every model before the plan had one (LeRobot's default).
pub const LEGACY_LR: f64 = 1e-4;

/// Seed ranges (disjoint by construction: every seed is `base + index` below the next base).
pub const RECORD_SEED_BASE: u64 = 1_000_000;
pub const TRAIN_SEED_BASE: u64 = 2_000_000;
pub const EVAL_SEED_BASE: u64 = 3_000_000;
/// Room for this many seeds per (task, cell) in each range.
pub const SEEDS_PER_SLOT: u64 = 10_000;

/// The full description of a table run (what the state file fingerprints).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TablePlan {
    pub tasks: Vec<String>,
    pub dims: Vec<usize>,
    pub archs: Vec<Arch>,
    pub te: TeMode,
    pub demos: usize,
    pub trials: usize,
    /// Training steps per dim (same order as `dims`).
    pub train_steps: Vec<usize>,
    /// Learning rate per dim (same order as `dims`). State files written before it existed
    /// ran LeRobot's 1e-4 everywhere.
    #[serde(default)]
    pub train_lr: Vec<f64>,
    pub batch: usize,
    #[serde(skip)]
    pub out: PathBuf,
}

/// One model to train.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainJob {
    pub task: String,
    pub arch: Arch,
    pub dim: usize,
    pub steps: usize,
    pub batch: usize,
    /// AdamW learning rate.
    pub lr: f64,
    pub seed: u64,
}

impl TrainJob {
    /// `feeding-pact-32`: the model's directory name and state key.
    pub fn key(&self) -> String {
        format!("{}-{}-{}", self.task, self.arch, self.dim)
    }
}

impl std::fmt::Display for TrainJob {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} {} dim {}",
            self.task,
            self.arch.label(false),
            self.dim
        )
    }
}

/// One evaluation cell.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalJob {
    pub train: TrainJob,
    pub te: bool,
    pub trials: usize,
    /// One environment seed per trial.
    pub seeds: Vec<u64>,
}

impl EvalJob {
    pub fn key(&self) -> String {
        format!(
            "{}-{}",
            self.train.key(),
            if self.te { "te" } else { "raw" }
        )
    }
}

impl std::fmt::Display for EvalJob {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} {} dim {}",
            self.train.task,
            self.train.arch.label(self.te),
            self.train.dim
        )
    }
}

impl TablePlan {
    /// A plan from the CLI's lists, filled in from `profile` where `steps` is not given.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        tasks: Vec<String>,
        dims: Vec<usize>,
        archs: Vec<Arch>,
        te: TeMode,
        demos: usize,
        trials: usize,
        steps: Option<usize>,
        lr: Option<f64>,
        profile: Profile,
        out: &Path,
    ) -> Result<TablePlan, ExperimentError> {
        let bad = |m: String| Err(ExperimentError::Plan(m));
        if tasks.is_empty() || dims.is_empty() || archs.is_empty() {
            return bad("--tasks, --dims and --archs each need at least one value".into());
        }
        if let Some(d) = dims.iter().find(|d| **d < 8 || **d % 8 != 0) {
            return bad(format!(
                "dim {d}: dims must be multiples of 8 (the paper uses 32, 64, 128, 256, 512)"
            ));
        }
        if let Some(t) = tasks
            .iter()
            .find(|t| t.is_empty() || t.contains(['/', '\\', '.']))
        {
            return bad(format!(
                "task name {t:?} is not a plain name (feeding, wiping, fetching)"
            ));
        }
        if demos < 2 {
            return bad(format!(
                "--demos {demos}: training needs at least 2 demonstrations (one is held out)"
            ));
        }
        if trials == 0 {
            return bad("--trials must be at least 1".into());
        }
        if steps == Some(0) {
            return bad("--steps must be at least 1".into());
        }
        if let Some(lr) = lr.filter(|lr| !(lr.is_finite() && *lr > 0.0 && *lr < 1.0)) {
            return bad(format!(
                "--lr {lr}: use a learning rate in (0, 1), e.g. 1e-3"
            ));
        }
        let dedup = |v: &mut Vec<String>| {
            let mut seen = Vec::new();
            v.retain(|x| {
                let new = !seen.contains(x);
                seen.push(x.clone());
                new
            })
        };
        let mut tasks = tasks;
        dedup(&mut tasks);
        let mut dims = dims;
        dims.sort_unstable();
        dims.dedup();
        let mut archs = archs;
        archs.sort();
        archs.dedup();
        let train_steps = dims
            .iter()
            .map(|d| steps.unwrap_or_else(|| profile.train_steps(*d)))
            .collect();
        let train_lr = dims
            .iter()
            .map(|d| lr.unwrap_or_else(|| profile.train_lr(*d)))
            .collect();
        Ok(TablePlan {
            tasks,
            dims,
            archs,
            te,
            demos,
            trials,
            train_steps,
            train_lr,
            batch: 8,
            out: out.to_path_buf(),
        })
    }

    /// The learning rate of the `i`-th dim (1e-4 for plans from before rates were planned).
    pub fn lr_at(&self, i: usize) -> f64 {
        self.train_lr.get(i).copied().unwrap_or(LEGACY_LR)
    }

    fn task_index(&self, task: &str) -> u64 {
        self.tasks.iter().position(|t| t == task).unwrap_or(0) as u64
    }

    /// Seed of the recording of `task`'s demos (demo k uses `seed + k`).
    pub fn record_seed(&self, task: &str) -> u64 {
        RECORD_SEED_BASE + self.task_index(task) * SEEDS_PER_SLOT
    }

    /// The models, in run order: task by task, small dims first, ACT before PACT.
    pub fn train_jobs(&self) -> Vec<TrainJob> {
        let mut jobs = Vec::new();
        for task in &self.tasks {
            let ti = self.task_index(task);
            for (di, (dim, steps)) in self.dims.iter().zip(&self.train_steps).enumerate() {
                for arch in &self.archs {
                    let ai = *arch as u64;
                    jobs.push(TrainJob {
                        task: task.clone(),
                        arch: *arch,
                        dim: *dim,
                        steps: *steps,
                        batch: self.batch,
                        lr: self.lr_at(di),
                        seed: TRAIN_SEED_BASE + ti * SEEDS_PER_SLOT + di as u64 * 10 + ai,
                    });
                }
            }
        }
        jobs
    }

    /// The evaluation cells of one model. Both TE settings of a model use the same trial
    /// seeds (a paired comparison); different models of a task share them too.
    pub fn eval_jobs(&self, job: &TrainJob) -> Vec<EvalJob> {
        let base = EVAL_SEED_BASE + self.task_index(&job.task) * SEEDS_PER_SLOT;
        let seeds: Vec<u64> = (0..self.trials as u64).map(|k| base + k).collect();
        self.te
            .settings()
            .iter()
            .map(|te| EvalJob {
                train: job.clone(),
                te: *te,
                trials: self.trials,
                seeds: seeds.clone(),
            })
            .collect()
    }

    /// Environment seed of the TE vs raw trace episode: in the evaluation range, after the
    /// trial seeds.
    pub fn trace_seed(&self, task: &str) -> u64 {
        EVAL_SEED_BASE + self.task_index(task) * SEEDS_PER_SLOT + self.trials as u64
    }

    /// Units of work, for the overall progress: datasets + models + evaluation cells.
    pub fn total_units(&self) -> usize {
        let models = self.train_jobs().len();
        self.tasks.len() + models + models * self.te.settings().len()
    }

    pub fn dataset_dir(&self, task: &str) -> PathBuf {
        self.out.join("datasets").join(task)
    }
    pub fn model_dir(&self, job: &TrainJob) -> PathBuf {
        self.out.join("models").join(job.key())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(profile: Profile) -> TablePlan {
        TablePlan::new(
            vec!["feeding".into(), "wiping".into(), "fetching".into()],
            profile.dims(),
            vec![Arch::Pact, Arch::Act],
            TeMode::Both,
            profile.demos(),
            profile.trials(),
            None,
            None,
            profile,
            Path::new("results"),
        )
        .unwrap()
    }

    #[test]
    fn the_full_grid_is_the_papers() {
        let p = plan(Profile::Full);
        let jobs = p.train_jobs();
        assert_eq!(jobs.len(), 3 * 5 * 2);
        assert_eq!(jobs[0].key(), "feeding-act-32");
        assert_eq!(jobs[1].key(), "feeding-pact-32");
        assert_eq!(jobs[29].key(), "fetching-pact-512");
        let evals = p.eval_jobs(&jobs[1]);
        assert_eq!(
            evals.iter().map(|e| e.key()).collect::<Vec<_>>(),
            ["feeding-pact-32-raw", "feeding-pact-32-te"]
        );
        assert_eq!(evals[0].seeds, evals[1].seeds);
        assert_eq!(evals[0].seeds.len(), Profile::Full.trials());
        assert_eq!(p.total_units(), 3 + 30 + 60);
    }

    #[test]
    fn seed_ranges_are_disjoint_and_training_seeds_unique() {
        let p = plan(Profile::Full);
        let mut record: Vec<u64> = Vec::new();
        for t in &p.tasks {
            record.extend((0..p.demos as u64).map(|k| p.record_seed(t) + k));
        }
        let train: Vec<u64> = p.train_jobs().iter().map(|j| j.seed).collect();
        let mut eval: Vec<u64> = Vec::new();
        for j in p.train_jobs() {
            for e in p.eval_jobs(&j) {
                eval.extend(e.seeds);
            }
        }
        for s in &eval {
            assert!(
                !record.contains(s) && !train.contains(s),
                "eval seed {s} reused"
            );
        }
        for s in &train {
            assert!(!record.contains(s));
        }
        let mut uniq = train.clone();
        uniq.sort_unstable();
        uniq.dedup();
        assert_eq!(uniq.len(), train.len());
    }

    #[test]
    fn bad_plans_are_explained() {
        let e = |dims: Vec<usize>, demos, trials, steps| {
            TablePlan::new(
                vec!["feeding".into()],
                dims,
                vec![Arch::Act],
                TeMode::On,
                demos,
                trials,
                steps,
                None,
                Profile::Quick,
                Path::new("r"),
            )
            .unwrap_err()
            .to_string()
        };
        assert!(e(vec![30], 10, 10, None).contains("dim 30"));
        assert!(e(vec![32], 1, 10, None).contains("--demos 1"));
        assert!(e(vec![32], 10, 0, None).contains("--trials"));
        assert!(e(vec![32], 10, 10, Some(0)).contains("--steps"));
        for lr in [0.0, -1e-3, 1.5, f64::NAN] {
            let err = TablePlan::new(
                vec!["feeding".into()],
                vec![32],
                vec![Arch::Act],
                TeMode::On,
                10,
                10,
                None,
                Some(lr),
                Profile::Quick,
                Path::new("r"),
            )
            .unwrap_err()
            .to_string();
            assert!(err.contains("--lr"), "{err}");
        }
        let p = TablePlan::new(
            vec!["a".into(), "a".into()],
            vec![64, 32, 64],
            vec![Arch::Pact, Arch::Act, Arch::Pact],
            TeMode::On,
            5,
            5,
            Some(7),
            None,
            Profile::Full,
            Path::new("r"),
        )
        .unwrap();
        assert_eq!(
            (
                p.tasks.len(),
                p.dims.clone(),
                p.archs.clone(),
                p.train_steps.clone()
            ),
            (1, vec![32, 64], vec![Arch::Act, Arch::Pact], vec![7, 7])
        );
    }

    #[test]
    fn learning_rates_follow_the_dim_unless_given_and_reach_every_job() {
        let p = plan(Profile::Full);
        assert_eq!(p.train_lr, vec![1e-3, 1e-4, 1e-4, 1e-4, 1e-4]);
        let lr_of = |p: &TablePlan, key: &str| {
            p.train_jobs()
                .into_iter()
                .find(|j| j.key() == key)
                .map(|j| j.lr)
        };
        assert_eq!(lr_of(&p, "wiping-act-32"), Some(1e-3));
        assert_eq!(lr_of(&p, "wiping-act-64"), Some(1e-4));
        assert_eq!(lr_of(&p, "fetching-pact-512"), Some(1e-4));
        let fixed = TablePlan::new(
            vec!["feeding".into()],
            vec![32, 512],
            vec![Arch::Pact],
            TeMode::On,
            5,
            5,
            None,
            Some(2e-4),
            Profile::Full,
            Path::new("r"),
        )
        .unwrap();
        assert_eq!(fixed.train_lr, vec![2e-4, 2e-4]);
        // A state file from before learning rates were planned: LeRobot's 1e-4 everywhere.
        let mut json = serde_json::to_value(&p).unwrap();
        json.as_object_mut().unwrap().remove("train_lr");
        let old: TablePlan = serde_json::from_value(json).unwrap();
        assert_eq!(old.lr_at(0), LEGACY_LR);
        assert_eq!(old.train_jobs()[0].lr, 1e-4);
    }
}
