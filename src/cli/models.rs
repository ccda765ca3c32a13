//! `pact models`: list checkpoint directories with what model selection needs.

use std::path::PathBuf;

use pact::policy::registry::list_checkpoints;

/// Arguments of `pact models`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Print one JSON array instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Directories to search (default: ./models, ./outputs and ./checkpoints).
    #[arg(long = "root")]
    pub roots: Vec<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let roots = if args.roots.is_empty() {
        vec![
            PathBuf::from("models"),
            PathBuf::from("outputs"),
            PathBuf::from("checkpoints"),
        ]
    } else {
        args.roots
    };
    let list = list_checkpoints(&roots);
    if args.json {
        println!("{}", serde_json::to_string(&list)?);
        return Ok(());
    }
    if list.is_empty() {
        println!(
            "no checkpoints under {} (train one with `pact train --out DIR`)",
            roots
                .iter()
                .map(|r| r.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
        return Ok(());
    }
    println!(
        "{:<5} {:>4} {:>10} {:<8} {:>7} {:>9} {:>6} {:<20} path",
        "arch", "dim", "params", "backbone", "steps", "val_loss", "trials", "created"
    );
    for m in list {
        println!(
            "{:<5} {:>4} {:>10} {:<8} {:>7} {:>9} {:>6} {:<20} {}{}",
            m.arch,
            m.dim,
            m.num_parameters,
            m.backbone,
            m.steps,
            m.val_loss
                .map(|v| format!("{v:.4}"))
                .unwrap_or_else(|| "-".into()),
            m.trial_scores.len(),
            m.created,
            m.path.display(),
            m.problem.map(|p| format!("  ({p})")).unwrap_or_default()
        );
    }
    Ok(())
}
