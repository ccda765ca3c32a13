//! The real [`Trainer`] stage: ACT / PACT training in candle
//! ([`crate::policy::train::Trainer`]) on a recorded LeRobotDataset, with the small
//! sim-sized backbone, periodic checkpoints and resume of a partial run.

use std::path::Path;
use std::time::Instant;

use super::plan::TrainJob;
use super::stages::{StageError, TrainSummary, Trainer};
use crate::dataset::reader::DatasetReader;
use crate::policy::train::trainer::TRAINING_STATE;
use crate::policy::train::{TrainOptions, Trainer as ModelTrainer};
use crate::report::table::Arch;

/// Trains with the project's defaults (LeRobot's ACT recipe, small backbone).
#[derive(Debug, Clone)]
pub struct PolicyTrainer {
    /// Save a resumable checkpoint every this many steps (0: only at the end).
    pub save_every: usize,
    /// Action chunk length.
    pub chunk: usize,
}

impl Default for PolicyTrainer {
    fn default() -> Self {
        PolicyTrainer {
            save_every: 250,
            chunk: 50,
        }
    }
}

impl PolicyTrainer {
    /// The options for a job (what `pact train --arch A --dim D --steps S --seed X` would use).
    pub fn options(&self, job: &TrainJob, dataset: &Path) -> TrainOptions {
        TrainOptions {
            pact: job.arch == Arch::Pact,
            dim: job.dim,
            steps: job.steps,
            batch: job.batch.max(1),
            chunk: self.chunk.max(1),
            seed: job.seed,
            small_backbone: true,
            dataset: dataset.display().to_string(),
            ..TrainOptions::default()
        }
    }
}

impl Trainer for PolicyTrainer {
    fn train(
        &mut self,
        job: &TrainJob,
        dataset: &Path,
        out: &Path,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<TrainSummary, StageError> {
        let reader = DatasetReader::open(dataset)?;
        let episodes = (0..reader.num_episodes())
            .map(|k| reader.load_episode(k))
            .collect::<Result<Vec<_>, _>>()?;
        if episodes.len() < 2 {
            return Err(format!(
                "{}: {} episodes; training needs at least 2",
                dataset.display(),
                episodes.len()
            )
            .into());
        }
        let mut tr = ModelTrainer::new(&episodes, self.options(job, dataset))?;
        if out.join(TRAINING_STATE).exists() {
            tr.resume(out)?;
        }
        let t0 = Instant::now();
        while tr.step_count() < job.steps {
            let r = tr.step()?;
            progress(r.step, job.steps);
            if self.save_every > 0 && r.step % self.save_every == 0 && r.step < job.steps {
                tr.save(out)?;
            }
        }
        let val = tr.validate()?;
        tr.save(out)?;
        Ok(TrainSummary {
            steps: tr.step_count(),
            seconds: t0.elapsed().as_secs_f64(),
            val_loss: Some(val),
        })
    }
}
