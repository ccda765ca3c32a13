//! `pact dataset info DIR [--json]`, `pact dataset validate DIR`, `pact dataset repair DIR`
//! and `pact dataset delete DIR EPISODE`: inspect LeRobotDataset v3.0 directories (ours or
//! LeRobot's), bring one back to its intact episodes after a crash, delete one episode (the
//! later ones are renumbered). `info` checks what it reports (files, footers, totals), lists
//! the episodes tagged as failed demonstrations, and exits non-zero when the metadata does
//! not match the files.

use std::path::PathBuf;

use anyhow::Context;
use serde_json::json;

use pact::dataset::check::{check_counted, Problem};
use pact::dataset::episodes::sorted_nested;
use pact::dataset::{validate, writer, DatasetReader};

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
        /// Also load every episode through pact's reader (all rows, images decoded), as
        /// training does.
        #[arg(long)]
        read: bool,
    },
    /// Check every rule LeRobot 0.4.4 relies on; exits non-zero on any violation.
    Validate {
        /// Dataset root.
        dir: PathBuf,
    },
    /// Remove what a killed recording left and roll meta/info.json back to the episodes whose
    /// files are intact (and finish an interrupted `delete`); prints what was kept and dropped.
    Repair {
        /// Dataset root.
        dir: PathBuf,
    },
    /// Delete one episode; the later episodes move down by one (LeRobot needs 0..N-1).
    Delete {
        /// Dataset root.
        dir: PathBuf,
        /// Index of the episode to delete.
        episode: u64,
    },
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        DatasetCmd::Info { dir, json, read } => info(dir, json, read),
        DatasetCmd::Validate { dir } => check(dir),
        DatasetCmd::Repair { dir } => repair(dir),
        DatasetCmd::Delete { dir, episode } => {
            let d = pact::dataset::delete::delete_episode(&dir, episode)
                .with_context(|| format!("cannot delete episode {episode} of {}", dir.display()))?;
            println!("{}: {d}", dir.display());
            Ok(())
        }
    }
}

fn repair(dir: PathBuf) -> anyhow::Result<()> {
    let report =
        writer::repair(&dir).with_context(|| format!("cannot repair {}", dir.display()))?;
    println!("{report}");
    Ok(())
}

/// What `info` verifies before it reports: the metadata against the files, footers only.
const CHECKED: &str = "metadata, that every counted data/video file exists, parquet footers and row counts, totals (`pact dataset validate` reads every row)";

fn problems(r: &DatasetReader) -> Vec<Problem> {
    let root = r.root();
    let info = r.info();
    let mut out = check_counted(root, info, r.episodes());
    if r.tasks().len() as u64 != info.total_tasks {
        out.push(Problem {
            path: root.join("meta/info.json"),
            message: format!(
                "total_tasks is {} but meta/tasks.parquet has {}",
                info.total_tasks,
                r.tasks().len()
            ),
        });
    }
    let used: std::collections::BTreeSet<PathBuf> = r
        .episodes()
        .iter()
        .map(|e| info.data_file(root, e.data_chunk, e.data_file))
        .collect();
    for f in sorted_nested(&root.join("data"), "parquet").unwrap_or_default() {
        if !used.contains(&f) {
            out.push(Problem {
                path: f,
                message: "no episode points to this file (LeRobot would load its rows too)".into(),
            });
        }
    }
    if info.total_episodes == 0 {
        out.push(Problem {
            path: root.join("meta/info.json"),
            message: "no episodes: LeRobot cannot load an empty dataset".into(),
        });
    }
    out
}

fn fail_on(dir: &std::path::Path, p: &[Problem]) -> anyhow::Result<()> {
    if p.is_empty() {
        return Ok(());
    }
    for x in p {
        eprintln!("problem: {x}");
    }
    anyhow::bail!(
        "{}: {} problem(s): the metadata does not match the files; `pact dataset repair {}` \
         keeps the intact episodes, `pact dataset validate` lists every rule",
        dir.display(),
        p.len(),
        dir.display()
    )
}

/// Load every episode; one problem per episode that does not load or has the wrong length.
fn read_all(r: &DatasetReader) -> (usize, Vec<Problem>) {
    let mut frames = 0;
    let mut out = Vec::new();
    for k in 0..r.num_episodes() {
        match r.load_episode(k) {
            Ok(e) if Some(e.len()) == r.episode_len(k) => frames += e.len(),
            Ok(e) => out.push(Problem {
                path: r.root().join("data"),
                message: format!(
                    "episode {k} loads {} frames, meta/episodes says {}",
                    e.len(),
                    r.episode_len(k).unwrap_or(0)
                ),
            }),
            Err(e) => out.push(Problem {
                path: r.root().to_path_buf(),
                message: format!("episode {k} does not load: {e}"),
            }),
        }
    }
    (frames, out)
}

fn info(dir: PathBuf, as_json: bool, read: bool) -> anyhow::Result<()> {
    let r = DatasetReader::open(&dir)
        .with_context(|| format!("cannot open dataset {}", dir.display()))?;
    let i = r.info();
    let mut found = problems(&r);
    let read_frames = read.then(|| {
        let (n, mut p) = read_all(&r);
        found.append(&mut p);
        n
    });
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
            "failed_episodes": r.failed_episodes(),
            "checked": CHECKED,
            "frames_read": read_frames,
            "problems": found.iter().map(|p| p.to_string()).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return fail_on(&dir, &found);
    }
    println!("dataset   {}", dir.display());
    println!(
        "format    LeRobotDataset {} (robot {})",
        i.codebase_version,
        i.robot_type.as_deref().unwrap_or("unknown")
    );
    println!("episodes  {}", r.num_episodes());
    let failed = r.failed_episodes();
    if !failed.is_empty() {
        println!(
            "failed    {} tagged failed demonstration(s): episodes {} (info.json failed_episodes; `pact train` skips them)",
            failed.len(),
            failed.iter().map(|k| k.to_string()).collect::<Vec<_>>().join(", ")
        );
    }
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
    println!("checked   {CHECKED}");
    if let Some(n) = read_frames {
        println!(
            "read      {n} frames of {} episodes through pact's reader",
            r.num_episodes()
        );
    }
    fail_on(&dir, &found)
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
