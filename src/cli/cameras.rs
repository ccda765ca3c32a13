//! `pact cameras` (being built).

/// Arguments of `pact cameras`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pact cameras` is not available in this build yet")
}
