//! The model registry: finds checkpoint directories under some roots and summarises what
//! model selection needs (from `pact_meta.json`, or from `config.json` and the safetensors
//! header for checkpoints made elsewhere, e.g. by LeRobot).

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::act::config::ActConfig;
use super::checkpoint::{is_trainable, PactMeta, CONFIG, META, MODEL};

/// One checkpoint found on disk.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CheckpointInfo {
    pub path: PathBuf,
    pub arch: String,
    pub dim: usize,
    pub num_parameters: usize,
    pub backbone: String,
    pub dataset: String,
    pub task: String,
    pub steps: usize,
    pub val_loss: Option<f32>,
    pub created: String,
    pub trial_scores: Vec<serde_json::Value>,
    /// Why the directory could not be fully read (it is still listed).
    pub problem: Option<String>,
}

/// Parameter count from a safetensors header (without reading the tensors).
fn header_parameters(path: &Path) -> Result<usize, String> {
    use std::io::Read;
    let mut f = std::fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut len = [0u8; 8];
    f.read_exact(&mut len)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let n = u64::from_le_bytes(len) as usize;
    if n > 100_000_000 {
        return Err(format!(
            "{}: implausible safetensors header",
            path.display()
        ));
    }
    let mut buf = vec![0u8; n];
    f.read_exact(&mut buf)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_slice(&buf).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut total = 0usize;
    if let Some(m) = v.as_object() {
        for (k, t) in m {
            if k == "__metadata__" || !is_trainable(k) {
                continue;
            }
            if let Some(shape) = t.get("shape").and_then(|s| s.as_array()) {
                total += shape.iter().filter_map(|d| d.as_u64()).product::<u64>() as usize;
            }
        }
    }
    Ok(total)
}

/// What one checkpoint directory holds, as `pact models` lists it.
pub fn describe_checkpoint(dir: &Path) -> CheckpointInfo {
    let mut info = CheckpointInfo {
        path: dir.to_path_buf(),
        arch: "?".into(),
        dim: 0,
        num_parameters: 0,
        backbone: String::new(),
        dataset: String::new(),
        task: String::new(),
        steps: 0,
        val_loss: None,
        created: String::new(),
        trial_scores: Vec::new(),
        problem: None,
    };
    let cfg_path = dir.join(CONFIG);
    match std::fs::read_to_string(&cfg_path)
        .map_err(|e| format!("{}: {e}", cfg_path.display()))
        .and_then(|t| {
            ActConfig::from_json(&t, &cfg_path.display().to_string()).map_err(|e| e.to_string())
        }) {
        Ok(cfg) => {
            info.arch = if cfg.pact { "pact" } else { "act" }.into();
            info.dim = cfg.dim_model;
            info.backbone = match cfg.backbone {
                super::act::config::BackboneKind::Resnet18 => "resnet18".into(),
                super::act::config::BackboneKind::Small { .. } => "small".into(),
            };
        }
        Err(e) => info.problem = Some(e),
    }
    let meta_path = dir.join(META);
    if let Ok(t) = std::fs::read_to_string(&meta_path) {
        match serde_json::from_str::<PactMeta>(&t) {
            Ok(m) => {
                info.num_parameters = m.num_parameters;
                info.dataset = m.dataset;
                info.task = m.task;
                info.steps = m.steps;
                info.val_loss = m.val_loss;
                info.created = m.created;
                info.trial_scores = m.trial_scores;
            }
            Err(e) => info.problem = Some(format!("{}: {e}", meta_path.display())),
        }
    }
    if info.num_parameters == 0 {
        match header_parameters(&dir.join(MODEL)) {
            Ok(n) => info.num_parameters = n,
            Err(e) => info.problem = info.problem.or(Some(e)),
        }
    }
    info
}

fn is_checkpoint(dir: &Path) -> bool {
    dir.join(CONFIG).is_file() && dir.join(MODEL).is_file()
}

fn scan(dir: &Path, depth: usize, out: &mut Vec<CheckpointInfo>) {
    if is_checkpoint(dir) {
        out.push(describe_checkpoint(dir));
    }
    if depth == 0 {
        return;
    }
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut subdirs: Vec<PathBuf> = rd
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    subdirs.sort();
    for d in subdirs {
        scan(&d, depth - 1, out);
    }
}

/// Every checkpoint directory at or below each root (up to 4 levels deep), sorted by path.
pub fn list_checkpoints(roots: &[PathBuf]) -> Vec<CheckpointInfo> {
    let mut out = Vec::new();
    for r in roots {
        scan(r, 4, &mut out);
    }
    out.sort_by(|a, b| a.path.cmp(&b.path));
    out.dedup_by(|a, b| a.path == b.path);
    out
}
