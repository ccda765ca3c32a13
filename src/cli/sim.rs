//! `pact sim`: run one scripted (expert) episode on the simulated bench, headless, print a
//! summary (one JSON line with `--json`) and optionally save both cameras as PNG frames.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};

use pact::control::bench::expert::{builtin_session, run_expert_episode, EpisodeReport};
use pact::robot::sim::TaskKind;
use pact::session::Session;

/// Arguments of `pact sim`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Task to run: feeding, wiping or fetching (default: the session's task).
    #[arg(long)]
    pub task: Option<TaskKind>,
    /// Scene seed (default: the session's seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Let the scripted demonstrator drive the arm (the only headless driver of `pact sim`;
    /// policies run through `pact eval`).
    #[arg(long)]
    pub expert: bool,
    /// Print the result as one JSON line.
    #[arg(long)]
    pub json: bool,
    /// Save every camera as PNG into this directory.
    #[arg(long, value_name = "DIR")]
    pub frames: Option<PathBuf>,
    /// With --frames: save every K-th control step.
    #[arg(long, value_name = "K", default_value_t = 1)]
    pub every: usize,
}

pub fn run(args: Args, session: Option<PathBuf>) -> anyhow::Result<()> {
    if !args.expert {
        bail!("nothing would drive the arm: pass --expert to run the scripted demonstrator (policies run with `pact eval`)");
    }
    if args.every == 0 {
        bail!("--every must be at least 1");
    }
    let session = match &session {
        Some(p) => Session::load(p)?,
        None => builtin_session(args.task.unwrap_or(TaskKind::Feeding)),
    };
    let Some(sim) = &session.sim else {
        bail!(
            "{}: `pact sim` needs a simulated session (backend = \"sim\" with a [sim] section)",
            session.source.display()
        );
    };
    let task = args.task.unwrap_or(sim.task);
    let seed = args.seed.unwrap_or(sim.seed);
    if let Some(dir) = &args.frames {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the frames directory {}", dir.display()))?;
    }
    let every = args.every;
    let frames = args.frames.clone();
    let report = run_expert_episode(&session, task, seed, |step, bench| -> anyhow::Result<()> {
        if let Some(dir) = &frames {
            if step % every == 0 {
                for cam in bench.cameras.iter_mut() {
                    if let Some(f) = cam.latest() {
                        save_png(dir, task, seed, cam.name(), step, &f)?;
                    }
                }
            }
        }
        Ok(())
    })??;
    print_report(&report, args.json)?;
    Ok(())
}

fn save_png(
    dir: &Path,
    task: TaskKind,
    seed: u64,
    cam: &str,
    step: usize,
    f: &pact::camera::Frame,
) -> anyhow::Result<()> {
    let path = dir.join(format!("{}_{seed}_{cam}_{step:05}.png", task.name()));
    image::save_buffer(
        &path,
        &f.rgb,
        f.width,
        f.height,
        image::ExtendedColorType::Rgb8,
    )
    .with_context(|| format!("cannot write {}", path.display()))
}

fn print_report(r: &EpisodeReport, json: bool) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string(r)?);
    } else {
        println!(
            "{} seed {}: {} after {} steps ({:.1} s simulated), stages: {}; {:.0} steps/s",
            r.task,
            r.seed,
            if r.success { "success" } else { "FAILED" },
            r.steps,
            r.sim_time_s,
            if r.stages_reached.is_empty() {
                "none".to_string()
            } else {
                r.stages_reached.join(" → ")
            },
            r.steps_per_s
        );
    }
    Ok(())
}
