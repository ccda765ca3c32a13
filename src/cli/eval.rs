//! `pact eval --policy DIR --task T --trials N [--te on|off] [--seed S] [--json] [--out DIR]`:
//! run N autonomous trials headless on the simulated bench (unpaced clock), score them with
//! the sim's success detector, save the rollouts as a LeRobot dataset and print the summary.

use std::path::PathBuf;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use pact::control::eval::{evaluate, EvalOptions};
use pact::session::TaskKind;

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
    /// Print only the JSON summary.
    #[arg(long)]
    pub json: bool,
    /// Rollout dataset directory (default DIR/eval-<task>-<te|chunked>).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if !args.episode_time.is_finite() || args.episode_time <= 0.0 {
        anyhow::bail!("--episode-time must be positive seconds");
    }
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
    let summary = evaluate(&args.policy, args.task, &opts, |p| {
        bar.set_position(p.trial as u64);
        bar.set_message(format!(
            "trial {} frame {} · {} successes",
            p.trial + 1,
            p.frame,
            p.successes
        ));
    })
    .with_context(|| format!("evaluating {}", args.policy.display()))?;
    bar.finish_and_clear();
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
    if !args.json {
        eprintln!(
            "rollouts saved to {} (seeds {}..={})",
            summary.dataset.display(),
            summary.seeds.first().copied().unwrap_or(0),
            summary.seeds.last().copied().unwrap_or(0)
        );
    }
    Ok(())
}
