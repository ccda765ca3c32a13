//! Wiring the loop to the rest of the crate: the dataset writer as the recording sink, the
//! dataset reader as the replay source, the policy loader and the checkpoint list, all from a
//! session. Front ends (console, `pact record` / `replay` / `eval`) build [`ControlOptions`]
//! here instead of each doing it their own way.

use std::path::{Path, PathBuf};

use super::control_loop::ControlOptions;
use super::modes::replay::{EpisodeSource, ReplayEpisode};
use super::snapshot::ModelEntry;
use super::trials;
use crate::dataset::{DatasetError, DatasetReader, DatasetSpec, DatasetWriter};
use crate::robot::config::BackendKind;
use crate::robot::JOINT_NAMES;
use crate::session::Session;

/// Why a session's wiring could not be built.
#[derive(Debug, thiserror::Error)]
pub enum WiringError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error("{path}: cannot load the session's [policy] checkpoint: {message}")]
    Policy { path: String, message: String },
}

/// Replay episodes straight from a LeRobot v3.0 dataset (numeric columns only).
pub struct DatasetEpisodes {
    reader: DatasetReader,
}

impl DatasetEpisodes {
    pub fn open(root: &Path) -> Result<DatasetEpisodes, DatasetError> {
        Ok(DatasetEpisodes {
            reader: DatasetReader::open(root)?,
        })
    }
    pub fn reader(&self) -> &DatasetReader {
        &self.reader
    }
}

impl EpisodeSource for DatasetEpisodes {
    fn episodes(&self) -> Vec<(usize, usize)> {
        self.reader
            .episodes()
            .iter()
            .map(|e| (e.episode_index as usize, e.length as usize))
            .collect()
    }
    fn load(&mut self, index: usize) -> Result<ReplayEpisode, String> {
        let n = self.reader.num_episodes();
        if index >= n {
            return Err(format!(
                "{}: no episode {index}; the dataset has {n} (0..{})",
                self.reader.root().display(),
                n.saturating_sub(1)
            ));
        }
        let data = self
            .reader
            .load_episode_numeric(index)
            .map_err(|e| e.to_string())?;
        ReplayEpisode::from_data(&data)
    }
    fn refresh(&mut self) -> Result<(), String> {
        self.reader = DatasetReader::open(self.reader.root()).map_err(|e| e.to_string())?;
        Ok(())
    }
}

/// LeRobot's robot type string for the session's follower.
pub fn robot_type(session: &Session) -> String {
    match session.session.backend {
        BackendKind::Sim | BackendKind::So101 => "so101_follower",
        BackendKind::So100 => "so100_follower",
        BackendKind::Koch => "koch_follower",
    }
    .to_string()
}

/// What a recording of this session holds; `with_stage` when the bench has a task oracle
/// (the sim) whose stage index is stored per frame.
pub fn dataset_spec(session: &Session, video: bool, with_stage: bool) -> DatasetSpec {
    DatasetSpec {
        fps: session.session.fps,
        robot_type: robot_type(session),
        joint_names: JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        cameras: session
            .cameras
            .iter()
            .map(|c| (c.name.clone(), c.height, c.width))
            .collect(),
        video,
        record_stage: with_stage,
    }
}

/// Open (or create) the session's dataset at `root` (default: `[dataset] root`); `with_stage`
/// as for [`dataset_spec`].
pub fn open_sink(
    session: &Session,
    root: Option<&Path>,
    with_stage: bool,
) -> Result<DatasetWriter, DatasetError> {
    let ds = session.dataset.as_ref();
    let root: PathBuf = match (root, ds) {
        (Some(r), _) => r.to_path_buf(),
        (None, Some(d)) => d.root.clone(),
        (None, None) => return Err(DatasetError::Invalid {
            path: session.source.display().to_string(),
            message:
                "no dataset root: add a [dataset] section with `root = \"data/...\"` or pass --root"
                    .into(),
        }),
    };
    let repo_id = ds
        .map(|d| d.repo_id.clone())
        .unwrap_or_else(|| "local/pact".into());
    let video = ds.is_some_and(|d| d.video);
    let mut w =
        DatasetWriter::open_or_create(&root, &repo_id, dataset_spec(session, video, with_stage))?;
    w.note_max_episode_frames(session.max_episode_frames());
    Ok(w)
}

/// Checkpoints under `roots`, as the models screen lists them.
pub fn model_entries(roots: &[PathBuf]) -> Vec<ModelEntry> {
    crate::policy::registry::list_checkpoints(roots)
        .into_iter()
        .map(|c| ModelEntry {
            name: c
                .path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            dir: c.path,
            arch: c.arch,
            dim: c.dim,
            num_parameters: c.num_parameters,
            dataset: c.dataset,
            task: c.task,
            val_loss: c.val_loss.map(f64::from),
            trial_score: None,
        })
        .collect()
}

/// Loop wiring for a session: the policy loader, the model list from `[policy] search`, the
/// trials log beside the recordings ([`trials::session_trials_path`]), and — when `[dataset]` is set — the dataset as both the
/// recording sink and the replay source. A dataset that cannot be opened is an error.
pub fn session_options(session: &Session) -> Result<ControlOptions, WiringError> {
    let device = session.policy.device.unwrap_or_default();
    let mut opts = ControlOptions {
        loader: Some(Box::new(move |dir: &Path| {
            crate::policy::load_policy_on(dir, device).map_err(|e| e.to_string())
        })),
        live_saliency: true,
        ..Default::default()
    };
    let roots = session.policy.search.clone();
    opts.models = Some(Box::new(move || model_entries(&roots)));
    opts.trials_path = trials::session_trials_path(session);
    if let Some(ds) = &session.dataset {
        opts.sink = Some(Box::new(open_sink(session, None, session.sim.is_some())?));
        if ds.root.join("meta").join("info.json").is_file() {
            opts.replay = Some(Box::new(DatasetEpisodes::open(&ds.root)?));
        }
    }
    if let Some(ckpt) = &session.policy.checkpoint {
        match crate::policy::load_policy_on(ckpt, device) {
            Ok(p) => {
                opts.policy = Some(p);
                opts.policy_dir = Some(ckpt.clone());
                opts.policy_name = ckpt.file_name().map(|n| n.to_string_lossy().into_owned());
            }
            Err(e) => {
                return Err(WiringError::Policy {
                    path: ckpt.display().to_string(),
                    message: e.to_string(),
                })
            }
        }
    }
    Ok(opts)
}
