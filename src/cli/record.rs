//! `pact record` (being built).

use std::path::PathBuf;

/// Arguments of `pact record`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args, _session: Option<PathBuf>) -> anyhow::Result<()> {
    anyhow::bail!("`pact record` is not available in this build yet")
}
