//! `pact saliency --policy DIR --root DATASET --episode K [--every N] [--joint NAME] --out DIR`:
//! image saliency heatmaps of the sampled frames (a PNG per frame and camera, a contact
//! sheet), the phase-saliency curve over the episode with the sim stages shaded, and
//! `summary.json`. `--compare DIR_A DIR_B …` puts several checkpoints side by side on the same
//! frames (`compare.png`, plus each model's own report under `<out>/<i>-<label>/`).
//!
//! Object masks (for the share of saliency mass on the task objects) need the scene: with
//! `--session FILE` (the sim session the dataset was recorded with) the episode's scene is
//! rebuilt with seed = session seed + episode index (`--scene-seed` overrides) and the
//! recorded actions are replayed; `summary.json` reports how closely the replayed frames
//! match the recorded ones, so a drifted replay is visible.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::json;

use pact::control::bench::replay::{pixel_agreement, replay_episode, stage_names};
use pact::dataset::reader::DatasetReader;
use pact::dataset::EpisodeData;
use pact::policy::saliency::{SaliencyModel, Target};
use pact::report::saliency::{
    analyse, sample_frames, write_comparison, write_report, EpisodeMasks, EpisodeSaliency,
    ReportInputs,
};
use pact::robot::config::BackendKind;
use pact::robot::sim::TaskKind;
use pact::robot::{Joints, JOINT_NAMES};
use pact::session::Session;

/// Arguments of `pact saliency`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Checkpoint directory (written by `pact train`).
    #[arg(long, value_name = "DIR", required_unless_present = "compare")]
    pub policy: Option<PathBuf>,
    /// Two or more checkpoint directories to compare on the same frames.
    #[arg(long, value_name = "DIR", num_args = 2.., conflicts_with = "policy")]
    pub compare: Vec<PathBuf>,
    /// Dataset directory (LeRobotDataset v3.0).
    #[arg(long, value_name = "DATASET")]
    pub root: PathBuf,
    /// Episode index in the dataset.
    #[arg(long)]
    pub episode: usize,
    /// Image saliency every N frames (the last frame is always included).
    #[arg(long, default_value_t = 60)]
    pub every: usize,
    /// Differentiate the sum of this joint over the chunk (e.g. `gripper`) instead of the
    /// chunk's L2 norm.
    #[arg(long, value_name = "NAME")]
    pub joint: Option<String>,
    /// Output directory.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Scene seed of the episode for the object masks (default: the session's `[sim] seed`
    /// + episode index, as `pact record` uses).
    #[arg(long)]
    pub scene_seed: Option<u64>,
}

fn joint_target(name: Option<&str>) -> anyhow::Result<(Target, Vec<String>)> {
    let names: Vec<String> = JOINT_NAMES.iter().map(|j| format!("{j}.pos")).collect();
    let Some(n) = name else {
        return Ok((Target::ChunkNorm, names));
    };
    let key = n.trim_end_matches(".pos");
    match JOINT_NAMES.iter().position(|j| *j == key) {
        Some(i) => Ok((Target::Joint(i), names)),
        None => match n.parse::<usize>() {
            Ok(i) if i < JOINT_NAMES.len() => Ok((Target::Joint(i), names)),
            _ => bail!(
                "--joint {n}: unknown joint; use one of {} (or its index 0-5)",
                JOINT_NAMES.join(", ")
            ),
        },
    }
}

fn load_episode(root: &Path, k: usize) -> anyhow::Result<EpisodeData> {
    let reader = DatasetReader::open(root)
        .with_context(|| format!("opening the dataset {}", root.display()))?;
    if k >= reader.num_episodes() {
        bail!(
            "{}: episode {k} does not exist (the dataset has {} episodes, 0-{})",
            root.display(),
            reader.num_episodes(),
            reader.num_episodes().saturating_sub(1)
        );
    }
    let ep = reader
        .load_episode(k)
        .with_context(|| format!("{}: loading episode {k}", root.display()))?;
    if ep.is_empty() {
        bail!("{}: episode {k} has no frames", root.display());
    }
    Ok(ep)
}

fn task_kind(ep: &EpisodeData, session: Option<&Session>) -> Option<TaskKind> {
    if let Some(sim) = session.and_then(|s| s.sim.as_ref()) {
        return Some(sim.task);
    }
    TaskKind::ALL
        .into_iter()
        .find(|k| ep.task == k.name() || ep.task == k.instruction())
}

/// Rebuild the episode's scene from the session and replay its actions for the masks.
fn masks_from_replay(
    session: &Session,
    ep: &EpisodeData,
    frames: &[usize],
    seed: u64,
) -> anyhow::Result<EpisodeMasks> {
    let src = session.source.display().to_string();
    if session.session.backend != BackendKind::Sim {
        bail!("{src}: object masks need a sim session (backend = \"sim\")");
    }
    let actions: Vec<Joints> = ep
        .actions
        .iter()
        .map(|a| {
            a.as_slice().try_into().map_err(|_| {
                anyhow::anyhow!(
                    "episode {}: actions have {} values; the sim replays 6-joint actions",
                    ep.episode_index,
                    a.len()
                )
            })
        })
        .collect::<anyhow::Result<_>>()?;
    let replayed = replay_episode(session, seed, ep.fps, &actions, frames)
        .with_context(|| format!("replaying episode {} in {src}", ep.episode_index))?;
    let mut agreement = Vec::new();
    let mut joint_err = 0f32;
    for r in &replayed {
        for (name, f) in &r.frames {
            if let Some(rec) = ep
                .images
                .iter()
                .find(|(n, _)| n == name)
                .and_then(|(_, v)| v.get(r.index))
            {
                agreement.push(pixel_agreement(f, rec, 8));
            }
        }
        if let Some(s) = ep.states.get(r.index) {
            for (a, b) in s.iter().zip(r.position) {
                joint_err = joint_err.max((a - b).abs());
            }
        }
    }
    if agreement.is_empty() {
        bail!("{src}: the session's cameras do not match the dataset's cameras");
    }
    let mean = agreement.iter().sum::<f64>() / agreement.len() as f64;
    let min = agreement.iter().copied().fold(1.0, f64::min);
    if mean < 0.9 {
        eprintln!(
            "warning: the replayed frames match the recorded ones on only {:.0}% of the pixels; \
             the object masks may be misaligned (wrong --session or --scene-seed?)",
            mean * 100.0
        );
    }
    Ok(EpisodeMasks {
        frames: replayed.into_iter().map(|r| (r.index, r.masks)).collect(),
        provenance: json!({
            "method": "rebuilt the sim scene from the session with the episode's scene seed and replayed the recorded actions as goals, one per frame period",
            "session": src,
            "scene_seed": seed,
            "pixel_agreement_mean": mean,
            "pixel_agreement_min": min,
            "pixel_agreement_tolerance": 8,
            "replayed_joint_error_max_deg": joint_err,
        }),
    })
}

fn bar(len: usize) -> ProgressBar {
    let b = ProgressBar::new(len as u64);
    b.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    b
}

fn analyse_one(
    dir: &Path,
    ep: &EpisodeData,
    frames: &[usize],
    target: Target,
) -> anyhow::Result<EpisodeSaliency> {
    let model = SaliencyModel::load(dir)
        .with_context(|| format!("loading the checkpoint {}", dir.display()))?;
    let b = bar(frames.len() + ep.len());
    b.set_message(format!("saliency of {}", dir.display()));
    let mut a = analyse(&model, ep, frames, target, |k, n| {
        b.set_length(n as u64);
        b.set_position(k as u64);
    })
    .with_context(|| format!("computing saliency of {}", dir.display()))?;
    b.finish_and_clear();
    if let Some(name) = dir.file_name() {
        a.label = format!("{} ({})", a.label, name.to_string_lossy());
    }
    Ok(a)
}

pub fn run(args: Args, session: Option<PathBuf>) -> anyhow::Result<()> {
    if args.every == 0 {
        bail!("--every must be at least 1");
    }
    let (target, joint_names) = joint_target(args.joint.as_deref())?;
    let ep = load_episode(&args.root, args.episode)?;
    let session = match &session {
        Some(p) => Some(Session::load(p)?),
        None => None,
    };
    let mut frames = sample_frames(ep.len(), args.every);
    if !args.compare.is_empty() && frames.len() > 4 {
        // A comparison shows at most four frames, evenly spread over the sampled ones.
        let n = frames.len();
        frames = (0..4).map(|i| frames[i * (n - 1) / 3]).collect();
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let masks = match &session {
        Some(s) => {
            let seed = args
                .scene_seed
                .unwrap_or_else(|| s.sim.as_ref().map_or(0, |x| x.seed) + args.episode as u64);
            Some(masks_from_replay(s, &ep, &frames, seed)?)
        }
        None => None,
    };
    let stages = task_kind(&ep, session.as_ref())
        .map(stage_names)
        .unwrap_or_default();
    let dirs: Vec<PathBuf> = match &args.policy {
        Some(p) => vec![p.clone()],
        None => args.compare.clone(),
    };
    let mut summaries = Vec::new();
    let mut analyses = Vec::new();
    for (i, dir) in dirs.iter().enumerate() {
        let a = analyse_one(dir, &ep, &frames, target)?;
        let out = if dirs.len() == 1 {
            args.out.clone()
        } else {
            args.out.join(format!("model-{i}"))
        };
        std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
        let summary = write_report(&ReportInputs {
            out: &out,
            ep: &ep,
            analysis: &a,
            masks: masks.as_ref(),
            stage_names: &stages,
            header: json!({
                "policy": dir.display().to_string(),
                "dataset": args.root.display().to_string(),
                "episode": args.episode,
                "every": args.every,
                "command": std::env::args().collect::<Vec<_>>().join(" "),
            }),
            joint_names: &joint_names,
        })?;
        summaries.push((dir.clone(), out, summary));
        analyses.push(a);
    }
    if analyses.len() > 1 {
        let dirs: Vec<PathBuf> = summaries.iter().map(|(_, out, _)| out.clone()).collect();
        let p = write_comparison(&args.out, &analyses, &dirs)?;
        println!("comparison: {}", p.display());
    }
    for (dir, out, s) in &summaries {
        println!("{} → {}", dir.display(), out.display());
        let peaks: Vec<String> = s["phase"]["peaks"]
            .as_array()
            .map(|v| v.iter().map(|p| p["frame"].to_string()).collect())
            .unwrap_or_default();
        if s["phase"]["exactly_zero"].as_bool() == Some(true) {
            println!("  phase saliency: exactly 0 (the model has no phase input)");
        } else {
            println!(
                "  phase saliency: mean |dS/dphi| {:.4}, peaks at frames {}",
                s["phase"]["abs_mean"].as_f64().unwrap_or(0.0),
                peaks.join(", ")
            );
        }
        if let Some(cams) = s["cameras"].as_object() {
            for (name, c) in cams {
                if c["mean_mass"].as_f64() == Some(0.0) {
                    println!(
                        "  {name}: image saliency is exactly 0 (S does not depend on this camera; \
                         with --joint: is that joint constant in the training data?)"
                    );
                    continue;
                }
                match c["object_mass_share"].as_f64() {
                    Some(sh) => println!(
                        "  {name}: {:.1}% of the saliency mass on task objects ({:.1}% of the pixels)",
                        sh * 100.0,
                        c["object_area_share"].as_f64().unwrap_or(0.0) * 100.0
                    ),
                    None => println!(
                        "  {name}: mean saliency mass {:.4} (no object masks: pass --session)",
                        c["mean_mass"].as_f64().unwrap_or(0.0)
                    ),
                }
            }
        }
    }
    Ok(())
}
