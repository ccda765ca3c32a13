//! [`DatasetReader`]: reads LeRobotDataset v3.0 directories as LeRobot writes them (many
//! episodes per data file, image features as embedded PNG/JPEG, video features as mp4 decoded
//! through ffmpeg) and as [`super::DatasetWriter`] writes them.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::BooleanArray;
use arrow::compute::filter_record_batch;
use arrow::record_batch::RecordBatch;

use super::atomic::read_parquet;
use super::columns::{f32_vectors, f64_values, i64_values, image_bytes};
use super::episodes::{read_all_episodes, EpisodeMeta};
use super::info::{Feature, Info, IMAGE_PREFIX, INFO_PATH};
use super::png::decode_rgb;
use super::tasks::read_tasks;
use super::video::decode_frames;
use super::{DatasetError, EpisodeData};
use crate::camera::Frame;

/// An opened dataset: metadata in memory, episodes loaded on demand.
#[derive(Debug, Clone)]
pub struct DatasetReader {
    root: PathBuf,
    info: Info,
    tasks: Vec<String>,
    episodes: Vec<EpisodeMeta>,
}

/// Camera name of a visual feature key (`observation.images.top` → `top`).
pub fn camera_name(key: &str) -> &str {
    key.strip_prefix(IMAGE_PREFIX).unwrap_or(key)
}

impl DatasetReader {
    /// Open and cross-check the metadata (info, tasks, episodes).
    pub fn open(root: &Path) -> Result<DatasetReader, DatasetError> {
        if let Some(plan) = super::delete::pending_plan(root) {
            return Err(DatasetError::invalid(
                &plan,
                format!(
                    "an episode deletion was interrupted half-way; `pact dataset repair {}` finishes it",
                    root.display()
                ),
            ));
        }
        let info = Info::load(&root.join(INFO_PATH))?;
        let tasks = read_tasks(root)?;
        let episodes_dir = root.join(super::info::EPISODES_DIR);
        if info.total_episodes > 0 && !episodes_dir.is_dir() {
            return Err(DatasetError::invalid(
                &episodes_dir,
                "missing: the episode metadata directory is not there",
            ));
        }
        let episodes: Vec<EpisodeMeta> = read_all_episodes(root, &info)?
            .into_iter()
            .map(|(_, e)| e)
            .collect();
        if episodes.len() as u64 != info.total_episodes {
            return Err(DatasetError::invalid(
                &root.join(INFO_PATH),
                format!(
                    "counts {} episode(s) but meta/episodes holds {}; the recording was interrupted — \
                     run `pact dataset repair {}` (it keeps the intact episodes and lists what it drops)",
                    info.total_episodes,
                    episodes.len(),
                    root.display()
                ),
            ));
        }
        for (i, e) in episodes.iter().enumerate() {
            if e.episode_index != i as u64 {
                return Err(DatasetError::invalid(
                    &episodes_dir,
                    format!(
                        "episode rows are not 0..{} in order (row {i} is episode {})",
                        episodes.len(),
                        e.episode_index
                    ),
                ));
            }
        }
        Ok(DatasetReader {
            root: root.to_path_buf(),
            info,
            tasks,
            episodes,
        })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }
    pub fn info(&self) -> &Info {
        &self.info
    }
    pub fn fps(&self) -> u32 {
        self.info.fps
    }
    pub fn num_episodes(&self) -> usize {
        self.episodes.len()
    }
    /// Frames over all episodes.
    pub fn num_frames(&self) -> usize {
        self.episodes.iter().map(|e| e.length as usize).sum()
    }
    pub fn episode_len(&self, k: usize) -> Option<usize> {
        self.episodes.get(k).map(|e| e.length as usize)
    }
    /// Episodes tagged as failed demonstrations (`info.json` `failed_episodes`).
    pub fn failed_episodes(&self) -> Vec<usize> {
        self.info
            .failed_episodes()
            .into_iter()
            .map(|e| e as usize)
            .collect()
    }
    pub fn episodes(&self) -> &[EpisodeMeta] {
        &self.episodes
    }
    /// (name, feature) in info.json order.
    pub fn features(&self) -> &[(String, Feature)] {
        &self.info.features
    }
    pub fn tasks(&self) -> &[String] {
        &self.tasks
    }
    /// Camera names (feature keys without `observation.images.`), in feature order.
    pub fn cameras(&self) -> Vec<String> {
        self.info
            .visual_features()
            .map(|(k, _)| camera_name(k).to_string())
            .collect()
    }
    /// Total recorded time in seconds.
    pub fn duration_s(&self) -> f64 {
        self.num_frames() as f64 / self.info.fps as f64
    }

    /// Episode `k` with all camera frames decoded.
    pub fn load_episode(&self, k: usize) -> Result<EpisodeData, DatasetError> {
        self.load(k, true)
    }

    /// Episode `k` without images (replay, numeric training inputs): much faster.
    pub fn load_episode_numeric(&self, k: usize) -> Result<EpisodeData, DatasetError> {
        self.load(k, false)
    }

    fn episode_rows(&self, meta: &EpisodeMeta, path: &Path) -> Result<RecordBatch, DatasetError> {
        let table = read_parquet(path)?;
        let batch = table.concat(path)?;
        let ep = i64_values(&batch, "episode_index", path)?;
        let mask: BooleanArray = ep
            .iter()
            .map(|e| Some(*e == meta.episode_index as i64))
            .collect();
        let rows = filter_record_batch(&batch, &mask)
            .map_err(|e| DatasetError::invalid(path, format!("cannot select episode rows: {e}")))?;
        if rows.num_rows() as u64 != meta.length {
            return Err(DatasetError::invalid(
                path,
                format!(
                    "episode {} has {} rows here but meta/episodes says {}",
                    meta.episode_index,
                    rows.num_rows(),
                    meta.length
                ),
            ));
        }
        // rows in frame order
        let fi = i64_values(&rows, "frame_index", path)?;
        if fi.windows(2).all(|w| w[0] < w[1]) {
            return Ok(rows);
        }
        let mut order: Vec<u32> = (0..fi.len() as u32).collect();
        order.sort_by_key(|i| fi[*i as usize]);
        let idx = arrow::array::UInt32Array::from(order);
        let cols = rows
            .columns()
            .iter()
            .map(|c| arrow::compute::take(c, &idx, None))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| DatasetError::invalid(path, format!("cannot reorder rows: {e}")))?;
        RecordBatch::try_new(rows.schema(), cols)
            .map_err(|e| DatasetError::invalid(path, e.to_string()))
    }

    fn load(&self, k: usize, with_images: bool) -> Result<EpisodeData, DatasetError> {
        let meta = self.episodes.get(k).ok_or_else(|| {
            DatasetError::invalid(
                &self.root,
                format!(
                    "episode {k} does not exist (the dataset has {})",
                    self.episodes.len()
                ),
            )
        })?;
        let path = self
            .info
            .data_file(&self.root, meta.data_chunk, meta.data_file);
        let rows = self.episode_rows(meta, &path)?;
        let states = f32_vectors(&rows, "observation.state", &path)?;
        let actions = f32_vectors(&rows, "action", &path)?;
        let frame_index: Vec<usize> = i64_values(&rows, "frame_index", &path)?
            .into_iter()
            .map(|v| v.max(0) as usize)
            .collect();
        let timestamps = f64_values(&rows, "timestamp", &path)?;
        let task_index = i64_values(&rows, "task_index", &path)?;
        let task = task_index
            .first()
            .and_then(|t| usize::try_from(*t).ok())
            .and_then(|t| self.tasks.get(t).cloned())
            .or_else(|| meta.tasks.first().cloned())
            .unwrap_or_default();
        let stages = if rows.column_by_name("observation.stage").is_some() {
            Some(
                i64_values(&rows, "observation.stage", &path)?
                    .into_iter()
                    .map(|v| v.max(0) as usize)
                    .collect(),
            )
        } else {
            None
        };
        let mut images = Vec::new();
        if with_images {
            for (key, f) in self.info.visual_features() {
                let frames = if f.dtype == "image" {
                    self.image_frames(&rows, key, &path, &timestamps)?
                } else {
                    self.video_frames(meta, key, f, &timestamps)?
                };
                images.push((camera_name(key).to_string(), frames));
            }
        }
        Ok(EpisodeData {
            episode_index: k,
            task,
            fps: self.info.fps,
            states,
            actions,
            images,
            frame_index,
            timestamps,
            stages,
        })
    }

    fn image_frames(
        &self,
        rows: &RecordBatch,
        key: &str,
        path: &Path,
        ts: &[f64],
    ) -> Result<Vec<Frame>, DatasetError> {
        image_bytes(rows, key, path)?
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let (width, height, rgb) = decode_rgb(b)
                    .map_err(|e| DatasetError::invalid(path, format!("{key} row {i}: {e}")))?;
                Ok(Frame {
                    width,
                    height,
                    rgb: Arc::new(rgb),
                    captured_at: ts[i],
                    seq: i as u64,
                })
            })
            .collect()
    }

    fn video_frames(
        &self,
        meta: &EpisodeMeta,
        key: &str,
        f: &Feature,
        ts: &[f64],
    ) -> Result<Vec<Frame>, DatasetError> {
        let span = meta.videos.iter().find(|v| v.key == key).ok_or_else(|| {
            DatasetError::invalid(
                &self.root,
                format!(
                    "episode {} has no video location for {key}",
                    meta.episode_index
                ),
            )
        })?;
        let path = self.info.video_file(&self.root, key, span.chunk, span.file);
        if !path.exists() {
            return Err(DatasetError::invalid(&path, "missing video file"));
        }
        let (height, width) = f.image_hw().ok_or_else(|| {
            DatasetError::invalid(
                &self.root.join(INFO_PATH),
                format!("feature {key} has no image shape"),
            )
        })?;
        let frames = decode_frames(&path, span.from_timestamp, ts.len(), width, height)
            .map_err(|e| DatasetError::invalid(&path, e))?;
        Ok(frames
            .into_iter()
            .enumerate()
            .map(|(i, rgb)| Frame {
                width,
                height,
                rgb: Arc::new(rgb),
                captured_at: ts[i],
                seq: i as u64,
            })
            .collect())
    }
}
