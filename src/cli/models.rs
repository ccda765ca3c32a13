//! `pact models`: list checkpoint directories with what model selection needs. One rule for
//! where models are looked for, here and in the console's Models screen: the session's
//! `[policy] search`, then every `--models DIR` ([`search_roots`]).

use std::path::PathBuf;

use pact::policy::registry::list_checkpoints;
use pact::session::Session;

/// Arguments of `pact models`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Print one JSON array instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also search this directory, repeatable (after the session's `[policy] search`, as the
    /// console's `--models` does).
    #[arg(long = "models", visible_alias = "root", value_name = "DIR")]
    pub roots: Vec<PathBuf>,
}

/// Where checkpoints are looked for: the session's `[policy] search`, then each `extra`
/// directory not already in it. Returns the directories and, per directory, where it came
/// from ("<session> [policy] search" or "--models").
pub fn search_roots(session: &Session, extra: &[PathBuf]) -> Vec<(PathBuf, String)> {
    let from_session = format!("{} [policy] search", session.source.display());
    let mut out: Vec<(PathBuf, String)> = session
        .policy
        .search
        .iter()
        .map(|p| (p.clone(), from_session.clone()))
        .collect();
    for p in extra {
        if !out.iter().any(|(q, _)| q == p) {
            out.push((p.clone(), "--models".to_string()));
        }
    }
    out
}

/// "zoo (s.toml [policy] search), other (--models)", or why nothing was searched.
pub fn describe_roots(roots: &[(PathBuf, String)], session: &Session) -> String {
    if roots.is_empty() {
        return format!(
            "nothing: {} has an empty [policy] search (pass --models DIR)",
            session.source.display()
        );
    }
    roots
        .iter()
        .map(|(p, from)| format!("{} ({from})", p.display()))
        .collect::<Vec<_>>()
        .join(", ")
}

pub fn run(args: Args, session: Option<PathBuf>) -> anyhow::Result<()> {
    let s = super::console::load_session(session)?;
    let found = search_roots(&s, &args.roots);
    let roots: Vec<PathBuf> = found.iter().map(|(p, _)| p.clone()).collect();
    let list = list_checkpoints(&roots);
    if args.json {
        println!("{}", serde_json::to_string(&list)?);
        return Ok(());
    }
    let searched = describe_roots(&found, &s);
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
