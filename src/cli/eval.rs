//! `pact eval` (being built).

/// Arguments of `pact eval`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pact eval` is not available in this build yet")
}
