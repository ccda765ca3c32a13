//! `pact replay` (being built).

use std::path::PathBuf;

/// Arguments of `pact replay`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args, _session: Option<PathBuf>) -> anyhow::Result<()> {
    anyhow::bail!("`pact replay` is not available in this build yet")
}
