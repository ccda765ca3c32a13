//! `pact policy` (being built).

/// Arguments of `pact policy`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pact policy` is not available in this build yet")
}
