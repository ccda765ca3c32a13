//! `pact dataset` (being built).

/// Arguments of `pact dataset`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pact dataset` is not available in this build yet")
}
