//! `pact policy infer` (one chunk from an observation file, for parity checks) and
//! `pact policy latency` (median / p90 latency of a control step with temporal ensembling on;
//! a model's environment-state input gets an observation file's values or zeros).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use candle_core::{Device, Tensor};

use pact::policy::checkpoint::check_observation;
use pact::policy::ensemble::{ActionSelector, Execution};
use pact::policy::runtime::{
    predict_from_safetensors, select_action_step, synthetic_input, ActPolicy,
};
use pact::policy::{Policy, PolicyDevice, PolicyInput};

/// Arguments of `pact policy`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub cmd: Cmd,
}

#[derive(clap::Subcommand, Debug)]
pub enum Cmd {
    /// Predict the full unnormalised chunk for one observation file.
    Infer {
        #[arg(long)]
        checkpoint: PathBuf,
        /// safetensors with observation.state [S] or [1,S] (any numeric dtype),
        /// observation.images.<cam> [3,H,W] or [1,3,H,W] as float in [0,1], and `phase`
        /// (scalar) for PACT.
        #[arg(long)]
        obs: PathBuf,
        /// Output safetensors; holds `action` [chunk_size, A].
        #[arg(long)]
        out: PathBuf,
        /// Where to run: cpu, or cuda[:N] (needs a build with --features cuda).
        #[arg(long, default_value = "cpu")]
        device: PolicyDevice,
    },
    /// Time control steps with temporal ensembling on (model every step), synthetic inputs.
    Latency {
        #[arg(long)]
        checkpoint: PathBuf,
        /// Observation file (as for `infer`) whose `observation.environment_state` is fed to a
        /// model with that input; without it the bench feeds zeros of the model's length.
        #[arg(long)]
        obs: Option<PathBuf>,
        #[arg(long, default_value_t = 30)]
        steps: usize,
        /// Worker threads for the matrix kernels (RAYON_NUM_THREADS).
        #[arg(long)]
        threads: Option<usize>,
        /// Print one JSON line.
        #[arg(long)]
        json: bool,
        /// Where to run: cpu, or cuda[:N] (needs a build with --features cuda).
        #[arg(long, default_value = "cpu")]
        device: PolicyDevice,
    },
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.cmd {
        Cmd::Infer {
            checkpoint,
            obs,
            out,
            device,
        } => {
            let mut p = ActPolicy::from_dir_on(&checkpoint, device)?;
            check_observation(&obs, p.config())?;
            let chunk = predict_from_safetensors(&mut p, &obs)?;
            let (c, a) = (chunk.len(), chunk.first().map(|r| r.len()).unwrap_or(0));
            let flat: Vec<f32> = chunk.into_iter().flatten().collect();
            let t = Tensor::from_vec(flat, (c, a), &Device::Cpu)?;
            let mut m = std::collections::HashMap::new();
            m.insert("action".to_string(), t);
            candle_core::safetensors::save(&m, &out)
                .with_context(|| format!("writing {}", out.display()))?;
            eprintln!("wrote {} (action [{c}, {a}])", out.display());
            Ok(())
        }
        Cmd::Latency {
            checkpoint,
            obs,
            steps,
            threads,
            json,
            device,
        } => {
            if let Some(t) = threads {
                // Must happen before the first candle op creates the thread pool.
                std::env::set_var("RAYON_NUM_THREADS", t.to_string());
            }
            let mut p = ActPolicy::from_dir_on(&checkpoint, device)?;
            let spec = p.spec().clone();
            let coeff = spec.temporal_ensemble_coeff.unwrap_or(0.01);
            let mut sel =
                ActionSelector::new(Execution::TemporalEnsemble { coeff }, spec.chunk_size);
            let mut input = synthetic_input(&spec, 1);
            let env_source = bench_env_state(&mut input, spec.env_state_dim, obs.as_deref())?;
            for _ in 0..2 {
                select_action_step(&mut p, &mut sel, &input)?;
            }
            let mut ms = Vec::with_capacity(steps);
            for _ in 0..steps.max(1) {
                let t = Instant::now();
                select_action_step(&mut p, &mut sel, &input)?;
                ms.push(t.elapsed().as_secs_f64() * 1e3);
            }
            ms.sort_by(|a, b| a.total_cmp(b));
            let q = |f: f64| ms[((ms.len() - 1) as f64 * f).round() as usize];
            let (median, p90) = (q(0.5), q(0.9));
            let threads = std::env::var("RAYON_NUM_THREADS").ok();
            if json {
                println!(
                    "{}",
                    serde_json::json!({"checkpoint": checkpoint.display().to_string(), "arch": spec.arch,
                        "dim": spec.dim, "cameras": spec.cameras, "steps": ms.len(), "median_ms": median,
                        "p90_ms": p90, "min_ms": ms[0], "threads": threads, "temporal_ensemble_coeff": coeff,
                        "env_state": env_source, "device": device.to_string()})
                );
            } else {
                if let Some(src) = &env_source {
                    println!("environment state ({} values): {src}", spec.env_state_dim);
                }
                println!(
                    "{} d={} {} camera(s) on {device}: median {median:.2} ms, p90 {p90:.2} ms over {} steps (TE {coeff}, model every step)",
                    spec.arch,
                    spec.dim,
                    spec.cameras.len(),
                    ms.len()
                );
            }
            Ok(())
        }
    }
}

/// Give a model with an environment-state input the `want` values `pact policy latency` feeds:
/// the observation file's `observation.environment_state`, else zeros. Returns what was fed
/// (None for a model without that input; then `--obs` is refused, it would not be used).
fn bench_env_state(
    input: &mut PolicyInput,
    want: usize,
    obs: Option<&Path>,
) -> anyhow::Result<Option<String>> {
    const KEY: &str = "observation.environment_state";
    let Some(path) = obs else {
        return Ok((want > 0).then(|| "zeros (pass --obs FILE for real values)".to_string()));
    };
    if want == 0 {
        anyhow::bail!(
            "--obs {}: this model has no {KEY} input, and the bench reads nothing else from the file; drop --obs",
            path.display()
        );
    }
    let t = candle_core::safetensors::load(path, &Device::Cpu)
        .with_context(|| format!("reading {}", path.display()))?;
    let v = t
        .get(KEY)
        .with_context(|| format!("{}: has no {KEY} tensor", path.display()))?
        .to_dtype(candle_core::DType::F32)
        .and_then(|v| v.flatten_all())
        .and_then(|v| v.to_vec1::<f32>())
        .with_context(|| format!("{}: {KEY}", path.display()))?;
    if v.len() != want {
        anyhow::bail!(
            "{}: {KEY} has {} values, the model expects {want}",
            path.display(),
            v.len()
        );
    }
    input.env_state = Some(v);
    Ok(Some(format!("{KEY} from {}", path.display())))
}
