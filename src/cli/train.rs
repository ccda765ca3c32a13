//! `pact train`: load a LeRobotDataset, train ACT or PACT on it with a progress bar, write
//! periodic checkpoints (`OUT/checkpoints/<step>/`) and the final model in `OUT/`. Episodes
//! tagged as failed demonstrations are skipped (and counted) unless `--include-failed`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};

use pact::camera::resize::parse_image_size;
use pact::control::signals;
use pact::dataset::reader::DatasetReader;
use pact::policy::checkpoint;
use pact::policy::registry::describe_checkpoint;
use pact::policy::train::data::resize_episode_images;
use pact::policy::train::trainer::TRAINING_STATE;
use pact::policy::train::{TrainOptions, Trainer};
use pact::policy::PolicyDevice;

/// Arguments of `pact train`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Dataset root (LeRobotDataset v3.0).
    #[arg(long)]
    pub root: PathBuf,
    /// Architecture: act or pact (ACT + phase token).
    #[arg(long, default_value = "pact", value_parser = ["act", "pact"])]
    pub arch: String,
    /// Transformer width (dim_feedforward = 4·dim, 8 heads).
    #[arg(long, default_value_t = 128, value_parser = parse_dim)]
    pub dim: usize,
    /// Optimiser steps.
    #[arg(long, default_value_t = 2000)]
    pub steps: usize,
    /// Samples per step.
    #[arg(long, default_value_t = 8)]
    pub batch: usize,
    /// Action chunk length (decoder queries).
    #[arg(long, default_value_t = 50)]
    pub chunk: usize,
    /// AdamW learning rate (also used for the backbone).
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f64,
    /// Seed of initialisation, split, batches and dropout: the same seed gives the same model.
    #[arg(long, default_value_t = 1000)]
    pub seed: u64,
    /// Image backbone: small (sim-sized CNN) or resnet18 (LeRobot's, loads in LeRobot).
    #[arg(long, default_value = "small", value_parser = ["small", "resnet18"])]
    pub backbone: String,
    /// Initialise the backbone from this safetensors file (names `model.backbone.*` or bare).
    #[arg(long)]
    pub backbone_init: Option<PathBuf>,
    /// Fraction of episodes held out for validation.
    #[arg(long, default_value_t = 0.1)]
    pub val_frac: f32,
    /// Encoder layers (LeRobot default 4).
    #[arg(long, default_value_t = 4)]
    pub encoder_layers: usize,
    /// Validate and write a checkpoint every N steps (0 = only at the end).
    #[arg(long, default_value_t = 500)]
    pub save_every: usize,
    /// Resize every camera frame to HEIGHTxWIDTH (e.g. 96x128) as it is loaded; the checkpoint
    /// records the size and the runtime resizes camera frames to it with the same filter.
    #[arg(long, value_parser = parse_image_size)]
    pub image_size: Option<(u32, u32)>,
    /// PACT's phase denominator in frames (default: the episode_time_s × fps of the session profile
    /// it was recorded with, which `pact record` notes in info.json as `max_episode_frames`, else the longest
    /// episode). Demonstrations that end when the task is done are shorter than the maximum.
    #[arg(long)]
    pub max_episode_length: Option<usize>,
    /// Also train on the episodes tagged as failed demonstrations (skipped by default).
    #[arg(long)]
    pub include_failed: bool,
    /// Continue the run saved in --out.
    #[arg(long)]
    pub resume: bool,
    /// Replace a model already in --out (and its run's checkpoints, log and optimizer state).
    #[arg(long, conflicts_with = "resume")]
    pub force: bool,
    /// Output checkpoint directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Where to train: cpu (the hand-written kernels), or cuda[:N] (candle's ops on GPU N;
    /// needs a build with --features cuda).
    #[arg(long, default_value = "cpu")]
    pub device: PolicyDevice,
}

fn parse_dim(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(d) if [32, 64, 128, 256, 512].contains(&d) => Ok(d),
        _ => Err(format!("{s:?}: --dim must be one of 32, 64, 128, 256, 512")),
    }
}

/// The per-step loss log written beside the model (JSON lines: step, loss, l1, kl, grad_norm).
pub const TRAIN_LOG: &str = "train_log.jsonl";

/// What `--force` removes from --out: the old model and everything of its run, so nothing
/// stale (another arch's checkpoints, its loss log) is left beside the new one.
const OLD_RUN_FILES: &[&str] = &[
    checkpoint::CONFIG,
    checkpoint::MODEL,
    checkpoint::META,
    checkpoint::PRE_JSON,
    checkpoint::POST_JSON,
    checkpoint::PRE_STATS,
    checkpoint::POST_STATS,
    TRAINING_STATE,
    TRAIN_LOG,
];

/// Cut the loss log back to the steps up to `step`, where a resumed run continues: an
/// interrupted run logged steps past its last checkpoint, which the resumed run redoes.
fn keep_logged_steps(path: &Path, step: usize) -> anyhow::Result<()> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    let kept: String = text
        .lines()
        .filter(|l| {
            serde_json::from_str::<serde_json::Value>(l)
                .ok()
                .and_then(|v| v["step"].as_u64())
                .is_some_and(|s| s as usize <= step)
        })
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(path, kept).with_context(|| format!("rewriting {}", path.display()))
}

/// True when `dir` already holds a model (either file of one is enough to protect it).
fn holds_model(dir: &Path) -> bool {
    dir.join(checkpoint::CONFIG).exists() || dir.join(checkpoint::MODEL).exists()
}

/// Refuse to train over an existing model unless told how: LeRobot's `--resume` rule.
fn check_out(args: &Args) -> anyhow::Result<()> {
    if args.resume || args.force || !holds_model(&args.out) {
        return Ok(());
    }
    let info = describe_checkpoint(&args.out);
    let arch = info.arch.to_uppercase();
    let article = if arch.starts_with('A') { "an" } else { "a" };
    let on = if info.dataset.is_empty() {
        String::new()
    } else {
        format!(" on {}", info.dataset)
    };
    bail!(
        "{} holds {article} {arch} model trained {} steps{on}; use --resume to continue it, \
         --force to replace it, or another --out",
        args.out.display(),
        info.steps
    )
}

/// `--force`: remove the old run's files (only those, not the directory: it may hold more).
fn remove_old_run(out: &Path) -> anyhow::Result<()> {
    let ck = out.join("checkpoints");
    if ck.exists() {
        std::fs::remove_dir_all(&ck).with_context(|| format!("removing {}", ck.display()))?;
    }
    for f in OLD_RUN_FILES {
        let p = out.join(f);
        match std::fs::remove_file(&p) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("removing {}", p.display())),
        }
    }
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    check_out(&args)?;
    // A device this build or machine cannot run fails before the dataset is read.
    args.device.device()?;
    // Ctrl-C stops between steps (a step is never cut half-way) and says what was kept.
    let _signals = signals::install_stop_flag().context("installing the signal handler")?;
    let reader = DatasetReader::open(&args.root)
        .with_context(|| format!("opening dataset {}", args.root.display()))?;
    let n = reader.num_episodes();
    if n == 0 {
        bail!(
            "{}: the dataset has no episodes; record some first",
            args.root.display()
        );
    }
    let (chosen, skipped) = pact::policy::train::data::training_episodes(
        n,
        &reader.failed_episodes(),
        args.include_failed,
    );
    if chosen.is_empty() {
        bail!(
            "{}: all {n} episodes are tagged failed demonstrations; --include-failed trains on them",
            args.root.display()
        );
    }
    if !skipped.is_empty() {
        eprintln!(
            "skipping {} failed demonstration(s) (episodes {}); --include-failed trains on them",
            skipped.len(),
            skipped
                .iter()
                .map(|k| k.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    } else if args.include_failed {
        let failed = reader.failed_episodes().len();
        eprintln!("including {failed} failed demonstration(s) (--include-failed)");
    }
    eprintln!(
        "loading {} episodes from {} …",
        chosen.len(),
        args.root.display()
    );
    let mut episodes = Vec::with_capacity(chosen.len());
    for k in chosen {
        let mut ep = reader
            .load_episode(k)
            .with_context(|| format!("reading {}", args.root.display()))?;
        if let Some(size) = args.image_size {
            resize_episode_images(&mut ep, size)
                .with_context(|| format!("resizing {}", args.root.display()))?;
        }
        episodes.push(ep);
    }
    if let Some((h, w)) = args.image_size {
        eprintln!("camera frames resized to {h}x{w}");
    }
    let noted_max = reader.info().max_episode_frames();
    let opts = TrainOptions {
        pact: args.arch == "pact",
        dim: args.dim,
        steps: args.steps,
        batch: args.batch.max(1),
        chunk: args.chunk.max(1),
        lr: args.lr,
        seed: args.seed,
        small_backbone: args.backbone == "small",
        val_frac: args.val_frac,
        n_encoder_layers: args.encoder_layers.max(1),
        n_vae_encoder_layers: args.encoder_layers.max(1),
        dataset: args.root.display().to_string(),
        max_episode_length: args.max_episode_length.or(noted_max),
        device: args.device,
        ..TrainOptions::default()
    };
    let mut tr = Trainer::new(&episodes, opts).context("building the model")?;
    if tr.cfg.pact {
        // The trainer's config holds the denominator it chose (never below the longest
        // episode); say which input it came from.
        let n = tr.cfg.max_episode_length.unwrap_or(0);
        let from = match (args.max_episode_length, noted_max) {
            (Some(m), _) if m == n => "--max-episode-length",
            (None, Some(m)) if m == n => {
                "the maximum episode length of the session it was recorded with, in info.json"
            }
            _ => "the longest episode",
        };
        eprintln!("PACT phase denominator: {n} frames ({from})");
    }
    if let Some(p) = &args.backbone_init {
        let k = pact::policy::train::trainer::init_backbone_from(&tr.varmap, p)?;
        eprintln!("backbone: {k} tensors from {}", p.display());
    }
    if args.resume {
        tr.resume(&args.out)
            .with_context(|| format!("resuming from {}", args.out.display()))?;
        eprintln!("resumed at step {}", tr.step_count());
    }
    eprintln!(
        "{} d={} heads={} ffn={} chunk={} | {} train / {} val episodes | {} parameters",
        args.arch,
        tr.cfg.dim_model,
        tr.cfg.n_heads,
        tr.cfg.dim_feedforward,
        tr.cfg.chunk_size,
        tr.split.train.len(),
        tr.split.val.len(),
        tr.optim
            .vars
            .iter()
            .map(|(_, v)| v.as_tensor().elem_count())
            .sum::<usize>()
    );
    let bar = ProgressBar::new(args.steps as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}] {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_position(tr.step_count() as u64);
    // Only now, with the dataset read and the model built, is the old model removed: a
    // failed start leaves it in place.
    if args.force && holds_model(&args.out) {
        remove_old_run(&args.out)?;
        eprintln!("replacing the model in {}", args.out.display());
    }
    // Every step's loss terms, for learning curves and comparisons with LeRobot's log; a
    // resumed run appends to the log of the steps before it.
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let log_path = args.out.join(TRAIN_LOG);
    if args.resume {
        keep_logged_steps(&log_path, tr.step_count())?;
    }
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .write(true)
        .append(args.resume)
        .truncate(!args.resume)
        .open(&log_path)
        .with_context(|| format!("opening {}", log_path.display()))?;
    // Off a terminal (CI, `| tee`) the bar is hidden: a progress line every 5 % instead.
    let every = (args.steps / 20).max(1);
    let started = Instant::now();
    let first = tr.step_count();
    let mut val = tr.last_val;
    // The newest state a later `--resume` continues from: (step, checkpoint directory).
    let mut saved: Option<(usize, PathBuf)> =
        (args.resume && first > 0).then(|| (first, args.out.clone()));
    while tr.step_count() < args.steps {
        if let Some(sig) = signals::received() {
            bar.abandon();
            let kept = match &saved {
                Some((step, dir)) => format!(
                    "kept the last saved checkpoint, {} (step {step}; also in {}): continue with --resume",
                    dir.display(),
                    args.out.display()
                ),
                None => "no checkpoint had been saved yet (--save-every sets how often)".into(),
            };
            bail!(
                "training interrupted by {} at step {} of {}; {kept}",
                signals::name(sig),
                tr.step_count(),
                args.steps
            );
        }
        let r = tr.step()?;
        let done = r.step - first;
        let sps = (done * args.batch) as f64 / started.elapsed().as_secs_f64().max(1e-9);
        writeln!(
            log,
            "{}",
            serde_json::json!({"step": r.step, "loss": r.loss, "l1": r.l1, "kl": r.kl, "grad_norm": r.grad_norm})
        )
        .with_context(|| format!("writing {}", log_path.display()))?;
        let status = format!(
            "loss {:.4} (l1 {:.4} kl {:.4}) val {} | {sps:.1} samples/s",
            r.loss,
            r.l1,
            r.kl,
            val.map(|v| format!("{v:.4}")).unwrap_or_else(|| "-".into())
        );
        bar.set_position(r.step as u64);
        if bar.is_hidden() && (r.step % every == 0 || r.step == args.steps) {
            eprintln!("step {}/{}: {status}", r.step, args.steps);
        }
        bar.set_message(status);
        if args.save_every > 0 && r.step % args.save_every == 0 && r.step < args.steps {
            val = Some(tr.validate()?);
            let dir = args.out.join("checkpoints").join(format!("{:06}", r.step));
            tr.save(&dir)?;
            tr.save(&args.out)?;
            if bar.is_hidden() {
                eprintln!("checkpoint saved to {}", dir.display());
            } else {
                bar.println(format!("checkpoint saved to {}", dir.display()));
            }
            saved = Some((r.step, dir));
        }
    }
    bar.finish();
    let v = tr.validate()?;
    tr.save(&args.out)?;
    let secs = started.elapsed().as_secs_f64();
    let done = tr.step_count() - first;
    println!(
        "saved {} (step {}, val loss {v:.4}, {:.1} samples/s over {done} steps in {secs:.0} s)",
        args.out.display(),
        tr.step_count(),
        (done * args.batch) as f64 / secs.max(1e-9)
    );
    Ok(())
}
