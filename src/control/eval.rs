//! Headless evaluation: N autonomous trials of a checkpoint on the simulated bench, scored by
//! the sim's success detector, with every rollout saved as a LeRobot v3.0 episode. The trials
//! run through the real [`ControlLoop`] (pre-flight, clamp, watchdogs, parking between
//! trials) on an unpaced sim clock, so a seed reproduces the run exactly. Evaluation seeds
//! (`1_000_000 + seed·1000 + trial`) never overlap the recording seeds (session seed +
//! episode index, small numbers), so a policy is never scored on a scene it was trained on.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::control_loop::{ControlError, ControlLoop, ControlOptions};
use super::snapshot::{ArmedMode, Command, SafetyState, TrialOutcome};
use super::wiring;
use crate::dataset::DatasetError;
use crate::policy::{load_policy_on, PolicyDevice};
use crate::robot::sim::TaskKind;
use crate::session::Session;
use crate::stats::wilson_95;

/// First evaluation seed; recordings use the session seed (0 by default) + episode index.
pub const EVAL_SEED_BASE: u64 = 1_000_000;

/// The sim seed of evaluation trial `trial` for run seed `seed`.
pub fn eval_seed(seed: u64, trial: usize) -> u64 {
    EVAL_SEED_BASE + seed * 1000 + trial as u64
}

/// How to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalOptions {
    pub trials: usize,
    /// Temporal ensembling on (else chunked execution).
    pub te: bool,
    pub seed: u64,
    /// Sim seed of the first trial (trial k uses `first_seed + k`); default
    /// [`eval_seed`]`(seed, 0)`. Callers with their own seed plan (`pact experiment table`) set it.
    pub first_seed: Option<u64>,
    /// Dataset directory for the rollouts (default [`default_out`]:
    /// `data/eval/<checkpoint name>-<task>-<te|chunked>`).
    pub out: Option<PathBuf>,
    /// Longest trial, seconds (also PACT's phase denominator).
    pub episode_time_s: f64,
    pub fps: u32,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            trials: 10,
            te: true,
            seed: 0,
            first_seed: None,
            out: None,
            episode_time_s: 30.0,
            fps: 30,
        }
    }
}

impl EvalOptions {
    /// The sim seed of trial 0.
    pub fn first_seed(&self) -> u64 {
        self.first_seed.unwrap_or_else(|| eval_seed(self.seed, 0))
    }
}

/// Progress after a control tick.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalProgress {
    /// Trial in progress (0-based).
    pub trial: usize,
    pub trials: usize,
    /// Successes among the finished trials.
    pub successes: usize,
    /// Frames run in this trial.
    pub frame: usize,
}

/// The result of an evaluation (serialised as `pact eval --json` prints it).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EvalSummary {
    pub policy: String,
    pub task: String,
    pub te: bool,
    pub trials: usize,
    pub successes: usize,
    pub rate: f64,
    pub ci95: [f64; 2],
    /// Median wall time of one control tick while a trial ran (inference included).
    pub median_step_ms: f64,
    pub seeds: Vec<u64>,
    pub outcomes: Vec<TrialOutcome>,
    /// Where the rollouts were saved.
    pub dataset: PathBuf,
}

/// Evaluation failures; each says what to fix.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("--trials must be at least 1")]
    NoTrials,
    #[error("{path}: cannot load the policy: {message}")]
    Policy { path: String, message: String },
    #[error("{0}")]
    Session(String),
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error(transparent)]
    Control(#[from] ControlError),
    #[error("trial {trial}: pre-flight refused to arm the policy: {reasons}")]
    Refused { trial: usize, reasons: String },
    #[error("trial {trial}: e-stopped ({reason}); the rollout was dropped")]
    EStopped { trial: usize, reason: String },
    #[error("{0}: already holds a dataset; pass another --out or remove it to re-run")]
    OutExists(String),
    #[error("trial {trial}: did not end within {ticks} ticks")]
    Stuck { trial: usize, ticks: usize },
    #[error("trial {trial}: interrupted by {}; the rollout in progress was dropped", super::signals::name(*signal))]
    Interrupted { trial: usize, signal: i32 },
}

/// The rollout directory used when `--out` is not given: datasets go under `data/`, as the
/// sessions' recordings do, so `data/eval/<checkpoint name>-<task>-<te|chunked>` (never inside
/// the checkpoint). Its trials log sits beside it (`<dir>.trials.jsonl`).
pub fn default_out(policy_dir: &Path, task: TaskKind, te: bool) -> PathBuf {
    let name = policy_dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "policy".into());
    Path::new("data").join("eval").join(format!(
        "{name}-{}-{}",
        task.name(),
        if te { "te" } else { "chunked" }
    ))
}

fn eval_session(
    task: TaskKind,
    opts: &EvalOptions,
    cameras: &[(String, [usize; 3])],
) -> Result<Session, EvalError> {
    let mut text = format!(
        "[session]\nname = \"eval-{task}\"\nbackend = \"sim\"\nfps = {fps}\nepisode_time_s = {len}\n\
         reset_time_s = 0\nepisodes = 1\n\n[sim]\ntask = \"{task}\"\nseed = {seed}\nrealtime = false\n\n\
         [policy]\ntemporal_ensemble = {te}\n",
        task = task.name(),
        fps = opts.fps,
        len = opts.episode_time_s,
        seed = opts.first_seed(),
        te = opts.te,
    );
    for (name, [_, h, w]) in cameras {
        text.push_str(&format!(
            "\n[[cameras]]\nname = \"{name}\"\nwidth = {w}\nheight = {h}\n"
        ));
    }
    Session::parse(&text, Path::new("eval.toml"))
        .map_err(|e| EvalError::Session(format!("building the evaluation session: {e}")))
}

/// Run `opts.trials` sim trials of the checkpoint at `policy_dir` on `task`.
pub fn evaluate(
    policy_dir: &Path,
    task: TaskKind,
    opts: &EvalOptions,
    progress: impl FnMut(EvalProgress),
) -> Result<EvalSummary, EvalError> {
    evaluate_on(policy_dir, PolicyDevice::Cpu, task, opts, progress)
}

/// [`evaluate`] with the model on `device` (`pact eval --device`).
pub fn evaluate_on(
    policy_dir: &Path,
    device: PolicyDevice,
    task: TaskKind,
    opts: &EvalOptions,
    mut progress: impl FnMut(EvalProgress),
) -> Result<EvalSummary, EvalError> {
    if opts.trials == 0 {
        return Err(EvalError::NoTrials);
    }
    let policy = load_policy_on(policy_dir, device).map_err(|e| EvalError::Policy {
        path: policy_dir.display().to_string(),
        message: e.to_string(),
    })?;
    let spec = policy.spec().clone();
    let mut session = eval_session(task, opts, &spec.cameras)?;
    if let Some(sim) = session.sim.as_mut().filter(|_| spec.env_state_dim > 0) {
        // The model reads the scene's object positions (pre-flight checks the length).
        sim.environment_state = true;
    }
    let out = opts
        .out
        .clone()
        .unwrap_or_else(|| default_out(policy_dir, task, opts.te));
    if out.join("meta").join("info.json").exists() {
        return Err(EvalError::OutExists(out.display().to_string()));
    }
    let bench = crate::control::bench::sim::build_sim_bench(&session)
        .map_err(|e| EvalError::Session(e.to_string()))?;
    let sink = wiring::open_sink(&session, Some(&out), true)?;
    let name = policy_dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| policy_dir.display().to_string());
    let control = ControlOptions {
        sink: Some(Box::new(sink)),
        policy: Some(policy),
        policy_name: Some(name.clone()),
        trials_path: Some(out.with_extension("trials.jsonl")),
        record_trials: true,
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(bench, session.clone(), control)?;
    // Generous bound: a trial plus parking back to rest.
    let max_ticks = session.max_episode_frames() * 4 + 600;
    let mut outcomes = Vec::with_capacity(opts.trials);
    let mut step_ms: Vec<f64> = Vec::new();
    let mut successes = 0;
    let result = (|| {
        for trial in 0..opts.trials {
            lp.handle(Command::Arm(ArmedMode::Policy));
            let snap = lp.snapshot();
            if !snap.safety.is_armed() {
                return Err(EvalError::Refused {
                    trial,
                    reasons: snap.preflight_failures.join("; "),
                });
            }
            let mut ticks = 0;
            loop {
                // A stop signal `pact eval` watches for (none is watched elsewhere).
                if let Some(signal) = super::signals::received() {
                    return Err(EvalError::Interrupted { trial, signal });
                }
                let t0 = Instant::now();
                lp.tick();
                let snap = lp.snapshot();
                match &snap.safety {
                    SafetyState::Armed(_) => {
                        step_ms.push(t0.elapsed().as_secs_f64() * 1000.0);
                    }
                    SafetyState::Disarmed => break,
                    SafetyState::EStopped { reason, .. } => {
                        return Err(EvalError::EStopped {
                            trial,
                            reason: reason.clone(),
                        })
                    }
                    _ => {}
                }
                progress(EvalProgress {
                    trial,
                    trials: opts.trials,
                    successes,
                    frame: snap.phase.frame,
                });
                ticks += 1;
                if ticks > max_ticks {
                    return Err(EvalError::Stuck {
                        trial,
                        ticks: max_ticks,
                    });
                }
            }
            let outcome = lp
                .snapshot()
                .pending_trial
                .as_ref()
                .and_then(|p| p.auto_outcome)
                .unwrap_or(TrialOutcome::Fail);
            if outcome == TrialOutcome::Success {
                successes += 1;
            }
            outcomes.push(outcome);
        }
        Ok(())
    })();
    lp.close();
    result?;
    step_ms.sort_by(f64::total_cmp);
    let median_step_ms = step_ms.get(step_ms.len() / 2).copied().unwrap_or(0.0);
    // Six decimals: the interval's float noise (5e-17 for 0 successes) is not information.
    let round6 = |x: f64| (x * 1e6).round() / 1e6;
    let (lo, hi) = wilson_95(successes, opts.trials);
    let (lo, hi) = (round6(lo), round6(hi));
    Ok(EvalSummary {
        policy: name,
        task: task.name().to_string(),
        te: opts.te,
        trials: opts.trials,
        successes,
        rate: successes as f64 / opts.trials as f64,
        ci95: [lo, hi],
        median_step_ms,
        seeds: (0..opts.trials as u64)
            .map(|i| opts.first_seed() + i)
            .collect(),
        outcomes,
        dataset: out,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eval_seeds_never_meet_recording_seeds() {
        assert_eq!(eval_seed(0, 0), 1_000_000);
        assert_eq!(eval_seed(2, 5), 1_002_005);
        assert_ne!(eval_seed(1, 0), eval_seed(0, 0));
    }

    #[test]
    fn the_session_carries_the_policy_cameras_and_te() {
        let opts = EvalOptions {
            te: false,
            seed: 3,
            episode_time_s: 2.0,
            ..Default::default()
        };
        let s = eval_session(TaskKind::Wiping, &opts, &[("top".into(), [3, 48, 64])]).unwrap();
        assert_eq!(s.cameras.len(), 1);
        assert_eq!((s.cameras[0].width, s.cameras[0].height), (64, 48));
        assert_eq!(s.policy.temporal_ensemble, Some(false));
        assert_eq!(s.sim.as_ref().map(|x| x.seed), Some(1_003_000));
        assert_eq!(s.max_episode_frames(), 60);
    }

    #[test]
    fn zero_trials_is_an_error() {
        let opts = EvalOptions {
            trials: 0,
            ..Default::default()
        };
        let e = evaluate(Path::new("nowhere"), TaskKind::Feeding, &opts, |_| {}).unwrap_err();
        assert!(matches!(e, EvalError::NoTrials));
    }
}
