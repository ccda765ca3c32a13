//! `pact ports` (being built).

/// Arguments of `pact ports`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pact ports` is not available in this build yet")
}
