//! `pact models` (being built).

/// Arguments of `pact models`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pact models` is not available in this build yet")
}
