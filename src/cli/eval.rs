//! `pact eval --policy DIR --task T --trials N [--te on|off] [--seed S] [--json] [--out DIR]`:
//! run N autonomous trials headless on the simulated bench (unpaced clock), score them with
//! the sim's success detector, save the rollouts as a LeRobot dataset and print the summary.

use std::path::{Path, PathBuf};

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use pact::control::eval::{default_out, evaluate_on, EvalError, EvalOptions};
use pact::control::signals;
use pact::control::snapshot::TrialOutcome;
use pact::control::trials::TrialLog;
use pact::policy::PolicyDevice;
use pact::robot::sim::TaskKind;

/// On/off switch for `--te`.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Switch {
    On,
    Off,
}

/// Arguments of `pact eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Checkpoint directory (written by `pact train`).
    #[arg(long, value_name = "DIR")]
    pub policy: PathBuf,
    /// Simulated task: feeding, wiping or fetching.
    #[arg(long)]
    pub task: TaskKind,
    /// Number of trials.
    #[arg(long, default_value_t = 10)]
    pub trials: usize,
    /// Temporal ensembling (off = chunked execution).
    #[arg(long, value_enum, default_value_t = Switch::On)]
    pub te: Switch,
    /// Run seed; trial i uses sim seed 1_000_000 + seed·1000 + i.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Longest trial in seconds (PACT's phase denominator).
    #[arg(long, default_value_t = 30.0)]
    pub episode_time: f64,
    /// Print the JSON summary instead of the per-trial table.
    #[arg(long)]
    pub json: bool,
    /// Rollout dataset directory (default data/eval/<checkpoint name>-<task>-<te|chunked>);
    /// the trials log is written beside it as <dir>.trials.jsonl.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Where the model runs: cpu, or cuda[:N] (needs a build with --features cuda).
    #[arg(long, default_value = "cpu")]
    pub device: PolicyDevice,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if !args.episode_time.is_finite() || args.episode_time <= 0.0 {
        anyhow::bail!("--episode-time must be positive seconds");
    }
    // A device this build or machine cannot run fails before the checkpoint is read.
    args.device.device()?;
    let opts = EvalOptions {
        trials: args.trials,
        te: args.te == Switch::On,
        seed: args.seed,
        out: args.out.clone(),
        episode_time_s: args.episode_time,
        ..Default::default()
    };
    let bar = if args.json {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(args.trials as u64)
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} trials  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    // Ctrl-C ends the trial in progress; the finished ones stay saved and are named.
    let _signals = signals::install_stop_flag().context("installing the signal handler")?;
    let mut done = (0, 0);
    let summary = evaluate_on(&args.policy, args.device, args.task, &opts, |p| {
        done = (p.trial, p.successes);
        bar.set_position(p.trial as u64);
        bar.set_message(format!(
            "trial {} frame {} · {} successes",
            p.trial + 1,
            p.frame,
            p.successes
        ));
    })
    .map_err(|e| {
        if let EvalError::Interrupted { signal, .. } = e {
            let out = opts
                .out
                .clone()
                .unwrap_or_else(|| default_out(&args.policy, args.task, opts.te));
            anyhow::anyhow!(
                "evaluation interrupted by {} during trial {} of {}: {} trial(s) done ({} successful), \
                 their rollouts in {} and scores in {}; the trial in progress was dropped",
                signals::name(signal),
                done.0 + 1,
                args.trials,
                done.0,
                done.1,
                out.display(),
                out.with_extension("trials.jsonl").display()
            )
        } else {
            anyhow::Error::new(e).context(format!("evaluating {}", args.policy.display()))
        }
    })?;
    bar.finish_and_clear();
    let trials_log = summary.dataset.with_extension("trials.jsonl");
    if args.json {
        let json = serde_json::json!({
            "policy": summary.policy,
            "task": summary.task,
            "te": summary.te,
            "trials": summary.trials,
            "successes": summary.successes,
            "rate": summary.rate,
            "ci95": summary.ci95,
            "median_step_ms": summary.median_step_ms,
        });
        println!("{}", serde_json::to_string_pretty(&json)?);
        return Ok(());
    }
    let records = TrialLog::new(trials_log.clone())
        .load()
        .with_context(|| format!("reading {}", trials_log.display()))?;
    let fps = dataset_fps(&summary.dataset);
    println!(
        "{:>5}  {:>9}  {:<8}  {:>8}  stages reached",
        "trial", "seed", "success", "duration"
    );
    for (i, (seed, outcome)) in summary.seeds.iter().zip(&summary.outcomes).enumerate() {
        // This run's record of the trial: the log is shared with earlier runs, the seed is not.
        let rec = records.iter().rev().find(|r| r.seed == Some(*seed));
        let duration = match (rec, fps) {
            (Some(r), Some(fps)) if fps > 0.0 => format!("{:.1} s", r.frames as f64 / fps),
            _ => "-".into(),
        };
        let stages = rec
            .map(|r| r.stages_reached.join(", "))
            .filter(|s| !s.is_empty())
            .unwrap_or_else(|| "-".into());
        let success = match outcome {
            TrialOutcome::Success => "yes",
            TrialOutcome::Partial => "partial",
            TrialOutcome::Fail => "no",
            TrialOutcome::Intervention => "e-stop",
        };
        println!("{i:>5}  {seed:>9}  {success:<8}  {duration:>8}  {stages}");
    }
    println!(
        "{}/{} successes ({:.0} %, 95 % CI {:.0}–{:.0} %) · {} on {} · TE {} · median step {:.1} ms",
        summary.successes,
        summary.trials,
        summary.rate * 100.0,
        summary.ci95[0] * 100.0,
        summary.ci95[1] * 100.0,
        summary.policy,
        summary.task,
        if summary.te { "on" } else { "off" },
        summary.median_step_ms
    );
    println!("rollouts: {}", summary.dataset.display());
    println!("trials log: {}", trials_log.display());
    Ok(())
}

/// The rollout dataset's frame rate (its `meta/info.json`), for trial durations.
fn dataset_fps(root: &Path) -> Option<f64> {
    let text = std::fs::read_to_string(root.join("meta").join("info.json")).ok()?;
    serde_json::from_str::<serde_json::Value>(&text).ok()?["fps"].as_f64()
}
