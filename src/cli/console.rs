//! `pact` with no subcommand: the operator console. Loads the session (default
//! `sessions/sim-feeding.toml`, or a built-in copy of it on a fresh machine), the theme and the
//! keymap, builds the bench, spawns the control loop and runs the console on this terminal.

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

pub fn run(session: Option<PathBuf>) -> anyhow::Result<()> {
    let session = load_session(session)?;
    let theme = load_theme(&session)?;
    let keymap = load_keymap(&session)?;
    if !std::io::stdout().is_terminal() {
        anyhow::bail!(
            "the console needs an interactive terminal (stdout is not a tty); run it in a terminal, or use the headless subcommands (`pact --help`)"
        );
    }
    let bench = pact::robot::build_bench(&session)?;
    let mut opts = session_options(&session)
        .with_context(|| format!("{}: wiring the session", session.source.display()))?;
    if !session.source.is_file() {
        // The built-in session: keep the trial log where the session file would be.
        opts.trials_path = Some(pact::control::trials::trials_path_for(Path::new(
            DEFAULT_SESSION,
        )));
    }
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
    let result = run_console(link, app, &theme);
    // The loop parks (or stays e-stopped) and ends on Shutdown; wait for it.
    let _ = commands.send(Command::Shutdown);
    let joined = handle.join();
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
