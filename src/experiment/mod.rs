//! Experiments: the `pact experiment table` grid that reproduces the paper's Table 1 in the
//! simulator. [`plan`] enumerates the cells and their seeds, [`state`] keeps the resumable
//! progress file, [`stages`] are the seams to the recorder / trainer / evaluator (the real
//! ones: [`sim_stages`] and [`policy_trainer`]), and [`runner`] drives them and writes `table.md`, `results.json` and the plots.

pub mod curve;
pub mod plan;
pub mod policy_trainer;
pub mod runner;
pub mod sim_stages;
pub mod stages;
pub mod state;

use std::path::PathBuf;

pub use plan::{EvalJob, Profile, TablePlan, TeMode, TrainJob};
pub use runner::{run_table, TableEvent};
pub use stages::{
    ActionTrace, EvalSummary, Evaluator, Recorder, StageError, TrainSummary, Trainer,
};
pub use state::TableState;

/// What stops a table run.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error("bad table plan: {0}")]
    Plan(String),
    #[error(
        "{path}: this results directory was started with different settings ({detail}); \
         use another --out, or delete {path} to start over"
    )]
    StateMismatch { path: PathBuf, detail: String },
    #[error("{path}: {message}")]
    State { path: PathBuf, message: String },
    #[error("recording the {task} demonstrations into {root} failed: {source}")]
    Record {
        task: String,
        root: PathBuf,
        #[source]
        source: StageError,
    },
    #[error("training {job} into {out} failed: {source}")]
    Train {
        job: String,
        out: PathBuf,
        #[source]
        source: StageError,
    },
    #[error("evaluating {job} from {checkpoint} failed: {source}")]
    Eval {
        job: String,
        checkpoint: PathBuf,
        #[source]
        source: StageError,
    },
    #[error(transparent)]
    Report(#[from] crate::report::ReportError),
}
