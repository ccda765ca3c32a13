//! `pact record --session FILE --episodes N --root DIR`: record demonstrations headless into a
//! LeRobotDataset v3.0. In the sim the scripted demonstrator is the leader and the clock runs
//! unpaced (realtime off); an indicatif bar shows episodes and frames. Ctrl-C / SIGTERM
//! e-stop the arm first (the episode in progress is dropped), then exit.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};

use pact::control::snapshot::{ArmedMode, Command, SafetyState};
use pact::control::{signals, spawn_with, wiring, ControlOptions};
use pact::session::{BackendKind, Session};

/// Arguments of `pact record`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Episodes to record (default: the session's `episodes`).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Dataset directory (default: the session's `[dataset] root`).
    #[arg(long, value_name = "DIR")]
    pub root: Option<PathBuf>,
}

pub fn run(args: Args, session: Option<PathBuf>) -> anyhow::Result<()> {
    let path = session.unwrap_or_else(|| PathBuf::from("sessions/sim-feeding.toml"));
    let mut s = Session::load(&path)?;
    if let Some(n) = args.episodes {
        if n == 0 {
            bail!("--episodes must be at least 1");
        }
        s.session.episodes = n;
    }
    if s.session.backend != BackendKind::Sim {
        bail!(
            "{}: headless `pact record` drives the simulated bench (the demonstrator is the leader); record on hardware from the console",
            path.display()
        );
    }
    if let Some(sim) = s.sim.as_mut() {
        sim.realtime = false;
    }
    let bench = pact::robot::sim::build_bench(&s)?;
    let sink = wiring::open_sink(&s, args.root.as_deref(), true)
        .with_context(|| format!("opening the dataset for {}", path.display()))?;
    let opts = ControlOptions {
        sink: Some(Box::new(sink)),
        trials_path: None,
        ..Default::default()
    };
    let total = s.session.episodes;
    let handle = spawn_with(bench, s.clone(), opts)?;
    let _signals = signals::install_signal_estop(handle.commands.clone(), |_| {})?;
    let mut rx = handle.snapshots.clone();
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} episodes  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    handle.commands.send(Command::Arm(ArmedMode::Record))?;
    let mut armed = false;
    let mut outcome: anyhow::Result<()> = Ok(());
    loop {
        if rx.has_changed().is_err() {
            break; // the loop ended
        }
        let snap = rx.borrow_and_update().clone();
        bar.set_position(snap.episode.successes as u64);
        bar.set_message(format!(
            "frame {} · dataset {} episodes / {} frames",
            snap.episode.frame, snap.episode.dataset_episodes, snap.episode.dataset_frames
        ));
        match &snap.safety {
            SafetyState::Armed(_) | SafetyState::Parking => armed = true,
            SafetyState::EStopped { reason, .. } => {
                outcome = Err(anyhow::anyhow!(
                    "e-stopped: {reason}; the episode in progress was dropped"
                ));
                let _ = handle.commands.send(Command::Shutdown);
                break;
            }
            SafetyState::Disarmed if !armed && !snap.preflight_failures.is_empty() => {
                outcome = Err(anyhow::anyhow!(
                    "refused to arm:\n  {}",
                    snap.preflight_failures.join("\n  ")
                ));
                let _ = handle.commands.send(Command::Shutdown);
                break;
            }
            SafetyState::Disarmed if armed => {
                let _ = handle.commands.send(Command::Shutdown);
                break;
            }
            _ => {}
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    handle.join()?;
    bar.finish();
    let snap = rx.borrow().clone();
    for e in snap
        .events
        .iter()
        .filter(|e| e.level != pact::control::snapshot::Level::Info)
    {
        eprintln!("{}", e.message);
    }
    outcome?;
    println!(
        "recorded into {}: the dataset now has {} episodes, {} frames",
        args.root
            .or_else(|| s.dataset.as_ref().map(|d| d.root.clone()))
            .unwrap_or_default()
            .display(),
        snap.episode.dataset_episodes,
        snap.episode.dataset_frames
    );
    Ok(())
}
