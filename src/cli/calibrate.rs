//! `pact calibrate` (being built).

/// Arguments of `pact calibrate`.
#[derive(clap::Args, Debug)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`pact calibrate` is not available in this build yet")
}
