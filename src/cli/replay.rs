//! `pact replay --root DIR --episode K [--session FILE]`: drive the follower through a
//! recorded episode's actions at the recorded fps, through the same clamps as teleop, then
//! park. The bench comes from the session (the simulated one by default).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};

use pact::control::modes::replay::EpisodeSource;
use pact::control::snapshot::{ArmedMode, Command, SafetyState};
use pact::control::wiring::DatasetEpisodes;
use pact::control::{signals, spawn_with, ControlOptions};
use pact::robot::config::BackendKind;
use pact::session::Session;

/// Arguments of `pact replay`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Dataset directory.
    #[arg(long, value_name = "DIR")]
    pub root: PathBuf,
    /// Episode index to replay.
    #[arg(long)]
    pub episode: usize,
}

pub fn run(args: Args, session: Option<PathBuf>) -> anyhow::Result<()> {
    let path = session.unwrap_or_else(|| PathBuf::from("sessions/sim-feeding.toml"));
    let s = Session::load(&path)?;
    if s.session.backend != BackendKind::Sim {
        bail!(
            "{}: this build replays on the simulated bench only; real arms replay from the console",
            path.display()
        );
    }
    let mut src = DatasetEpisodes::open(&args.root)
        .with_context(|| format!("opening {}", args.root.display()))?;
    let n = src.reader().num_episodes();
    if args.episode >= n {
        bail!(
            "{}: no episode {}; the dataset has {n} (0..{})",
            args.root.display(),
            args.episode,
            n.saturating_sub(1)
        );
    }
    // Read the episode before anything moves: a damaged data file is reported with its
    // path and what is wrong with it, not as a refusal to arm.
    let frames = match src.load(args.episode) {
        Ok(_) => src
            .episodes()
            .iter()
            .find(|(i, _)| *i == args.episode)
            .map_or(0, |(_, len)| *len),
        Err(e) => bail!(
            "cannot replay episode {} of {}: {e}",
            args.episode,
            args.root.display()
        ),
    };
    let bench = pact::control::bench::sim::build_sim_bench(&s)?;
    let opts = ControlOptions {
        replay: Some(Box::new(src)),
        ..Default::default()
    };
    let handle = spawn_with(bench, s, opts)?;
    let _signals = signals::install_signal_estop(handle.commands.clone(), |_| {})?;
    handle
        .commands
        .send(Command::SelectReplayEpisode(args.episode))?;
    handle.commands.send(Command::Arm(ArmedMode::Replay))?;
    let mut rx = handle.snapshots.clone();
    let mut armed = false;
    // A bar on a terminal; off one (CI, a log) a line every 10 % of the episode.
    let bar = ProgressBar::new(frames as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} frame {pos}/{len}  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut reported = 0;
    let mut result = Ok(());
    loop {
        if rx.has_changed().is_err() {
            break;
        }
        let snap = rx.borrow_and_update().clone();
        if matches!(snap.safety, SafetyState::Armed(_)) && frames > 0 {
            let k = snap.replay.map_or(0, |r| r.frame).min(frames);
            bar.set_position(k as u64);
            let tenth = k * 10 / frames;
            if bar.is_hidden() && tenth > reported {
                reported = tenth;
                eprintln!("replay: frame {k} of {frames} ({} %)", tenth * 10);
            }
        }
        match &snap.safety {
            SafetyState::Armed(_) | SafetyState::Parking => armed = true,
            SafetyState::EStopped { reason, .. } => {
                result = Err(anyhow::anyhow!("e-stopped: {reason}"));
                break;
            }
            SafetyState::Disarmed if armed => break,
            // An unpaced sim can arm, replay, park and disarm between two polls; the loop keeps
            // the finished replay's progress (this episode, at its last frame).
            SafetyState::Disarmed
                if snap.replay.is_some_and(|r| {
                    r.episode == args.episode && r.frames == frames && r.frame + 1 >= frames
                }) =>
            {
                break
            }
            SafetyState::Disarmed if !snap.preflight_failures.is_empty() => {
                result = Err(anyhow::anyhow!(
                    "refused to arm:\n  {}",
                    snap.preflight_failures.join("\n  ")
                ));
                break;
            }
            _ => {}
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = handle.commands.send(Command::Shutdown);
    handle.join()?;
    bar.abandon();
    let snap = rx.borrow().clone();
    if let Some(sig) = signals::received() {
        bail!(
            "replay of episode {} interrupted by {} at frame {} of {frames}; the arm was e-stopped",
            args.episode,
            signals::name(sig),
            snap.replay.map_or(0, |r| r.frame).min(frames)
        );
    }
    result?;
    println!(
        "replayed episode {} ({} frames) from {}",
        args.episode,
        snap.replay.map_or(frames, |r| r.frames),
        args.root.display()
    );
    Ok(())
}
