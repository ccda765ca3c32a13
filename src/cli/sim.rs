//! `pact sim` (being built).

/// Arguments of `pact sim`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pact sim` is not available in this build yet")
}
