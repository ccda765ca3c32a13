//! `pact models`: list checkpoint directories with what model selection needs. It searches
//! where the console's Models screen does (the session's `[policy] search`) unless told.

use std::path::PathBuf;

use pact::policy::registry::list_checkpoints;

/// Arguments of `pact models`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Print one JSON array instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Directory to search, repeatable (default: the session's `[policy] search`, as the
    /// console's Models screen).
    #[arg(long = "models", visible_alias = "root", value_name = "DIR")]
    pub roots: Vec<PathBuf>,
}

pub fn run(args: Args, session: Option<PathBuf>) -> anyhow::Result<()> {
    let (roots, from) = if args.roots.is_empty() {
        let s = super::console::load_session(session)?;
        let from = format!("{} [policy] search", s.source.display());
        (s.policy.search, from)
    } else {
        (args.roots, "--models".to_string())
    };
    let list = list_checkpoints(&roots);
    if args.json {
        println!("{}", serde_json::to_string(&list)?);
        return Ok(());
    }
    let searched = if roots.is_empty() {
        format!("nothing: {from} is empty (pass --models DIR)")
    } else {
        format!(
            "{} ({from})",
            roots
                .iter()
                .map(|r| r.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    if list.is_empty() {
        println!(
            "no checkpoints found (train one with `pact train --out DIR`); searched {searched}"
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
    println!("searched {searched}");
    Ok(())
}
