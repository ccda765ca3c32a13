//! `pact` with no subcommand: the operator console. Loads the session (default
//! `sessions/sim-feeding.toml`, or a built-in copy of it on a fresh machine), the theme and the
//! keymap, builds the bench, spawns the control loop and runs the console on this terminal.
//! Checkpoints are looked for as `pact models` does (the session's `[policy] search`, then
//! `--models DIR`). Where the session writes is shown on its screens and printed at quit:
//! recordings in `[dataset] root`, scored trials beside it ([`trials_path`]).

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context;

use pact::control::wiring::session_options;
use pact::control::Command;
use pact::session::Session;
use pact::ui::run::{run_console, ConsoleLink};
use pact::ui::{App, Keymap, Theme};

/// The session opened when none is given.
pub const DEFAULT_SESSION: &str = "sessions/sim-feeding.toml";
/// Built-in copy of the default session, used when the file is absent.
const BUILTIN_SESSION: &str = include_str!("../../sessions/sim-feeding.toml");

/// Load `path`, or the default session file, or the built-in copy of it.
pub fn load_session(path: Option<PathBuf>) -> anyhow::Result<Session> {
    match path {
        Some(p) => Session::load(&p).map_err(anyhow::Error::new),
        None => {
            let p = Path::new(DEFAULT_SESSION);
            if p.exists() {
                Session::load(p).map_err(anyhow::Error::new)
            } else {
                Session::parse(
                    BUILTIN_SESSION,
                    Path::new("<built-in sessions/sim-feeding.toml>"),
                )
                .map_err(anyhow::Error::new)
            }
        }
    }
}

/// A path named in the session, relative to the session file's directory.
fn relative_to_session(session: &Session, p: &Path) -> PathBuf {
    if p.is_absolute() || p.exists() {
        return p.to_path_buf();
    }
    match session.source.parent() {
        Some(dir) if session.source.exists() => dir.join(p),
        _ => p.to_path_buf(),
    }
}

/// The theme named by `[ui] theme` (built-in name or file), default "default".
pub fn load_theme(session: &Session) -> anyhow::Result<Theme> {
    let spec = session.ui.theme.as_deref().unwrap_or("default");
    let resolved = if pact::ui::theme::BUILTIN_THEMES
        .iter()
        .any(|(n, _)| *n == spec)
    {
        spec.to_string()
    } else {
        relative_to_session(session, Path::new(spec))
            .display()
            .to_string()
    };
    Theme::load(&resolved).with_context(|| {
        format!(
            "{}: key `ui.theme`: fix the theme or remove the key to use the default",
            session.source.display()
        )
    })
}

/// The default keymap with the `[ui] keymap` file applied.
pub fn load_keymap(session: &Session) -> anyhow::Result<Keymap> {
    match &session.ui.keymap {
        None => Ok(Keymap::defaults()),
        Some(p) => {
            let path = relative_to_session(session, p);
            Keymap::load_with_overrides(&path).with_context(|| {
                format!(
                    "{}: key `ui.keymap`: fix the keymap file or remove the key to use the defaults",
                    session.source.display()
                )
            })
        }
    }
}

/// Where the console's scored trials go: the session's rule
/// ([`pact::control::trials::session_trials_path`]), and beside the default session file for
/// the built-in bench, which has neither recordings nor a file.
pub fn trials_path(session: &Session) -> PathBuf {
    pact::control::trials::session_trials_path(session)
        .unwrap_or_else(|| pact::control::trials::trials_path_for(Path::new(DEFAULT_SESSION)))
}

/// What the session wrote, for the terminal after the console closes.
fn outputs_summary(session: &Session, trials: &Path, last: &pact::control::Snapshot) -> String {
    let mut out = Vec::new();
    if let Some(d) = &session.dataset {
        out.push(format!(
            "recordings: {} ({} episodes, {} frames)",
            d.root.display(),
            last.episode.dataset_episodes,
            last.episode.dataset_frames
        ));
    }
    let scored = if trials.is_file() {
        "scored trials"
    } else {
        "scored trials (none yet)"
    };
    out.push(format!("{scored}: {}", trials.display()));
    // Logs written before the trials log moved beside the recordings are not read any more.
    let legacy = pact::control::trials::trials_path_for(&session.source);
    if legacy != trials && legacy.is_file() {
        out.push(format!(
            "older scores (not read; the log is now beside the recordings): {}",
            legacy.display()
        ));
    }
    out.join("\n")
}

pub fn run(session: Option<PathBuf>, models: Vec<PathBuf>) -> anyhow::Result<()> {
    let mut session = load_session(session)?;
    session.policy.search = super::models::search_roots(&session, &models)
        .into_iter()
        .map(|(p, _)| p)
        .collect();
    let theme = load_theme(&session)?;
    let keymap = load_keymap(&session)?;
    if !std::io::stdout().is_terminal() {
        anyhow::bail!(
            "the console needs an interactive terminal (stdout is not a tty); run it in a terminal, or use the headless subcommands (`pact --help`)"
        );
    }
    let mut bench = pact::control::bench::build_bench(&session)?;
    // The sim's operator demonstrates back to back while nobody records (teleop, idle).
    if let Some(o) = bench.oracle.as_mut() {
        o.demonstrate_continuously();
    }
    let mut opts = session_options(&session)
        .with_context(|| format!("{}: wiring the session", session.source.display()))?;
    let trials = trials_path(&session);
    opts.trials_path = Some(trials.clone());
    let handle = pact::control::spawn_with(bench, session.clone(), opts)
        .with_context(|| format!("{}: starting the control loop", session.source.display()))?;
    let link = ConsoleLink {
        snapshots: handle.snapshots.clone(),
        commands: handle.commands.clone(),
    };
    let commands = handle.commands.clone();
    let first = link.snapshots.borrow().clone();
    let mut app = App::new(Arc::clone(&first), keymap);
    app.camera_names = session.cameras.iter().map(|c| c.name.clone()).collect();
    app.model_search = session.policy.search.clone();
    app.dataset_root = session.dataset.as_ref().map(|d| d.root.clone());
    app.trials_path = Some(trials.clone());
    let snapshots = handle.snapshots.clone();
    let result = run_console(link, app, &theme);
    // The loop parks (or stays e-stopped) and ends on Shutdown; wait for it.
    let _ = commands.send(Command::Shutdown);
    let joined = handle.join();
    let last = snapshots.borrow().clone();
    println!("{}", outputs_summary(&session, &trials, &last));
    result.context("console")?;
    joined.context("control loop")?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_session_parses_and_is_the_feeding_sim() {
        let s = Session::parse(BUILTIN_SESSION, Path::new("builtin")).unwrap();
        assert_eq!(s.session.name, "sim-feeding");
        assert_eq!(s.cameras.len(), 2);
        load_theme(&s).unwrap();
        load_keymap(&s).unwrap();
    }

    #[test]
    fn bad_theme_in_session_names_the_session_key() {
        let mut s = Session::parse(BUILTIN_SESSION, Path::new("mine.toml")).unwrap();
        s.ui.theme = Some("neon".into());
        let e = format!("{:#}", load_theme(&s).unwrap_err());
        assert!(
            e.contains("mine.toml: key `ui.theme`") && e.contains("neon"),
            "{e}"
        );
    }
}
