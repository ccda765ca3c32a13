//! Datasets: LeRobotDataset v3.0 writer (crash-safe, one parquet per episode) and reader,
//! validation, per-episode deletion, and the [`EpisodeSink`] the recorder pushes frames into.
//! Failed demonstrations are kept, tagged in `info.json` (`failed_episodes`).

use std::path::Path;

use crate::camera::Frame;

mod atomic;
pub mod check;
mod columns;
pub mod delete;
mod encoder;
pub mod episodes;
pub mod info;
pub mod lock;
mod png;
pub mod reader;
pub mod recover;
pub mod stats;
pub mod tasks;
pub mod validate;
pub mod video;
pub mod writer;

pub use reader::DatasetReader;
pub use validate::{validate, Violation};
pub use writer::DatasetWriter;

/// One recorded control tick.
#[derive(Debug, Clone)]
pub struct FrameRecord {
    /// `observation.state`: follower position before the action.
    pub state: Vec<f32>,
    /// `action`: the goal actually sent to the follower (after clamping).
    pub action: Vec<f32>,
    /// The leader's raw command before clamping (second feature, `action.leader`).
    pub leader_action: Vec<f32>,
    /// Camera frames by feature name, in the dataset's camera order.
    pub images: Vec<(String, Frame)>,
    /// Wall-clock time (UNIX seconds) of the tick, stored as its own feature.
    pub wall_time: f64,
    /// Sim sub-task stage index at this tick (stored as `observation.stage` when the spec
    /// asks for it).
    pub stage: Option<usize>,
}

/// Static description of what a dataset holds.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetSpec {
    pub fps: u32,
    pub robot_type: String,
    pub joint_names: Vec<String>,
    /// (name, height, width) per camera.
    pub cameras: Vec<(String, u32, u32)>,
    /// Store cameras as mp4 video instead of PNG images.
    pub video: bool,
    /// Record the sim's stage index per frame as `observation.stage`.
    pub record_stage: bool,
}

/// Dataset failures; every message names the file it is about.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
    #[error("{path}: I/O error: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("dataset at {path} is not compatible: {message}")]
    Incompatible { path: String, message: String },
    #[error("{path}: another writer holds this dataset ({holder}); wait for it to finish or stop it, then retry")]
    Locked { path: String, holder: String },
}

impl DatasetError {
    /// A malformed or unreadable file.
    pub fn invalid(path: &Path, message: impl Into<String>) -> Self {
        DatasetError::Invalid {
            path: path.display().to_string(),
            message: message.into(),
        }
    }
    /// An I/O failure on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        DatasetError::Io {
            path: path.display().to_string(),
            source,
        }
    }
    /// A dataset that exists but does not match what the caller wants to write.
    pub fn incompatible(path: &Path, message: impl Into<String>) -> Self {
        DatasetError::Incompatible {
            path: path.display().to_string(),
            message: message.into(),
        }
    }
}

/// One saved episode as the Record screen lists it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EpisodeSummary {
    pub index: usize,
    pub frames: usize,
    /// Tagged a failed demonstration.
    pub failed: bool,
}

fn unsupported(what: &str) -> DatasetError {
    DatasetError::Invalid {
        path: "(episode sink)".into(),
        message: format!("this sink cannot {what}"),
    }
}

/// Where the recorder puts episodes. Implemented by the v3.0 writer; encoding and disk work
/// happen off the caller's thread.
pub trait EpisodeSink: Send {
    /// Start buffering a new episode for `task`.
    fn begin_episode(&mut self, task: &str) -> Result<(), DatasetError>;
    /// Append one frame to the episode in progress. Must not block on disk.
    fn push_frame(&mut self, frame: FrameRecord) -> Result<(), DatasetError>;
    /// Close and persist the episode; returns its index.
    fn save_episode(&mut self) -> Result<usize, DatasetError>;
    /// Close and persist the episode tagged as a failed demonstration: kept in the dataset,
    /// listed in `info.json` `failed_episodes`, skipped by training unless asked.
    fn save_failed_episode(&mut self) -> Result<usize, DatasetError> {
        Err(unsupported("tag failed demonstrations"))
    }
    /// Drop the episode in progress.
    fn discard_episode(&mut self) -> Result<(), DatasetError>;
    /// Whether a recording of `task` may start: refused (with the fix) when the dataset
    /// holds episodes of other tasks only and a new task was not allowed.
    fn check_task(&self, _task: &str) -> Result<(), String> {
        Ok(())
    }
    /// The saved episodes, in order.
    fn episode_list(&self) -> Vec<EpisodeSummary> {
        Vec::new()
    }
    /// Delete saved episode `k` (none may be in progress); later episodes move down by one.
    fn delete_episode(&mut self, _k: usize) -> Result<delete::Deleted, DatasetError> {
        Err(unsupported("delete episodes"))
    }
    /// (episodes, frames) saved so far in the dataset.
    fn totals(&self) -> (usize, usize);
    /// Wait for all background work and write final metadata.
    fn finish(&mut self) -> Result<(), DatasetError>;
    /// What opening the sink repaired (one line each), handed over once for the event log.
    fn take_notices(&mut self) -> Vec<String> {
        Vec::new()
    }
}

/// One whole episode in memory, as the reader returns it and the trainer consumes it.
#[derive(Debug, Clone)]
pub struct EpisodeData {
    pub episode_index: usize,
    pub task: String,
    pub fps: u32,
    /// `observation.state` per frame.
    pub states: Vec<Vec<f32>>,
    /// `action` per frame.
    pub actions: Vec<Vec<f32>>,
    /// Per camera (feature name without the `observation.images.` prefix), one frame per row.
    pub images: Vec<(String, Vec<Frame>)>,
    /// `frame_index` per frame (0..len).
    pub frame_index: Vec<usize>,
    /// `timestamp` per frame, seconds.
    pub timestamps: Vec<f64>,
    /// Sim sub-task stage index per frame, when the recording knew it (for saliency plots).
    pub stages: Option<Vec<usize>>,
}

impl EpisodeData {
    pub fn len(&self) -> usize {
        self.actions.len()
    }
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
}
