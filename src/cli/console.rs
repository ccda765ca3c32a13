//! `pact` with no subcommand: the operator console (being built).

use std::path::PathBuf;

pub fn run(_session: Option<PathBuf>) -> anyhow::Result<()> {
    anyhow::bail!("the console is not available in this build yet")
}
