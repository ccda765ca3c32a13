//! `pact bench table`: the paper's Table 1 reproduced in the simulator in one command —
//! record demos per task, train each (task, arch, dim), evaluate each with TE on and off,
//! write `OUT/table.md`, `OUT/results.json`, `OUT/paper_comparison.md` and `OUT/plots/`.
//! Resumable: rerun the same command and finished datasets, models and cells are skipped.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};

use pact::experiment::policy_trainer::PolicyTrainer;
use pact::experiment::{run_bench, BenchEvent, BenchPlan, Evaluator, Profile, Recorder, TeMode};
use pact::report::table::Arch;

/// Arguments of `pact bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub command: BenchCmd,
}

#[derive(clap::Subcommand, Debug)]
pub enum BenchCmd {
    /// Reproduce the accuracy table (tasks × dims × {ACT, ACT+TE, PACT, PACT+TE}).
    Table(TableArgs),
}

#[derive(clap::Args, Debug)]
pub struct TableArgs {
    /// Tasks, comma separated.
    #[arg(long, value_delimiter = ',', default_value = "feeding,wiping,fetching")]
    pub tasks: Vec<String>,
    /// Embedding dims, comma separated (default: 32..512, or 32,128 with --quick).
    #[arg(long, value_delimiter = ',')]
    pub dims: Option<Vec<usize>>,
    /// Architectures, comma separated: act, pact.
    #[arg(long, value_delimiter = ',', default_value = "act,pact")]
    pub archs: Vec<String>,
    /// Temporal ensembling at evaluation: on, off or both.
    #[arg(long, default_value = "both")]
    pub te: String,
    /// Demonstrations recorded per task (default 50, 10 with --quick).
    #[arg(long)]
    pub demos: Option<usize>,
    /// Evaluation trials per cell (default 50, 10 with --quick).
    #[arg(long)]
    pub trials: Option<usize>,
    /// Training steps for every model (default: per dim from the profile).
    #[arg(long)]
    pub steps: Option<usize>,
    /// The quick profile: dims 32,128, 10 demos, 10 trials, 100 steps per model.
    #[arg(long)]
    pub quick: bool,
    /// Print the grid, the seeds and what is already done, then stop.
    #[arg(long)]
    pub plan_only: bool,
    /// Results directory (state file, datasets, models, tables, plots).
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        BenchCmd::Table(a) => table(a),
    }
}

fn plan_from(a: &TableArgs) -> anyhow::Result<BenchPlan> {
    let profile = if a.quick {
        Profile::Quick
    } else {
        Profile::Full
    };
    let archs = a
        .archs
        .iter()
        .map(|s| {
            Arch::parse(s.trim()).with_context(|| format!("--archs: {s:?} is not act or pact"))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let Some(te) = TeMode::parse(a.te.trim()) else {
        bail!("--te {:?}: use on, off or both", a.te);
    };
    let tasks = a.tasks.iter().map(|t| t.trim().to_string()).collect();
    Ok(BenchPlan::new(
        tasks,
        a.dims.clone().unwrap_or_else(|| profile.dims()),
        archs,
        te,
        a.demos.unwrap_or_else(|| profile.demos()),
        a.trials.unwrap_or_else(|| profile.trials()),
        a.steps,
        profile,
        &a.out,
    )?)
}

fn table(a: TableArgs) -> anyhow::Result<()> {
    let plan = plan_from(&a)?;
    print_plan(&plan)?;
    if a.plan_only {
        return Ok(());
    }
    let (mut recorder, mut evaluator) = sim_stages(&plan.out)?;
    let mut trainer = PolicyTrainer::default();
    let bar = ProgressBar::new(plan.total_units() as u64);
    bar.set_style(
        ProgressStyle::with_template("[{pos:>3}/{len}] {bar:30} [{elapsed_precise}] {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let started = std::time::Instant::now();
    let cells = run_bench(
        &plan,
        recorder.as_mut(),
        &mut trainer,
        evaluator.as_mut(),
        &mut |ev| match ev {
            BenchEvent::Skipped { done, what, .. } => {
                bar.set_position(done as u64);
                bar.println(format!("skip  {what} (done in an earlier run)"));
            }
            BenchEvent::Started { done, what, .. } => {
                bar.set_position(done as u64);
                bar.set_message(what);
            }
            BenchEvent::TrainStep { what, step, steps } => {
                bar.set_message(format!("train {what}: step {step}/{steps}"))
            }
            BenchEvent::Finished {
                done,
                what,
                seconds,
                cell,
                ..
            } => {
                bar.set_position(done as u64);
                let result = cell
                    .map(|c| format!(": {}/{} = {}", c.successes, c.trials, c.display()))
                    .unwrap_or_default();
                bar.println(format!("done  {what}{result} ({seconds:.0} s)"));
            }
            BenchEvent::Wrote { path } => bar.println(format!("wrote {}", path.display())),
        },
    )
    .with_context(|| format!("bench table into {}", plan.out.display()))?;
    bar.finish_and_clear();
    println!(
        "{} cells in {:.1} min; table: {}",
        cells.len(),
        started.elapsed().as_secs_f64() / 60.0,
        plan.out.join("table.md").display()
    );
    Ok(())
}

fn print_plan(plan: &BenchPlan) -> anyhow::Result<()> {
    let state = pact::experiment::BenchState::open(plan)?;
    let jobs = plan.train_jobs();
    println!(
        "bench table → {}: {} tasks × {} dims × {} archs = {} models, {} cells ({} demos/task, {} trials/cell)",
        plan.out.display(),
        plan.tasks.len(),
        plan.dims.len(),
        plan.archs.len(),
        jobs.len(),
        jobs.len() * plan.te.settings().len(),
        plan.demos,
        plan.trials
    );
    for (d, s) in plan.dims.iter().zip(&plan.train_steps) {
        println!("  dim {d:>3}: {s} training steps, batch {}", plan.batch);
    }
    println!(
        "  seeds: demos from {}, training from {}, evaluation from {} (disjoint ranges)",
        pact::experiment::plan::RECORD_SEED_BASE,
        pact::experiment::plan::TRAIN_SEED_BASE,
        pact::experiment::plan::EVAL_SEED_BASE
    );
    println!(
        "  already done: {} datasets, {} models, {} cells",
        state.datasets.len(),
        state.models.len(),
        state.cells.len()
    );
    Ok(())
}

/// The headless sim recorder (issue C) and the sim evaluator (issue E) this command runs.
/// They plug in here as `Box<dyn Recorder>` / `Box<dyn Evaluator>`:
/// - `Recorder::record(task, demos, seed, root)`: the loop of `pact record` —
///   `Session::load("sessions/sim-<task>.toml")` with `session.episodes = demos`, the `[sim]`
///   seed = `seed`, `realtime = false`; `robot::sim::build_bench`,
///   `control::wiring::open_sink(&s, Some(root), true)`, `control::spawn_with`,
///   `Command::Arm(ArmedMode::Record)`, wait for Disarmed; return the dataset's frame count.
/// - `Evaluator::evaluate(job, checkpoint)`: `pact eval` — `policy::load_policy(checkpoint)`,
///   TE per `job.te`, one scored trial per `job.seeds[k]` on the task's sim bench.
/// - `Evaluator::action_trace`: one TE episode logging, per step, one joint of the newest
///   chunk's first action (raw) and of the `TemporalEnsembler` output.
fn sim_stages(_out: &Path) -> anyhow::Result<(Box<dyn Recorder>, Box<dyn Evaluator>)> {
    bail!(
        "this build has no headless sim recorder / evaluator for `pact bench table` yet \
         (needs `pact record --headless` and `pact eval` from the control branch); \
         `--plan-only` shows the grid"
    )
}
