//! The three seams of a table run. The runner only talks to these traits; the real
//! implementations are the sim recorder (headless recording on `robot::sim`), the policy
//! trainer ([`super::policy_trainer::PolicyTrainer`]) and the sim evaluator (scored trials
//! through the control loop). Tests drive the runner with fakes.

use std::path::Path;

use super::plan::{EvalJob, TrainJob};

/// An error from a stage, kept with its cause chain.
pub type StageError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Records demonstrations into a LeRobotDataset.
pub trait Recorder {
    /// Record `demos` successful demonstrations of `task` into a new dataset at `root`
    /// (demo k uses environment seed `seed + k`). Returns the number of frames written.
    fn record(
        &mut self,
        task: &str,
        demos: usize,
        seed: u64,
        root: &Path,
    ) -> Result<usize, StageError>;
}

/// What a finished training reports.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainSummary {
    pub steps: usize,
    pub seconds: f64,
    pub val_loss: Option<f32>,
}

/// Trains one model on a dataset.
pub trait Trainer {
    /// Train `job` on the dataset at `dataset` and leave a loadable checkpoint in `out`.
    /// If `out` holds a partial run of the same job, continue it. `progress(step, total)`
    /// is called as steps complete.
    fn train(
        &mut self,
        job: &TrainJob,
        dataset: &Path,
        out: &Path,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<TrainSummary, StageError>;
}

/// Outcome of one evaluation cell.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalSummary {
    pub trials: usize,
    pub successes: usize,
}

/// One joint's commanded action over an episode, from the raw policy (the first action of
/// each new chunk) and after temporal ensembling, at the same steps.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionTrace {
    pub joint: String,
    pub fps: f64,
    pub raw: Vec<f32>,
    pub ensembled: Vec<f32>,
}

/// Runs scored trials of a checkpoint in the simulator.
pub trait Evaluator {
    /// Run `job.trials` trials (trial k on environment seed `job.seeds[k]`), temporal
    /// ensembling on iff `job.te`, and count the successes.
    fn evaluate(&mut self, job: &EvalJob, checkpoint: &Path) -> Result<EvalSummary, StageError>;

    /// One episode with temporal ensembling, recording the raw and the ensembled action of
    /// one joint (for the TE vs raw plot).
    fn action_trace(
        &mut self,
        job: &TrainJob,
        checkpoint: &Path,
        seed: u64,
    ) -> Result<ActionTrace, StageError>;
}
