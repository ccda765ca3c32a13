//! `pact emulate` (being built).

/// Arguments of `pact emulate`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pact emulate` is not available in this build yet")
}
