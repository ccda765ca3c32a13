//! [`DatasetWriter`]: records episodes into a LeRobotDataset v3.0 directory.
//!
//! Per episode: numeric columns are buffered in memory, camera frames go to one background
//! encoder per camera (PNG files or an ffmpeg child in `.pact-staging/`). `save_episode` then
//! writes, each atomically and in this order, the episode's data parquet (one closed file per
//! episode), its mp4s, its `meta/episodes` file, `tasks.parquet`, `stats.json` and finally
//! `info.json`, the commit point (see [`super::recover`]). Nothing is written before the
//! first episode is saved, so a dataset never exists without an episode, and a writer holds
//! the root's [`WriterLock`] from opening to drop. A failed demonstration is saved like any
//! episode and tagged in the same `info.json` write; deleting an episode goes through
//! [`super::delete`] under the lock this writer holds. The [`super::EpisodeSink`] side is in
//! `writer/sink.rs`.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::ArrayRef;
use arrow::datatypes::{Field, Schema};
use arrow::record_batch::RecordBatch;
use serde_json::json;

use super::atomic::{write_bytes, write_parquet_streamed};
use super::columns::{f32_array, f64_array, fixed_f32_list, i64_array, image_struct};
use super::delete;
use super::encoder::{mp4_path, png_path, CameraOutput, CameraWorker};
use super::episodes::{read_all_episodes, write_episodes_file, EpisodeMeta, VideoSpan};
use super::info::{episodes_file, next_chunk_file, Info, IMAGE_PREFIX, INFO_PATH, STATS_PATH};
use super::lock::WriterLock;
use super::recover::{recover, remove_scratch, Mode, RecoveryReport, CREATING_MARKER, STAGING_DIR};
use super::stats::{self, FeatureStats, Stats};
use super::tasks::{read_tasks, write_tasks};
use super::video::{ffmpeg_available, video_codec};
use super::{DatasetError, DatasetSpec};

mod sink;

/// (chunk, file) of the next data file, episodes file and per-camera video file.
type NextFiles = ((u64, u64), (u64, u64), Vec<(u64, u64)>);

/// Rows per parquet row group for image datasets (bounds memory while embedding PNGs).
const IMAGE_ROW_GROUP: usize = 64;

struct EpisodeBuf {
    serial: u64,
    task_index: usize,
    states: Vec<Vec<f32>>,
    actions: Vec<Vec<f32>>,
    leaders: Vec<Vec<f32>>,
    wall: Vec<f64>,
    stages: Vec<i64>,
}

/// Crash-safe LeRobotDataset v3.0 writer.
pub struct DatasetWriter {
    root: PathBuf,
    repo_id: String,
    spec: DatasetSpec,
    info: Info,
    tasks: Vec<String>,
    stats: Stats,
    next_data: (u64, u64),
    next_meta: (u64, u64),
    next_video: Vec<(u64, u64)>,
    workers: Vec<CameraWorker>,
    current: Option<EpisodeBuf>,
    serial: u64,
    recovery: RecoveryReport,
    notices_taken: bool,
    stalls: u64,
    /// `meta/info.json` exists (false until the first episode is saved).
    created: bool,
    /// This writer made the root directory (removed again if no episode was saved).
    made_root: bool,
    lock: Option<WriterLock>,
    /// Frames of each saved episode, in order (for the Record screen's list).
    lengths: Vec<u64>,
    /// A recording may add a task to a dataset of other tasks (`pact record --force`).
    allow_new_task: bool,
}

/// Remove what an interrupted first save left (its marker says the files are ours).
fn remove_creation_leftovers(root: &Path, log: &mut Vec<String>) -> Result<(), DatasetError> {
    let marker = root.join(CREATING_MARKER);
    if !marker.exists() {
        return Ok(());
    }
    for d in ["data", "meta", "videos"] {
        let p = root.join(d);
        if p.exists() {
            std::fs::remove_dir_all(&p).map_err(|e| DatasetError::io(&p, e))?;
            log.push(format!(
                "removed {} (the first episode's save was interrupted before meta/info.json)",
                p.display()
            ));
        }
    }
    std::fs::remove_file(&marker).map_err(|e| DatasetError::io(&marker, e))?;
    Ok(())
}

/// `pact dataset repair`: under the writer lock, remove a killed writer's leftovers and roll
/// `meta/info.json` back to the episodes whose files are intact; the report says what was
/// kept and dropped.
pub fn repair(root: &Path) -> Result<RecoveryReport, DatasetError> {
    let info_path = root.join(INFO_PATH);
    if !root.is_dir() {
        return Err(DatasetError::invalid(root, "no such directory"));
    }
    let _lock = WriterLock::acquire(root)?;
    let mut finished = Vec::new();
    delete::finish_interrupted(root, &mut finished)?;
    if !info_path.exists() {
        let mut log = Vec::new();
        remove_creation_leftovers(root, &mut log)?;
        remove_scratch(root, &mut log)?;
        if log.is_empty() {
            return Err(DatasetError::invalid(
                &info_path,
                "missing: this directory is not a LeRobot dataset (meta/info.json not found)",
            ));
        }
        log.push("no episode had been saved: there is no dataset here".into());
        return Ok(RecoveryReport {
            root: root.to_path_buf(),
            actions: log,
            ..Default::default()
        });
    }
    let info = Info::load(&info_path)?;
    let (_, mut report) = recover(root, info, Mode::Repair)?;
    finished.append(&mut report.actions);
    report.actions = finished;
    Ok(report)
}

fn check_spec(root: &Path, spec: &DatasetSpec) -> Result<(), DatasetError> {
    let bad = |m: String| Err(DatasetError::invalid(root, m));
    if spec.fps == 0 {
        return bad("fps must be positive".into());
    }
    if spec.joint_names.is_empty() {
        return bad("the dataset needs at least one joint name".into());
    }
    for n in spec
        .joint_names
        .iter()
        .chain(spec.cameras.iter().map(|c| &c.0))
    {
        if n.contains('/') || n.is_empty() {
            return bad(format!("name {n:?} is not allowed (empty or contains '/')"));
        }
    }
    for (c, h, w) in &spec.cameras {
        if *h == 0 || *w == 0 {
            return bad(format!("camera {c} has an empty frame size {w}x{h}"));
        }
        if spec.video && (h % 2 != 0 || w % 2 != 0) {
            return bad(format!(
                "camera {c} is {w}x{h}; video (yuv420p) needs even width and height"
            ));
        }
    }
    if spec.video && !ffmpeg_available() {
        return bad("video recording needs ffmpeg with libsvtav1 or libx264 on PATH (or set PACT_FFMPEG); install ffmpeg or record images".into());
    }
    Ok(())
}

impl DatasetWriter {
    /// Start a new dataset at `root`. Fails if a dataset (or recorded data) is already there.
    /// The files appear with the first saved episode.
    pub fn create(root: &Path, repo_id: &str, spec: DatasetSpec) -> Result<Self, DatasetError> {
        check_spec(root, &spec)?;
        let made_root = !root.exists();
        let lock = WriterLock::acquire(root)?;
        Self::create_locked(root, repo_id, spec, lock, made_root)
    }

    fn create_locked(
        root: &Path,
        repo_id: &str,
        spec: DatasetSpec,
        lock: WriterLock,
        made_root: bool,
    ) -> Result<Self, DatasetError> {
        let info_path = root.join(INFO_PATH);
        let mut log = Vec::new();
        if !info_path.exists() {
            remove_creation_leftovers(root, &mut log)?;
        }
        if info_path.exists() {
            return Err(DatasetError::incompatible(
                root,
                "a dataset already exists here; open it for appending or choose another --root",
            ));
        }
        if std::fs::read_dir(root.join("data")).is_ok_and(|mut d| d.next().is_some()) {
            return Err(DatasetError::incompatible(
                root,
                "data/ exists but meta/info.json does not; refusing to overwrite unknown data",
            ));
        }
        remove_scratch(root, &mut log)?;
        let info = Info::for_spec(&spec);
        let mut w = Self::from_state(
            root,
            repo_id,
            spec,
            info,
            Vec::new(),
            Vec::new(),
            &[],
            RecoveryReport {
                root: root.to_path_buf(),
                actions: log,
                ..Default::default()
            },
        );
        w.created = false;
        w.made_root = made_root;
        w.lock = Some(lock);
        Ok(w)
    }

    /// Append to the dataset at `root` (creating it if absent) after checking that fps,
    /// features and robot type match `spec` and that the files hold what info.json counts;
    /// leftovers of a crashed writer are cleaned up (see [`DatasetWriter::recovery_report`]).
    /// Nothing is modified if a check fails; a second writer is refused at once.
    pub fn open_or_create(
        root: &Path,
        repo_id: &str,
        spec: DatasetSpec,
    ) -> Result<Self, DatasetError> {
        check_spec(root, &spec)?;
        let made_root = !root.exists();
        let lock = WriterLock::acquire(root)?;
        let info_path = root.join(INFO_PATH);
        let mut finished = Vec::new();
        if info_path.exists() {
            delete::finish_interrupted(root, &mut finished)?;
        }
        if !info_path.exists() {
            return Self::create_locked(root, repo_id, spec, lock, made_root);
        }
        let info = Info::load(&info_path)?;
        if let Some(why) = info.incompatibility(&Info::for_spec(&spec)) {
            return Err(DatasetError::incompatible(root, why));
        }
        let (info, mut report) = recover(root, info, Mode::Reopen)?;
        finished.append(&mut report.actions);
        report.actions = finished;
        for m in &report.actions {
            tracing::warn!("dataset recovery: {m}");
        }
        let (tasks, stats, episodes) = Self::load_state(root, &info)?;
        let mut w = Self::from_state(root, repo_id, spec, info, tasks, stats, &episodes, report);
        w.lock = Some(lock);
        Ok(w)
    }

    /// Tasks, dataset stats and the episode rows of a committed dataset.
    fn load_state(
        root: &Path,
        info: &Info,
    ) -> Result<(Vec<String>, Stats, Vec<EpisodeMeta>), DatasetError> {
        let tasks = read_tasks(root)?;
        let episodes: Vec<EpisodeMeta> = read_all_episodes(root, info)?
            .into_iter()
            .map(|(_, e)| e)
            .collect();
        let stats_path = root.join(STATS_PATH);
        let stats = std::fs::read_to_string(&stats_path)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .and_then(|v| stats::from_json(&v))
            .or_else(|| {
                let per: Option<Vec<&Stats>> = episodes.iter().map(|e| e.stats.as_ref()).collect();
                per.map(|p| stats::aggregate(&p))
            })
            .unwrap_or_default();
        Ok((tasks, stats, episodes))
    }

    /// The next data, episodes and per-camera video files after `episodes`.
    fn next_files(info: &Info, spec: &DatasetSpec, episodes: &[EpisodeMeta]) -> NextFiles {
        let cs = info.chunks_size;
        let after =
            |cf: Option<(u64, u64)>| cf.map(|(c, f)| next_chunk_file(c, f, cs)).unwrap_or((0, 0));
        let next_data = after(episodes.iter().map(|e| (e.data_chunk, e.data_file)).max());
        let next_meta = after(episodes.iter().map(|e| (e.meta_chunk, e.meta_file)).max());
        let next_video = spec
            .cameras
            .iter()
            .map(|(c, _, _)| {
                let key = format!("{IMAGE_PREFIX}{c}");
                after(
                    episodes
                        .iter()
                        .flat_map(|e| e.videos.iter().filter(|v| v.key == key))
                        .map(|v| (v.chunk, v.file))
                        .max(),
                )
            })
            .collect();
        (next_data, next_meta, next_video)
    }

    /// The tasks the dataset holds (saved episodes' and the one in progress).
    pub fn tasks(&self) -> &[String] {
        &self.tasks
    }

    /// Let recordings add a task to a dataset of other tasks (see [`EpisodeSink::check_task`]).
    pub fn allow_new_task(&mut self) {
        self.allow_new_task = true;
    }

    #[allow(clippy::too_many_arguments)]
    fn from_state(
        root: &Path,
        repo_id: &str,
        spec: DatasetSpec,
        info: Info,
        tasks: Vec<String>,
        stats: Stats,
        episodes: &[EpisodeMeta],
        recovery: RecoveryReport,
    ) -> Self {
        let (next_data, next_meta, next_video) = Self::next_files(&info, &spec, episodes);
        let workers = spec
            .cameras
            .iter()
            .map(|(c, h, w)| {
                CameraWorker::spawn(c, *w, *h, spec.fps, (spec.fps as usize * 2).max(8))
            })
            .collect();
        DatasetWriter {
            root: root.to_path_buf(),
            repo_id: repo_id.to_string(),
            spec,
            info,
            tasks,
            stats,
            next_data,
            next_meta,
            next_video,
            workers,
            current: None,
            serial: 0,
            recovery,
            notices_taken: false,
            stalls: 0,
            created: true,
            made_root: false,
            lock: None,
            lengths: episodes.iter().map(|e| e.length).collect(),
            allow_new_task: false,
        }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }
    pub fn repo_id(&self) -> &str {
        &self.repo_id
    }
    pub fn info(&self) -> &Info {
        &self.info
    }
    /// Note the recording's session profile's maximum episode length in frames in `info.json` (written
    /// with the next saved episode): `pact train` takes it as PACT's phase denominator.
    pub fn note_max_episode_frames(&mut self, frames: usize) {
        self.info.note_max_episode_frames(frames);
    }
    /// What opening the dataset had to clean up after a crash (one line per action).
    pub fn recovery_log(&self) -> &[String] {
        &self.recovery.actions
    }
    /// What opening the dataset kept and removed.
    pub fn recovery_report(&self) -> &RecoveryReport {
        &self.recovery
    }

    /// Refuse to write into a root that was removed or replaced since it was opened.
    fn check_root(&self) -> Result<(), DatasetError> {
        match &self.lock {
            Some(l) if !l.still_held() => Err(DatasetError::invalid(
                &self.root,
                format!(
                    "the dataset folder was removed or replaced while recording ({} is gone); \
                     nothing more is written there",
                    l.path().display()
                ),
            )),
            _ => Ok(()),
        }
    }
    /// How often `push_frame` found an encoder queue full and had to wait for it.
    pub fn encoder_stalls(&self) -> u64 {
        self.stalls
    }
    /// Frames buffered in the episode in progress.
    pub fn frames_in_episode(&self) -> usize {
        self.current.as_ref().map_or(0, |c| c.actions.len())
    }

    fn staging(&self, serial: u64, cam: usize) -> PathBuf {
        self.root
            .join(STAGING_DIR)
            .join(format!("episode-{serial:06}"))
            .join(&self.spec.cameras[cam].0)
    }

    fn abort_current(&mut self) {
        if let Some(cur) = self.current.take() {
            for w in &self.workers {
                w.abort();
            }
            // the workers may still hold files open; removing the directory is best effort
            for w in &self.workers {
                let _ = w.end();
            }
            let _ = std::fs::remove_dir_all(
                self.root
                    .join(STAGING_DIR)
                    .join(format!("episode-{:06}", cur.serial)),
            );
        }
    }

    fn numeric_stats(&self, cur: &EpisodeBuf, ep: u64, from: u64) -> Stats {
        let n = cur.actions.len();
        let fps = self.spec.fps as f64;
        let flat = |rows: &[Vec<f32>]| {
            rows.iter()
                .flat_map(|r| r.iter().map(|v| *v as f64))
                .collect::<Vec<_>>()
        };
        let w = self.spec.joint_names.len();
        let mut out = Vec::new();
        let mut add = |name: &str, vals: Vec<f64>, width: usize| {
            if let Some(s) = FeatureStats::from_rows(&vals, width) {
                out.push((name.to_string(), s));
            }
        };
        add("observation.state", flat(&cur.states), w);
        add("action", flat(&cur.actions), w);
        add("action.leader", flat(&cur.leaders), w);
        add("wall_time", cur.wall.clone(), 1);
        if self.spec.record_stage {
            add(
                "observation.stage",
                cur.stages.iter().map(|s| *s as f64).collect(),
                1,
            );
        }
        add(
            "timestamp",
            (0..n).map(|i| ((i as f64 / fps) as f32) as f64).collect(),
            1,
        );
        add("frame_index", (0..n).map(|i| i as f64).collect(), 1);
        add("episode_index", vec![ep as f64; n], 1);
        add(
            "index",
            (0..n).map(|i| (from + i as u64) as f64).collect(),
            1,
        );
        add("task_index", vec![cur.task_index as f64; n], 1);
        out
    }

    fn write_data(
        &self,
        path: &Path,
        cur: &EpisodeBuf,
        ep: u64,
        from: u64,
        dirs: &[PathBuf],
    ) -> Result<(), DatasetError> {
        let n = cur.actions.len();
        let w = self.spec.joint_names.len();
        let fps = self.spec.fps as f64;
        let image_mode = !self.spec.video && !self.spec.cameras.is_empty();
        let rows_per_batch = if image_mode {
            IMAGE_ROW_GROUP
        } else {
            n.max(1)
        };
        // schema in feature order, video features have no column
        let mut fields = Vec::new();
        for (name, f) in &self.info.features {
            if f.dtype == "video" {
                continue;
            }
            let dt = match f.dtype.as_str() {
                "image" => arrow::datatypes::DataType::Struct(super::columns::image_fields()),
                "float32" if f.shape == [1] => arrow::datatypes::DataType::Float32,
                "float64" => arrow::datatypes::DataType::Float64,
                "int64" => arrow::datatypes::DataType::Int64,
                _ => fixed_f32_list(&[], w).data_type().clone(),
            };
            fields.push(Field::new(name, dt, true));
        }
        let schema = Arc::new(Schema::new(fields));
        let batches = (0..n).step_by(rows_per_batch).map(|start| {
            let end = (start + rows_per_batch).min(n);
            let mut cols: Vec<ArrayRef> = Vec::new();
            for (name, f) in &self.info.features {
                let r = start..end;
                let col = match name.as_str() {
                    "observation.state" => fixed_f32_list(&cur.states[r], w),
                    "action" => fixed_f32_list(&cur.actions[r], w),
                    "action.leader" => fixed_f32_list(&cur.leaders[r], w),
                    "wall_time" => f64_array(cur.wall[r].to_vec()),
                    "observation.stage" => i64_array(cur.stages[r].to_vec()),
                    "timestamp" => f32_array(r.map(|i| (i as f64 / fps) as f32).collect()),
                    "frame_index" => i64_array(r.map(|i| i as i64).collect()),
                    "episode_index" => i64_array(vec![ep as i64; end - start]),
                    "index" => i64_array(r.map(|i| (from + i as u64) as i64).collect()),
                    "task_index" => i64_array(vec![cur.task_index as i64; end - start]),
                    _ if f.dtype == "image" => {
                        let cam = self
                            .spec
                            .cameras
                            .iter()
                            .position(|c| format!("{IMAGE_PREFIX}{}", c.0) == *name)
                            .ok_or_else(|| {
                                DatasetError::invalid(path, format!("no camera for feature {name}"))
                            })?;
                        let mut bytes = Vec::with_capacity(end - start);
                        let mut names = Vec::with_capacity(end - start);
                        for i in r {
                            let p = png_path(&dirs[cam], i as u64);
                            bytes.push(std::fs::read(&p).map_err(|e| DatasetError::io(&p, e))?);
                            names.push(format!("frame-{i:06}.png"));
                        }
                        image_struct(&bytes, names)
                    }
                    _ if f.dtype == "video" => continue,
                    other => {
                        return Err(DatasetError::invalid(
                            path,
                            format!("no data for feature {other}"),
                        ))
                    }
                };
                cols.push(col);
            }
            RecordBatch::try_new(schema.clone(), cols)
                .map_err(|e| DatasetError::invalid(path, format!("cannot build data table: {e}")))
        });
        let image_columns: Vec<String> = self
            .info
            .features
            .iter()
            .filter(|(_, f)| f.dtype == "image")
            .map(|(n, _)| n.clone())
            .collect();
        write_parquet_streamed(
            path,
            schema.clone(),
            batches,
            rows_per_batch,
            &image_columns,
        )
    }

    fn save(&mut self, cur: EpisodeBuf, failed: bool) -> Result<usize, DatasetError> {
        let n = cur.actions.len() as u64;
        let dirs: Vec<PathBuf> = (0..self.spec.cameras.len())
            .map(|c| self.staging(cur.serial, c))
            .collect();
        let mut outputs: Vec<CameraOutput> = Vec::new();
        let mut failure = None;
        for (c, w) in self.workers.iter().enumerate() {
            match w.end() {
                Ok(o) if o.frames == n => outputs.push(o),
                Ok(o) => {
                    failure.get_or_insert(format!(
                        "camera {} encoded {} of {n} frames",
                        self.spec.cameras[c].0, o.frames
                    ));
                }
                Err(e) => {
                    failure.get_or_insert(e);
                }
            }
        }
        let staging_ep = self
            .root
            .join(STAGING_DIR)
            .join(format!("episode-{:06}", cur.serial));
        if let Some(f) = failure {
            let _ = std::fs::remove_dir_all(&staging_ep);
            return Err(DatasetError::invalid(
                &staging_ep,
                format!("episode not saved: {f}"),
            ));
        }
        if let Err(e) = self.check_root() {
            let _ = std::fs::remove_dir_all(&staging_ep);
            return Err(e);
        }
        if !self.created {
            // the first save creates the dataset; the marker lets a reopen clear its pieces
            write_bytes(
                &self.root.join(CREATING_MARKER),
                b"the first episode of this dataset is being saved\n",
            )?;
        }
        let ep = self.info.total_episodes;
        let from = self.info.total_frames;
        let (dc, df) = self.next_data;
        let data_path = self.info.data_file(&self.root, dc, df);
        self.write_data(&data_path, &cur, ep, from, &dirs)?;

        let mut ep_stats = self.numeric_stats(&cur, ep, from);
        let mut videos = Vec::new();
        for (c, (cam, _, _)) in self.spec.cameras.iter().enumerate() {
            let key = format!("{IMAGE_PREFIX}{cam}");
            if let Some(s) = outputs[c].stats.clone() {
                ep_stats.push((key.clone(), s));
            }
            if self.spec.video {
                let (vc, vf) = self.next_video[c];
                let dst = self.info.video_file(&self.root, &key, vc, vf);
                if let Some(p) = dst.parent() {
                    std::fs::create_dir_all(p).map_err(|e| DatasetError::io(p, e))?;
                }
                let src = mp4_path(&dirs[c]);
                std::fs::rename(&src, &dst).map_err(|e| DatasetError::io(&dst, e))?;
                videos.push(VideoSpan {
                    key,
                    chunk: vc,
                    file: vf,
                    from_timestamp: 0.0,
                    to_timestamp: n as f64 / self.spec.fps as f64,
                });
            }
        }
        // stats in feature order like LeRobot
        ep_stats.sort_by_key(|(name, _)| self.info.features.iter().position(|(f, _)| f == name));
        let (mc, mf) = self.next_meta;
        let meta = EpisodeMeta {
            episode_index: ep,
            tasks: vec![self.tasks[cur.task_index].clone()],
            length: n,
            data_chunk: dc,
            data_file: df,
            dataset_from_index: from,
            dataset_to_index: from + n,
            videos,
            meta_chunk: mc,
            meta_file: mf,
            stats: Some(ep_stats.clone()),
        };
        write_episodes_file(&episodes_file(&self.root, mc, mf), &[meta])?;
        if self.tasks.len() as u64 != self.info.total_tasks {
            write_tasks(&self.root, &self.tasks)?;
        }
        let new_stats = if self.stats.is_empty() {
            ep_stats
        } else {
            stats::aggregate(&[&self.stats, &ep_stats])
        };
        let text = serde_json::to_string_pretty(&stats::to_json(&new_stats)).unwrap_or_default();
        write_bytes(&self.root.join(STATS_PATH), text.as_bytes())?;

        let mut info = self.info.clone();
        if failed {
            let mut tags = info.failed_episodes();
            tags.push(ep);
            info.set_failed_episodes(tags);
        }
        info.total_episodes += 1;
        info.total_frames += n;
        info.total_tasks = self.tasks.len() as u64;
        if self.spec.video {
            for (name, f) in info.features.iter_mut() {
                if f.dtype == "video" && !f.raw.contains_key("info") {
                    let (h, w) = f.image_hw().unwrap_or((0, 0));
                    let codec = video_codec(w, h).map(|c| c.1).unwrap_or("av1");
                    f.raw.insert(
                        "info".into(),
                        json!({"video.height": h, "video.width": w, "video.codec": codec,
                            "video.pix_fmt": "yuv420p", "video.is_depth_map": false,
                            "video.fps": self.spec.fps, "video.channels": 3, "has_audio": false}),
                    );
                    let _ = name;
                }
            }
        }
        // the folder may have gone while the files above were written: never commit there
        self.check_root()?;
        write_bytes(&self.root.join(INFO_PATH), info.to_pretty().as_bytes())?;
        // committed
        if !self.created {
            let _ = std::fs::remove_file(self.root.join(CREATING_MARKER));
            self.created = true;
        }
        self.info = info;
        self.stats = new_stats;
        let cs = self.info.chunks_size;
        self.next_data = next_chunk_file(dc, df, cs);
        self.next_meta = next_chunk_file(mc, mf, cs);
        if self.spec.video {
            for v in self.next_video.iter_mut() {
                *v = next_chunk_file(v.0, v.1, cs);
            }
        }
        let _ = std::fs::remove_dir_all(&staging_ep);
        Ok(ep as usize)
    }
}

impl Drop for DatasetWriter {
    fn drop(&mut self) {
        self.abort_current();
        let _ = std::fs::remove_dir(self.root.join(STAGING_DIR));
        drop(self.lock.take());
        if self.made_root && !self.created {
            // nothing was saved: leave no folder behind (only if it is empty)
            let _ = std::fs::remove_dir(&self.root);
        }
    }
}
