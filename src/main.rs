//! The `pact` binary: the console by default, and headless subcommands. Errors are reported
//! here (anyhow) with the file and the fix, and a non-zero exit.

mod cli;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use mimalloc::MiMalloc;

#[global_allocator]
static GLOBAL: MiMalloc = MiMalloc;

/// Operator console for low-cost imitation-learning robot arms.
#[derive(Parser, Debug)]
#[command(name = "pact", version, about, long_about = None)]
struct Cli {
    /// Session profile for the console (default: sessions/sim-feeding.toml, or the built-in
    /// simulated feeding bench when that file is absent).
    #[arg(long, global = true)]
    session: Option<PathBuf>,
    /// Also look for checkpoints in DIR, repeatable (after the session's `[policy] search`;
    /// the console's Models screen and `pact models` use the same rule).
    #[arg(long = "models", value_name = "DIR")]
    models: Vec<PathBuf>,
    #[command(subcommand)]
    command: Option<Cmd>,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Run scripted episodes on the simulated bench, headless.
    Sim(cli::sim::Args),
    /// Record demonstrations into a LeRobotDataset v3.0.
    Record(cli::record::Args),
    /// Replay a recorded episode on the follower.
    Replay(cli::replay::Args),
    /// Inspect and validate datasets.
    Dataset(cli::dataset::Args),
    /// Train an ACT or PACT policy on a dataset.
    Train(cli::train::Args),
    /// Policy inference and speed benchmarks.
    Policy(cli::policy::Args),
    /// List trained checkpoints.
    Models(cli::models::Args),
    /// Evaluate a policy on the simulated bench.
    Eval(cli::eval::Args),
    /// Saliency maps of a policy on a recorded episode (image heatmaps, phase gradient).
    Saliency(cli::saliency::Args),
    /// Experiments: the paper's accuracy table in the simulator, and success vs training steps.
    Experiment(cli::experiment::Args),
    /// Calibrate a real arm (LeRobot calibration files).
    Calibrate(cli::calibrate::Args),
    /// List serial ports and the arms on them.
    Ports(cli::ports::Args),
    /// Emulate a servo bus on a pseudo-terminal.
    Emulate(cli::emulate::Args),
    /// List cameras and measure their frame rate.
    Cameras(cli::cameras::Args),
}

/// Exit status of a command whose output pipe closed early (`pact … | head`): 128 + SIGPIPE,
/// what a shell reports for a tool that the closed pipe stopped.
const CLOSED_PIPE_EXIT: u8 = 141;

/// True for the panic `println!` / `eprintln!` raise when the reader of stdout or stderr
/// has gone away (Rust ignores SIGPIPE, so the write fails with EPIPE instead).
fn is_closed_pipe_panic(message: Option<&str>) -> bool {
    message.is_some_and(|m| {
        m.starts_with("failed printing to std")
            && (m.contains("Broken pipe") || m.contains("os error 32"))
    })
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> Option<&str> {
    payload
        .downcast_ref::<String>()
        .map(String::as_str)
        .or_else(|| payload.downcast_ref::<&str>().copied())
}

/// True when an error came from writing to a closed pipe.
fn is_closed_pipe_error(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

fn main() -> ExitCode {
    pact::alloc::tune();
    pact::threads::tune();
    // The one panic hook: it e-stops a running console's loop and restores its terminal
    // first. A closed output pipe ends the command quietly. SIGPIPE stays ignored (so an
    // ffmpeg child that exits is an error to report, not a silent kill), the print panic
    // unwinds as any panic does — drop guards cut servo torque on the way — and is neither
    // reported nor turned into exit 101 here.
    pact::control::guard::install_panic_hook(|info| {
        is_closed_pipe_panic(panic_message(info.payload()))
    });
    let args = Cli::parse();
    // The console reports a signal itself; a headless command that a signal stopped exits
    // 128 + signal (what a shell reports) with a line saying what was kept.
    let kept_on_signal = args.command.as_ref().map(kept_on_signal);
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(args)));
    let interrupted =
        kept_on_signal.and_then(|k| pact::control::signals::received().map(|sig| (sig, k)));
    match result {
        Ok(Err(e)) if is_closed_pipe_error(&e) => ExitCode::from(CLOSED_PIPE_EXIT),
        Ok(r) if interrupted.is_some() => {
            let (sig, kept) = interrupted.unwrap_or((0, ""));
            match r {
                // A command that reports the interruption itself says what it kept.
                Err(e) if error_text(&e).contains("interrupted by") => {
                    eprintln!("error: {}", error_text(&e))
                }
                Err(e) => eprintln!(
                    "error: {}\ninterrupted by {}: {kept}",
                    error_text(&e),
                    pact::control::signals::name(sig)
                ),
                Ok(()) => eprintln!(
                    "interrupted by {}: {kept}",
                    pact::control::signals::name(sig)
                ),
            }
            ExitCode::from((128 + sig).clamp(0, 255) as u8)
        }
        Ok(Ok(())) => ExitCode::SUCCESS,
        Ok(Err(e)) => {
            eprintln!("error: {}", error_text(&e));
            ExitCode::FAILURE
        }
        Err(payload) if is_closed_pipe_panic(panic_message(payload.as_ref())) => {
            ExitCode::from(CLOSED_PIPE_EXIT)
        }
        Err(payload) => std::panic::resume_unwind(payload),
    }
}

/// The error and its causes, `: `-joined as anyhow's `{:#}` does, but without a cause that
/// the message before it already quotes (an error that prints its source, e.g. the OS error
/// of a session file, would otherwise show it twice).
fn error_text(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let c = cause.to_string();
        if text.is_empty() {
            text = c;
        } else if !text.contains(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    text
}

/// What a headless command leaves behind when a signal stops it.
fn kept_on_signal(cmd: &Cmd) -> &'static str {
    match cmd {
        Cmd::Record(_) => {
            "recording stopped; the episodes finished before it are saved, the one in progress was dropped"
        }
        Cmd::Replay(_) => "replay stopped part-way (e-stopped)",
        Cmd::Train(_) => "training stopped",
        Cmd::Eval(_) => "evaluation stopped; the trials finished before it are in the rollout dataset",
        _ => "stopped",
    }
}

fn run(args: Cli) -> anyhow::Result<()> {
    if args.command.is_some() && !args.models.is_empty() {
        anyhow::bail!("`pact --models DIR` is for the console; for `pact models` put it after the subcommand (`pact models --models DIR`)");
    }
    match args.command {
        None => cli::console::run(args.session, args.models),
        Some(Cmd::Sim(a)) => cli::sim::run(a, args.session),
        Some(Cmd::Record(a)) => cli::record::run(a, args.session),
        Some(Cmd::Replay(a)) => cli::replay::run(a, args.session),
        Some(Cmd::Dataset(a)) => cli::dataset::run(a),
        Some(Cmd::Train(a)) => cli::train::run(a),
        Some(Cmd::Policy(a)) => cli::policy::run(a),
        Some(Cmd::Models(a)) => cli::models::run(a, args.session),
        Some(Cmd::Eval(a)) => cli::eval::run(a),
        Some(Cmd::Saliency(a)) => cli::saliency::run(a, args.session),
        Some(Cmd::Experiment(a)) => cli::experiment::run(a),
        Some(Cmd::Calibrate(a)) => cli::calibrate::run(a),
        Some(Cmd::Ports(a)) => cli::ports::run(a),
        Some(Cmd::Emulate(a)) => cli::emulate::run(a),
        Some(Cmd::Cameras(a)) => cli::cameras::run(a),
    }
}
