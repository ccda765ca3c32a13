//! The real [`Trainer`] stage: ACT / PACT training in candle
//! ([`crate::policy::train::Trainer`]) on a recorded LeRobotDataset, with the small
//! sim-sized backbone, periodic checkpoints and resume of a partial run.

use std::path::Path;
use std::time::Instant;

use super::plan::TrainJob;
use super::stages::{StageError, TrainSummary, Trainer};
use crate::control::bench::expert::builtin_session;
use crate::dataset::reader::DatasetReader;
use crate::policy::train::trainer::TRAINING_STATE;
use crate::policy::train::{TrainOptions, Trainer as ModelTrainer};
use crate::policy::PolicyDevice;
use crate::report::table::Arch;
use crate::robot::sim::TaskKind;

/// Trains with the project's defaults (LeRobot's ACT recipe, small backbone).
#[derive(Debug, Clone)]
pub struct PolicyTrainer {
    /// Save a resumable checkpoint every this many steps (0: only at the end).
    pub save_every: usize,
    /// Action chunk length.
    pub chunk: usize,
    /// Where the models train (`pact experiment table --device`).
    pub device: PolicyDevice,
}

impl Default for PolicyTrainer {
    fn default() -> Self {
        PolicyTrainer {
            save_every: 250,
            chunk: 50,
            device: PolicyDevice::Cpu,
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
            lr: job.lr,
            chunk: self.chunk.max(1),
            seed: job.seed,
            small_backbone: true,
            dataset: dataset.display().to_string(),
            // Demonstrations end when the task is done; the phase stays frame / the
            // session's maximum episode length.
            max_episode_length: job
                .task
                .parse::<TaskKind>()
                .ok()
                .map(|k| builtin_session(k).max_episode_frames()),
            device: self.device,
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
                // Kept for `pact experiment curve`: the model as it was at this step.
                tr.save(&out.join("checkpoints").join(format!("{:06}", r.step)))?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Frame;
    use crate::dataset::writer::DatasetWriter;
    use crate::dataset::{DatasetSpec, EpisodeSink, FrameRecord};
    use std::sync::Arc;

    fn tiny_dataset(root: &Path) {
        dataset(root, &[("top", 64, 64)], 3, 16);
    }

    /// `cams`: (name, height, width).
    fn dataset(root: &Path, cams: &[(&str, u32, u32)], episodes: usize, len: usize) {
        let spec = DatasetSpec {
            fps: 30,
            robot_type: "so101_follower".into(),
            joint_names: crate::robot::JOINT_NAMES
                .iter()
                .map(|j| format!("{j}.pos"))
                .collect(),
            cameras: cams
                .iter()
                .map(|(n, h, w)| (n.to_string(), *h, *w))
                .collect(),
            video: false,
            record_stage: false,
        };
        let mut w = DatasetWriter::create(root, "local/table-test", spec).unwrap();
        for ep in 0..episodes {
            w.begin_episode("feeding").unwrap();
            for i in 0..len {
                let v: Vec<f32> = (0..6).map(|j| (ep * 5 + i + j) as f32).collect();
                let images = cams
                    .iter()
                    .map(|(n, h, wd)| {
                        let rgb: Vec<u8> = (0..(h * wd * 3) as usize)
                            .map(|k| ((k + i * 7 + ep * 31) % 256) as u8)
                            .collect();
                        let f = Frame {
                            width: *wd,
                            height: *h,
                            rgb: Arc::new(rgb),
                            captured_at: i as f64 / 30.0,
                            seq: i as u64,
                        };
                        (n.to_string(), f)
                    })
                    .collect();
                w.push_frame(FrameRecord {
                    state: v.clone(),
                    action: v.iter().map(|x| x + 0.5).collect(),
                    leader_action: v.clone(),
                    images,
                    wall_time: i as f64 / 30.0,
                    stage: None,
                })
                .unwrap();
            }
            w.save_episode().unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn trains_a_loadable_checkpoint_and_resumes_a_longer_run() {
        let dir = tempfile::tempdir().unwrap();
        let data = dir.path().join("ds");
        tiny_dataset(&data);
        let out = dir.path().join("model");
        let mut job = TrainJob {
            task: "feeding".into(),
            arch: Arch::Pact,
            dim: 32,
            steps: 2,
            batch: 2,
            lr: 1e-3,
            seed: 2_000_001,
        };
        let mut t = PolicyTrainer {
            save_every: 1,
            chunk: 4,
            device: PolicyDevice::Cpu,
        };
        let mut seen = Vec::new();
        let s = t
            .train(&job, &data, &out, &mut |k, n| seen.push((k, n)))
            .unwrap();
        assert_eq!((s.steps, seen), (2, vec![(1, 2), (2, 2)]));
        assert!(s.val_loss.is_some_and(|v| v.is_finite()));
        let policy = crate::policy::load_policy(&out).unwrap();
        assert_eq!(
            (policy.spec().arch.as_str(), policy.spec().dim),
            ("pact", 32)
        );
        // The model at step 1 is kept for the learning curve; the final one is `out` itself.
        let at_1 = out.join("checkpoints").join("000001");
        assert!(crate::policy::load_policy(&at_1).is_ok());
        assert!(!out.join("checkpoints").join("000002").exists());
        // A longer run of the same job continues from step 2 instead of starting over.
        job.steps = 3;
        let mut seen = Vec::new();
        let s = t
            .train(&job, &data, &out, &mut |k, _| seen.push(k))
            .unwrap();
        assert_eq!((s.steps, seen), (3, vec![3]));
        let err = t
            .train(&job, &dir.path().join("missing"), &out, &mut |_, _| {})
            .unwrap_err()
            .to_string();
        assert!(err.contains("missing"), "{err}");
    }
}
