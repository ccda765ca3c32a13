//! The `pact` binary from integration tests: run it to completion, and the short unpaced sim
//! session the CLI tests record and train on.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// `pact train` flags of the tiny model the CLI tests train (two 48×64 cameras, one encoder
/// layer, chunk 5, batch 2), for `[&[...], TINY_MODEL, &[...]].concat()`.
pub const TINY_MODEL: &[&str] = &[
    "--batch",
    "2",
    "--chunk",
    "5",
    "--encoder-layers",
    "1",
    "--image-size",
    "48x64",
];

/// Run `pact` with `args` to completion.
pub fn pact(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_pact"))
        .args(args)
        .output()
        .expect("pact runs")
}

/// `sessions/sim-feeding.toml` unpaced with 2 s episodes, written to `dir/session.toml`.
pub fn short_sim_session(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/sessions/sim-feeding.toml"
    ))
    .unwrap()
    .replace("realtime = true", "realtime = false")
    .replace("episode_time_s = 30.0", "episode_time_s = 2.0");
    let path = dir.join("session.toml");
    std::fs::write(&path, text).unwrap();
    path
}
