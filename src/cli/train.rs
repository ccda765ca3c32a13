//! `pact train` (being built).

/// Arguments of `pact train`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pact train` is not available in this build yet")
}
