//! `pact dataset info DIR [--json]` and `pact dataset validate DIR`: inspect LeRobotDataset
//! v3.0 directories (ours or LeRobot's).

use std::path::PathBuf;

use anyhow::Context;
use serde_json::json;

use pact::dataset::{validate, DatasetReader};

/// Arguments of `pact dataset`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub command: DatasetCmd,
}

#[derive(clap::Subcommand, Debug)]
pub enum DatasetCmd {
    /// Episodes, frames, fps, features with shapes, tasks and duration.
    Info {
        /// Dataset root (the directory holding meta/info.json).
        dir: PathBuf,
        /// Print machine-readable JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Check every rule LeRobot 0.4.4 relies on; exits non-zero on any violation.
    Validate {
        /// Dataset root.
        dir: PathBuf,
    },
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        DatasetCmd::Info { dir, json } => info(dir, json),
        DatasetCmd::Validate { dir } => check(dir),
    }
}

fn info(dir: PathBuf, as_json: bool) -> anyhow::Result<()> {
    let r = DatasetReader::open(&dir)
        .with_context(|| format!("cannot open dataset {}", dir.display()))?;
    let i = r.info();
    if as_json {
        let features: Vec<_> = r
            .features()
            .iter()
            .map(|(n, f)| json!({"name": n, "dtype": f.dtype, "shape": f.shape, "names": f.names}))
            .collect();
        let out = json!({
            "root": dir.display().to_string(),
            "codebase_version": i.codebase_version,
            "robot_type": i.robot_type,
            "episodes": r.num_episodes(),
            "frames": r.num_frames(),
            "fps": r.fps(),
            "duration_s": r.duration_s(),
            "tasks": r.tasks(),
            "features": features,
            "episode_lengths": (0..r.num_episodes()).filter_map(|k| r.episode_len(k)).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!("dataset   {}", dir.display());
    println!(
        "format    LeRobotDataset {} (robot {})",
        i.codebase_version,
        i.robot_type.as_deref().unwrap_or("unknown")
    );
    println!("episodes  {}", r.num_episodes());
    println!("frames    {}", r.num_frames());
    println!("fps       {}", r.fps());
    let d = r.duration_s();
    println!(
        "duration  {:.1} s ({}m{:02}s)",
        d,
        (d / 60.0) as u64,
        (d % 60.0) as u64
    );
    println!("tasks     {}", r.tasks().len());
    for (k, t) in r.tasks().iter().enumerate() {
        println!("  [{k}] {t}");
    }
    println!("features  {}", r.features().len());
    for (n, f) in r.features() {
        let shape: Vec<String> = f.shape.iter().map(|s| s.to_string()).collect();
        println!("  {n:<28} {:<8} [{}]", f.dtype, shape.join(", "));
    }
    Ok(())
}

fn check(dir: PathBuf) -> anyhow::Result<()> {
    let v = validate(&dir);
    if v.is_empty() {
        println!("{}: valid LeRobotDataset v3.0", dir.display());
        return Ok(());
    }
    for x in &v {
        println!("{}/{x}", dir.display());
    }
    anyhow::bail!("{}: {} violation(s)", dir.display(), v.len())
}
