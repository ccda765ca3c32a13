//! `pact record --session FILE --episodes N --root DIR`: record demonstrations headless into a
//! LeRobotDataset v3.0. In the sim the scripted demonstrator is the leader and the clock runs
//! unpaced (realtime off); an indicatif bar shows episodes and frames. Ctrl-C / SIGTERM
//! e-stop the arm first (the episode in progress is dropped), then exit. Each saved episode
//! is printed on stdout once it is committed; a failed save, frame or episode start exits
//! non-zero with a true count ("saved 2 of 10 episodes; 8 lost: <reason>"). What reopening
//! the dataset repaired is printed before recording starts. Appending episodes of another task
//! to a dataset is refused unless `--force` (`--task` names the task to record under).

use std::io::Write;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};

use pact::control::snapshot::{ArmedMode, Command, SafetyState};
use pact::control::{signals, spawn_with, wiring, ControlOptions};
use pact::dataset::{DatasetError, EpisodeSink, FrameRecord};
use pact::robot::config::BackendKind;
use pact::session::Session;

/// Arguments of `pact record`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Episodes to record (default: the session's `episodes`).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Dataset directory (default: the session's `[dataset] root`).
    #[arg(long, value_name = "DIR")]
    pub root: Option<PathBuf>,
    /// Task description stored with the episodes (default: the session's `[dataset] task`,
    /// else the sim task's instruction).
    #[arg(long)]
    pub task: Option<String>,
    /// Append to a dataset that holds another task (it becomes a multi-task dataset).
    #[arg(long)]
    pub force: bool,
}

/// What the sink did, shared with the front end so the exit status counts what is on disk.
#[derive(Debug, Default)]
struct SaveLog {
    saved: usize,
    failures: Vec<String>,
}

/// The dataset writer, counting committed episodes and failures as they happen.
struct CountingSink<S> {
    inner: S,
    log: Arc<Mutex<SaveLog>>,
    bar: ProgressBar,
    frames: usize,
}

impl<S: EpisodeSink> CountingSink<S> {
    fn note<T>(&self, what: &str, r: Result<T, DatasetError>) -> Result<T, DatasetError> {
        if let Err(e) = &r {
            if let Ok(mut l) = self.log.lock() {
                l.failures.push(format!("{what}: {e}"));
            }
        }
        r
    }
}

impl<S: EpisodeSink> EpisodeSink for CountingSink<S> {
    fn begin_episode(&mut self, task: &str) -> Result<(), DatasetError> {
        self.frames = 0;
        let r = self.inner.begin_episode(task);
        self.note("starting an episode failed", r)
    }
    fn push_frame(&mut self, frame: FrameRecord) -> Result<(), DatasetError> {
        let r = self.inner.push_frame(frame);
        if r.is_ok() {
            self.frames += 1;
        }
        self.note("recording a frame failed", r)
    }
    fn save_episode(&mut self) -> Result<usize, DatasetError> {
        let r = self.inner.save_episode();
        if let Ok(k) = &r {
            if let Ok(mut l) = self.log.lock() {
                l.saved += 1;
            }
            // printed only once the episode is committed: a line here is a promise
            let line = format!("saved episode {k} ({} frames)", self.frames);
            self.bar.suspend(|| {
                let mut out = std::io::stdout();
                let _ = writeln!(out, "{line}");
                let _ = out.flush();
            });
        }
        let n = self.frames;
        self.note(&format!("saving an episode of {n} frames failed"), r)
    }
    fn save_failed_episode(&mut self) -> Result<usize, DatasetError> {
        let r = self.inner.save_failed_episode();
        if r.is_ok() {
            if let Ok(mut l) = self.log.lock() {
                l.saved += 1;
            }
        }
        let n = self.frames;
        self.note(&format!("saving a failed episode of {n} frames failed"), r)
    }
    fn discard_episode(&mut self) -> Result<(), DatasetError> {
        self.inner.discard_episode()
    }
    fn check_task(&self, task: &str) -> Result<(), String> {
        self.inner.check_task(task)
    }
    fn episode_list(&self) -> Vec<pact::dataset::EpisodeSummary> {
        self.inner.episode_list()
    }
    fn delete_episode(&mut self, k: usize) -> Result<pact::dataset::delete::Deleted, DatasetError> {
        self.inner.delete_episode(k)
    }
    fn totals(&self) -> (usize, usize) {
        self.inner.totals()
    }
    fn finish(&mut self) -> Result<(), DatasetError> {
        let r = self.inner.finish();
        self.note("finishing the dataset failed", r)
    }
    fn take_notices(&mut self) -> Vec<String> {
        // printed by the front end before recording starts
        Vec::new()
    }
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
    if let Some(task) = &args.task {
        if task.trim().is_empty() {
            bail!("--task must not be empty");
        }
        match s.dataset.as_mut() {
            Some(d) => d.task = Some(task.clone()),
            None => {
                s.dataset = Some(pact::session::DatasetSection {
                    root: args.root.clone().unwrap_or_default(),
                    repo_id: "local/pact".into(),
                    task: Some(task.clone()),
                    video: false,
                })
            }
        }
    }
    let bench = pact::control::bench::sim::build_sim_bench(&s)?;
    let mut sink = wiring::open_sink(&s, args.root.as_deref(), true)
        .with_context(|| format!("opening the dataset for {}", path.display()))?;
    let task = s.task_string();
    let held = sink.tasks().to_vec();
    if sink.totals().0 > 0 && !held.contains(&task) && !args.force {
        let root = sink.root().display().to_string();
        let episodes = sink.totals().0;
        drop(sink);
        bail!(
            "{root}: the dataset holds {} episode(s) of task(s) {}; this session records {task:?}, \
             which would make it a dataset of {} tasks (one policy trained on all of them). \
             Record into another --root, pass --task {:?} if it is the same task, or --force \
             to add the task",
            episodes,
            held.iter().map(|t| format!("{t:?}")).collect::<Vec<_>>().join(", "),
            held.len() + 1,
            held[0]
        );
    }
    if args.force {
        sink.allow_new_task();
    }
    if !sink.recovery_report().is_clean() {
        eprintln!(
            "reopened after an interrupted recording: {}",
            sink.recovery_report()
        );
    }
    let total = s.session.episodes;
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} episodes  {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let log = Arc::new(Mutex::new(SaveLog::default()));
    let opts = ControlOptions {
        sink: Some(Box::new(CountingSink {
            inner: sink,
            log: log.clone(),
            bar: bar.clone(),
            frames: 0,
        })),
        trials_path: None,
        ..Default::default()
    };
    let handle = spawn_with(bench, s.clone(), opts)?;
    let _signals = signals::install_signal_estop(handle.commands.clone(), |_| {})?;
    let mut rx = handle.snapshots.clone();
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
    let (saved, failures) = log
        .lock()
        .map(|l| (l.saved, l.failures.clone()))
        .unwrap_or_default();
    if let Some(first) = failures.first() {
        let more = match failures.len() {
            1 => String::new(),
            n => format!(" (and {} more failure(s))", n - 1),
        };
        let also = outcome
            .as_ref()
            .err()
            .map(|e| format!("; also {e}"))
            .unwrap_or_default();
        bail!(
            "saved {saved} of {total} episodes; {} lost: {first}{more}{also}",
            total.saturating_sub(saved).max(1)
        );
    }
    outcome?;
    if saved < total {
        bail!(
            "saved {saved} of {total} episodes; {} not recorded (see the messages above)",
            total - saved
        );
    }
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
