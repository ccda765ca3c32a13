//! `pact experiment curve`: success vs training steps from a table run's checkpoints.
//! `pact experiment table`: the paper's Table 1 reproduced in the simulator in one command —
//! record demos per task, train each (task, arch, dim), evaluate each with TE on and off,
//! write `OUT/table.md`, `OUT/results.json`, `OUT/paper_comparison.md` and `OUT/plots/`.
//! Resumable: rerun the same command and finished datasets, models and cells are skipped.

use std::path::PathBuf;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};

use pact::experiment::curve::{
    curve_path, merge_rows, rows_from_table, run_curve, CurveEvent, CurvePlan, CurvePoint,
};
use pact::experiment::policy_trainer::PolicyTrainer;
use pact::experiment::runner::Worker;
use pact::experiment::sim_stages::{SimEvaluator, SimRecorder};
use pact::experiment::{run_table, Profile, TableEvent, TablePlan, TeMode};
use pact::policy::PolicyDevice;
use pact::report::line::{line_plot, Series};
use pact::report::table::{read_results_json, Arch, VARIANTS};

/// Arguments of `pact experiment`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub command: ExperimentCmd,
}

#[derive(clap::Subcommand, Debug)]
pub enum ExperimentCmd {
    /// Reproduce the accuracy table (tasks × dims × {ACT, ACT+TE, PACT, PACT+TE}).
    Table(TableArgs),
    /// Success vs training steps: evaluate a table run's saved checkpoints of one dim.
    Curve(CurveArgs),
}

#[derive(clap::Args, Debug)]
pub struct CurveArgs {
    /// The table's results directory (its models/); the curve is written there too.
    #[arg(long, default_value = "results")]
    pub from: PathBuf,
    /// Tasks, comma separated, in the table run's order (a task's trial seeds follow it).
    #[arg(long, value_delimiter = ',', default_value = "feeding,wiping,fetching")]
    pub tasks: Vec<String>,
    /// Architectures, comma separated: act, pact.
    #[arg(long, value_delimiter = ',', default_value = "act,pact")]
    pub archs: Vec<String>,
    /// The models' embedding dim.
    #[arg(long, default_value_t = 64)]
    pub dim: usize,
    /// Training steps to evaluate at, comma separated (checkpoints are saved every 250).
    #[arg(long, value_delimiter = ',', default_value = "500,1000,2000,4000")]
    pub steps: Vec<usize>,
    /// Trials per point (the table's trial seeds).
    #[arg(long, default_value_t = 20)]
    pub trials: usize,
    /// Temporal ensembling: on, off or both.
    #[arg(long, default_value = "both")]
    pub te: String,
    /// Points evaluated at once, one thread each.
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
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
    /// Evaluation trials per cell (default 10, also with --quick).
    #[arg(long)]
    pub trials: Option<usize>,
    /// Training steps for every model (default: per dim from the profile).
    #[arg(long)]
    pub steps: Option<usize>,
    /// AdamW learning rate for every model (default: per dim, 1e-3 at dim 32, 1e-4 above).
    #[arg(long)]
    pub lr: Option<f64>,
    /// The quick profile: dims 32,128, 10 demos, 10 trials, 300 steps per model.
    #[arg(long)]
    pub quick: bool,
    /// Print the grid, the seeds and what is already done, then stop.
    #[arg(long)]
    pub plan_only: bool,
    /// Models trained and evaluated at once, one thread each (each single-threaded: on a
    /// small CPU two single-threaded models finish sooner than one using both cores).
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Results directory (state file, datasets, models, tables, plots).
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// Where the models train and run: cpu, or cuda[:N] (needs a build with --features cuda).
    #[arg(long, default_value = "cpu")]
    pub device: PolicyDevice,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        ExperimentCmd::Table(a) => table(a),
        ExperimentCmd::Curve(a) => curve(a),
    }
}

/// The `--archs` and `--te` flags of both experiment commands.
fn archs_and_te(archs: &[String], te: &str) -> anyhow::Result<(Vec<Arch>, TeMode)> {
    let archs = archs
        .iter()
        .map(|s| {
            Arch::parse(s.trim()).with_context(|| format!("--archs: {s:?} is not act or pact"))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let Some(te) = TeMode::parse(te.trim()) else {
        bail!("--te {te:?}: use on, off or both");
    };
    Ok((archs, te))
}

fn curve(a: CurveArgs) -> anyhow::Result<()> {
    let (archs, te) = archs_and_te(&a.archs, &a.te)?;
    if a.jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let plan = CurvePlan {
        table: a.from.clone(),
        tasks: a.tasks.iter().map(|t| t.trim().to_string()).collect(),
        archs,
        dim: a.dim,
        steps: a.steps.clone(),
        trials: a.trials,
        te,
    };
    let points = plan.points()?.len();
    println!(
        "learning curve: {points} points of {} trials from {}",
        a.trials,
        a.from.display()
    );
    if a.jobs > 1 && std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // candle reads this before its first tensor operation: one thread per evaluation.
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let started = std::time::Instant::now();
    let say = |e: CurveEvent| {
        let t = clock(started.elapsed().as_secs());
        match e {
            CurveEvent::Skipped(p) => println!("[{t}] skip  {p} (done in an earlier run)"),
            CurveEvent::Started(p) => println!("[{t}] start {p}"),
            CurveEvent::Finished(r) => println!(
                "[{t}] done  {} {} d={} at {} steps: {}/{} successes",
                r.task,
                r.arch.label(r.te),
                r.dim,
                r.steps,
                r.successes,
                r.trials
            ),
        }
    };
    // The table's final models, evaluated with the same trials, are points already.
    let results = a.from.join("results.json");
    if results.is_file() {
        let cells = read_results_json(&results)?;
        let n = merge_rows(
            &curve_path(&a.from),
            &rows_from_table(&cells, a.dim, a.trials),
        )?;
        if n > 0 {
            println!("{n} points taken from {}", results.display());
        }
    }
    // Each point's rollouts in a folder of its own: OUT/curve/<steps>/rollouts/<cell>.
    let curve_dir = a.from.join("curve");
    let evaluator_for =
        |p: &CurvePoint| SimEvaluator::new(&curve_dir.join(format!("{:06}", p.steps)));
    let rows = run_curve(&plan, a.jobs, &evaluator_for, &say)?;
    let plots = a.from.join("plots");
    std::fs::create_dir_all(&plots).with_context(|| format!("creating {}", plots.display()))?;
    for task in &plan.tasks {
        let series: Vec<Series> = VARIANTS
            .iter()
            .filter_map(|(arch, te)| {
                let mut pts: Vec<(f64, f64)> = rows
                    .iter()
                    .filter(|r| &r.task == task && r.arch == *arch && r.te == *te)
                    .map(|r| {
                        (
                            r.steps as f64,
                            100.0 * r.successes as f64 / r.trials.max(1) as f64,
                        )
                    })
                    .collect();
                pts.sort_by(|x, y| x.0.total_cmp(&y.0));
                (!pts.is_empty()).then(|| Series::new(arch.label(*te), pts))
            })
            .collect();
        if series.is_empty() {
            continue;
        }
        let path = plots.join(format!("learning_curve_{task}.png"));
        line_plot(
            &path,
            &format!(
                "{task}: success vs training steps (dim {}, {} trials)",
                a.dim, a.trials
            ),
            "training steps",
            "success %",
            &series,
            &[],
        )?;
        println!("wrote {}", path.display());
    }
    println!("wrote {}", curve_path(&a.from).display());
    Ok(())
}

fn plan_from(a: &TableArgs) -> anyhow::Result<TablePlan> {
    let profile = if a.quick {
        Profile::Quick
    } else {
        Profile::Full
    };
    let (archs, te) = archs_and_te(&a.archs, &a.te)?;
    let tasks = a.tasks.iter().map(|t| t.trim().to_string()).collect();
    Ok(TablePlan::new(
        tasks,
        a.dims.clone().unwrap_or_else(|| profile.dims()),
        archs,
        te,
        a.demos.unwrap_or_else(|| profile.demos()),
        a.trials.unwrap_or_else(|| profile.trials()),
        a.steps,
        a.lr,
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
    if a.jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    if a.jobs > 1 && std::env::var_os("RAYON_NUM_THREADS").is_none() {
        // candle reads this before its first tensor operation: one thread per model.
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let mut recorder = SimRecorder::default();
    // A device this build or machine cannot run fails before any work.
    a.device.device()?;
    let trainer = PolicyTrainer {
        device: a.device,
        ..PolicyTrainer::default()
    };
    let mut trainers: Vec<PolicyTrainer> = (0..a.jobs).map(|_| trainer.clone()).collect();
    let evaluator = SimEvaluator {
        device: a.device,
        ..SimEvaluator::new(&plan.out)
    };
    let mut evaluators: Vec<SimEvaluator> = (0..a.jobs).map(|_| evaluator.clone()).collect();
    let mut workers: Vec<Worker> = trainers
        .iter_mut()
        .zip(evaluators.iter_mut())
        .map(|(t, e)| Worker {
            trainer: t,
            evaluator: e,
        })
        .collect();
    let bar = ProgressBar::new(plan.total_units() as u64);
    bar.set_style(
        ProgressStyle::with_template("[{pos:>3}/{len}] {bar:30} [{elapsed_precise}] {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let started = std::time::Instant::now();
    // A line per finished unit, also when the output is a log file (the bar is then hidden).
    let say = |line: String| {
        if bar.is_hidden() {
            println!("[{}] {line}", clock(started.elapsed().as_secs()));
        } else {
            bar.println(line);
        }
    };
    // What each worker is doing, shown together in the bar's message.
    let mut active: std::collections::BTreeMap<String, String> = Default::default();
    let cells = run_table(&plan, &mut recorder, &mut workers, &mut |ev| {
        match ev {
            TableEvent::Skipped { done, what, .. } => {
                bar.set_position(done as u64);
                say(format!("skip  {what} (done in an earlier run)"));
            }
            TableEvent::Started { done, what, .. } => {
                bar.set_position(done as u64);
                say(format!("start {what}"));
                active.insert(unit_key(&what), what);
            }
            TableEvent::TrainStep { what, step, steps } => {
                active.insert(
                    format!("train {what}"),
                    format!("train {what}: {step}/{steps}"),
                );
            }
            TableEvent::Finished {
                done,
                what,
                seconds,
                cell,
                ..
            } => {
                bar.set_position(done as u64);
                active.remove(&unit_key(&what));
                let result = cell
                    .map(|c| format!(": {}/{} = {}", c.successes, c.trials, c.display()))
                    .unwrap_or_default();
                say(format!("done  {what}{result} ({seconds:.0} s)"));
            }
            TableEvent::Wrote { path } => say(format!("wrote {}", path.display())),
        }
        bar.set_message(active.values().cloned().collect::<Vec<_>>().join("  |  "));
    })
    .with_context(|| format!("experiment table into {}", plan.out.display()))?;
    bar.finish_and_clear();
    println!(
        "{} cells in {:.1} min; table: {}",
        cells.len(),
        started.elapsed().as_secs_f64() / 60.0,
        plan.out.join("table.md").display()
    );
    Ok(())
}

fn print_plan(plan: &TablePlan) -> anyhow::Result<()> {
    let state = pact::experiment::TableState::open(plan)?;
    let jobs = plan.train_jobs();
    println!(
        "experiment table → {}: {} tasks × {} dims × {} archs = {} models, {} cells ({} demos/task, {} trials/cell)",
        plan.out.display(),
        plan.tasks.len(),
        plan.dims.len(),
        plan.archs.len(),
        jobs.len(),
        jobs.len() * plan.te.settings().len(),
        plan.demos,
        plan.trials
    );
    for (i, (d, s)) in plan.dims.iter().zip(&plan.train_steps).enumerate() {
        let lr = plan.lr_at(i);
        println!(
            "  dim {d:>3}: {s} training steps, batch {}, lr {lr:e}",
            plan.batch
        );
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

/// `train feeding PACT dim 32 (800 steps)` → `train feeding PACT dim 32`: the key under which
/// a unit's progress is shown.
fn unit_key(what: &str) -> String {
    what.split(" (").next().unwrap_or(what).to_string()
}

fn clock(secs: u64) -> String {
    format!("{:02}:{:02}:{:02}", secs / 3600, secs / 60 % 60, secs % 60)
}
