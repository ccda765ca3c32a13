//! The real recorder and evaluator of a table run, on the simulated bench: demonstrations are
//! recorded through the control loop in Record mode with the scripted demonstrator as the
//! leader (what `pact record` does), and every cell is scored by `control::eval::evaluate`
//! (what `pact eval` does). Both run the loop synchronously on the unpaced sim clock, so a
//! seed reproduces a run exactly. Camera images are rendered at the table's size (smaller than
//! the console's default, to keep training inside the time budget).

use std::path::{Path, PathBuf};

use super::plan::{EvalJob, TrainJob};
use super::stages::{ActionTrace, EvalSummary, Evaluator, Recorder, StageError};
use crate::control::bench::expert::builtin_session;
use crate::control::eval::{evaluate_on, EvalOptions};
use crate::control::snapshot::{ArmedMode, Command, SafetyState};
use crate::control::{wiring, ControlLoop, ControlOptions};
use crate::dataset::reader::DatasetReader;
use crate::policy::PolicyDevice;
use crate::robot::sim::TaskKind;
use crate::session::Session;

/// Camera size (height, width) of the table's recordings and evaluations.
pub const TABLE_CAMERA_HW: (u32, u32) = (48, 64);

fn task_kind(task: &str) -> Result<TaskKind, StageError> {
    Ok(task.parse::<TaskKind>()?)
}

/// The built-in session of a task, unpaced, with the table's camera size.
pub fn table_session(task: &str, seed: u64, camera_hw: (u32, u32)) -> Result<Session, StageError> {
    let mut s = builtin_session(task_kind(task)?);
    if let Some(sim) = s.sim.as_mut() {
        sim.seed = seed;
        sim.realtime = false;
    }
    for c in &mut s.cameras {
        c.height = camera_hw.0;
        c.width = camera_hw.1;
    }
    Ok(s)
}

/// Arm `mode`; when the pre-flight refuses, close the loop and name its reasons.
fn arm(lp: &mut ControlLoop, mode: ArmedMode, what: &str) -> Result<(), StageError> {
    lp.handle(Command::Arm(mode));
    if lp.snapshot().safety.is_armed() {
        return Ok(());
    }
    let why = lp.snapshot().preflight_failures.join("; ");
    lp.close();
    Err(format!("{what}: refused to arm: {why}").into())
}

/// Records demonstrations with the sim's scripted demonstrator.
#[derive(Debug, Clone)]
pub struct SimRecorder {
    pub camera_hw: (u32, u32),
}

impl Default for SimRecorder {
    fn default() -> Self {
        SimRecorder {
            camera_hw: TABLE_CAMERA_HW,
        }
    }
}

impl Recorder for SimRecorder {
    fn record(
        &mut self,
        task: &str,
        demos: usize,
        seed: u64,
        root: &Path,
    ) -> Result<usize, StageError> {
        let mut session = table_session(task, seed, self.camera_hw)?;
        session.session.episodes = demos;
        let bench = crate::control::bench::sim::build_sim_bench(&session)?;
        let sink = wiring::open_sink(&session, Some(root), true)?;
        let opts = ControlOptions {
            sink: Some(Box::new(sink)),
            ..Default::default()
        };
        let mut lp = ControlLoop::with_options(bench, session.clone(), opts)?;
        arm(&mut lp, ArmedMode::Record, &format!("recording {task}"))?;
        // Each demonstration plus its reset phase, with room to spare.
        let per_episode = session.max_episode_frames()
            + (session.session.reset_time_s * session.session.fps as f64) as usize
            + 600;
        let max_ticks = per_episode * (demos + 1);
        let mut result = Ok(());
        for _ in 0..max_ticks {
            lp.tick();
            match &lp.snapshot().safety {
                SafetyState::Disarmed => break,
                SafetyState::EStopped { reason, .. } => {
                    result = Err(format!("recording {task}: e-stopped: {reason}"));
                    break;
                }
                _ => {}
            }
        }
        lp.close();
        result?;
        let reader = DatasetReader::open(root)?;
        if reader.num_episodes() != demos {
            return Err(format!(
                "{}: recorded {} of {demos} demonstrations within {max_ticks} ticks",
                root.display(),
                reader.num_episodes()
            )
            .into());
        }
        Ok(reader.num_frames())
    }
}

/// Scores cells with `control::eval::evaluate`; rollouts are kept under `rollouts/`.
#[derive(Debug, Clone)]
pub struct SimEvaluator {
    /// Directory for the rollout datasets (one per cell).
    pub rollouts: PathBuf,
    /// Where the models run (`pact experiment table --device`).
    pub device: PolicyDevice,
}

impl SimEvaluator {
    pub fn new(out: &Path) -> SimEvaluator {
        SimEvaluator {
            rollouts: out.join("rollouts"),
            device: PolicyDevice::Cpu,
        }
    }
}

fn task_episode_time(task: &str) -> Result<f64, StageError> {
    Ok(builtin_session(task_kind(task)?).session.episode_time_s)
}

impl Evaluator for SimEvaluator {
    fn evaluate(&mut self, job: &EvalJob, checkpoint: &Path) -> Result<EvalSummary, StageError> {
        let first = *job
            .seeds
            .first()
            .ok_or_else(|| format!("{job}: no evaluation seeds"))?;
        if job
            .seeds
            .iter()
            .enumerate()
            .any(|(k, s)| *s != first + k as u64)
        {
            return Err(format!("{job}: evaluation seeds must be consecutive").into());
        }
        let out = self.rollouts.join(job.key());
        // A cell that is not in the state file is not finished: its rollouts are stale.
        if out.exists() {
            std::fs::remove_dir_all(&out)
                .map_err(|e| format!("{}: cannot clear stale rollouts: {e}", out.display()))?;
        }
        let trials_log = out.with_extension("trials.jsonl");
        if trials_log.exists() {
            std::fs::remove_file(&trials_log)
                .map_err(|e| format!("{}: cannot clear: {e}", trials_log.display()))?;
        }
        let opts = EvalOptions {
            trials: job.trials,
            te: job.te,
            first_seed: Some(first),
            out: Some(out),
            episode_time_s: task_episode_time(&job.train.task)?,
            ..Default::default()
        };
        let task = task_kind(&job.train.task)?;
        let s = evaluate_on(checkpoint, self.device, task, &opts, |_| {})?;
        Ok(EvalSummary {
            trials: s.trials,
            successes: s.successes,
        })
    }

    fn action_trace(
        &mut self,
        job: &TrainJob,
        checkpoint: &Path,
        seed: u64,
    ) -> Result<ActionTrace, StageError> {
        let policy = crate::policy::load_policy(checkpoint)
            .map_err(|e| format!("{}: {e}", checkpoint.display()))?;
        let mut session = table_session(&job.task, seed, self.camera_hw_of(&*policy))?;
        session.policy.temporal_ensemble = Some(true);
        let bench = crate::control::bench::sim::build_sim_bench(&session)?;
        // The trial log goes with the rollouts, not next to the built-in session's path.
        std::fs::create_dir_all(&self.rollouts)
            .map_err(|e| format!("{}: {e}", self.rollouts.display()))?;
        let opts = ControlOptions {
            policy: Some(policy),
            trials_path: Some(
                self.rollouts
                    .join(format!("{}-trace.trials.jsonl", job.key())),
            ),
            ..Default::default()
        };
        let mut lp = ControlLoop::with_options(bench, session.clone(), opts)?;
        arm(&mut lp, ArmedMode::Policy, &job.to_string())?;
        // The shoulder lift: the joint whose motion dominates every task.
        let joint = 1;
        let (mut raw, mut ensembled) = (Vec::new(), Vec::new());
        let mut last_t = f64::NEG_INFINITY;
        for _ in 0..session.max_episode_frames() + 10 {
            lp.tick();
            let snap = lp.snapshot();
            if !snap.safety.is_armed() {
                break;
            }
            if let Some(s) = snap.traces.back() {
                if s.t > last_t {
                    last_t = s.t;
                    if let (Some(r), Some(e)) = (s.raw, s.smoothed) {
                        raw.push(r[joint]);
                        ensembled.push(e[joint]);
                    }
                }
            }
        }
        lp.close();
        Ok(ActionTrace {
            joint: crate::robot::JOINT_NAMES[joint].to_string(),
            fps: session.session.fps as f64,
            raw,
            ensembled,
        })
    }
}

impl SimEvaluator {
    /// The camera size a policy was trained on (its first camera), or the table default.
    fn camera_hw_of(&self, policy: &dyn crate::policy::Policy) -> (u32, u32) {
        policy
            .spec()
            .cameras
            .first()
            .map(|(_, [_, h, w])| (*h as u32, *w as u32))
            .unwrap_or(TABLE_CAMERA_HW)
    }
}
