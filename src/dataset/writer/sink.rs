//! The writer as the recorder's [`EpisodeSink`]: begin, push, save (tagged as a failed
//! demonstration or not), discard, the saved episodes' list, the task check and deleting an
//! episode under the lock the writer holds.

use super::{DatasetWriter, EpisodeBuf};
use crate::dataset::delete::{self, Deleted};
use crate::dataset::info::{Info, INFO_PATH};
use crate::dataset::recover::STAGING_DIR;
use crate::dataset::{DatasetError, EpisodeSink, EpisodeSummary, FrameRecord};

impl DatasetWriter {
    /// Save the episode in progress, tagged failed or not.
    fn save_current(&mut self, failed: bool) -> Result<usize, DatasetError> {
        let cur = self.current.take().ok_or_else(|| {
            DatasetError::invalid(
                &self.root,
                "save_episode called with no episode in progress",
            )
        })?;
        if cur.actions.is_empty() {
            self.current = Some(cur);
            self.abort_current();
            return Err(DatasetError::invalid(
                &self.root,
                "the episode has no frames; nothing saved",
            ));
        }
        let n = cur.actions.len() as u64;
        let k = self.save(cur, failed)?;
        self.lengths.push(n);
        Ok(k)
    }
}

impl EpisodeSink for DatasetWriter {
    fn begin_episode(&mut self, task: &str) -> Result<(), DatasetError> {
        if task.trim().is_empty() {
            return Err(DatasetError::invalid(
                &self.root,
                "the task description is empty",
            ));
        }
        self.abort_current();
        self.check_root()?;
        let task_index = match self.tasks.iter().position(|t| t == task) {
            Some(i) => i,
            None => {
                self.tasks.push(task.to_string());
                self.tasks.len() - 1
            }
        };
        self.serial += 1;
        let serial = self.serial;
        for (c, w) in self.workers.iter().enumerate() {
            let dir = self
                .root
                .join(STAGING_DIR)
                .join(format!("episode-{serial:06}"))
                .join(&self.spec.cameras[c].0);
            w.begin(dir, self.spec.video)
                .map_err(|e| DatasetError::invalid(&self.root, e))?;
        }
        self.current = Some(EpisodeBuf {
            serial,
            task_index,
            states: Vec::new(),
            actions: Vec::new(),
            leaders: Vec::new(),
            wall: Vec::new(),
            stages: Vec::new(),
        });
        Ok(())
    }

    fn push_frame(&mut self, frame: FrameRecord) -> Result<(), DatasetError> {
        let root = self.root.clone();
        let n = self.spec.joint_names.len();
        let cur = self.current.as_mut().ok_or_else(|| {
            DatasetError::invalid(&root, "push_frame called before begin_episode")
        })?;
        for (what, v) in [
            ("state", &frame.state),
            ("action", &frame.action),
            ("leader action", &frame.leader_action),
        ] {
            if v.len() != n {
                return Err(DatasetError::invalid(
                    &root,
                    format!(
                        "frame {what} has {} values, the dataset has {n} joints",
                        v.len()
                    ),
                ));
            }
        }
        if frame.images.len() != self.spec.cameras.len()
            || frame
                .images
                .iter()
                .zip(&self.spec.cameras)
                .any(|((a, _), (b, _, _))| a != b)
        {
            let got: Vec<&str> = frame.images.iter().map(|(n, _)| n.as_str()).collect();
            let want: Vec<&str> = self.spec.cameras.iter().map(|c| c.0.as_str()).collect();
            return Err(DatasetError::invalid(
                &root,
                format!("frame has cameras {got:?}, the dataset records {want:?}"),
            ));
        }
        if self.spec.record_stage && frame.stage.is_none() {
            return Err(DatasetError::invalid(
                &root,
                "the dataset records observation.stage but the frame has no stage",
            ));
        }
        for ((_, img), w) in frame.images.into_iter().zip(&self.workers) {
            if w.push(img).map_err(|e| DatasetError::invalid(&root, e))? {
                self.stalls += 1;
            }
        }
        cur.states.push(frame.state);
        cur.actions.push(frame.action);
        cur.leaders.push(frame.leader_action);
        cur.wall.push(frame.wall_time);
        cur.stages.push(frame.stage.unwrap_or(0) as i64);
        Ok(())
    }

    fn save_episode(&mut self) -> Result<usize, DatasetError> {
        self.save_current(false)
    }

    fn save_failed_episode(&mut self) -> Result<usize, DatasetError> {
        self.save_current(true)
    }

    fn check_task(&self, task: &str) -> Result<(), String> {
        let saved = &self.tasks[..(self.info.total_tasks as usize).min(self.tasks.len())];
        if self.info.total_episodes == 0 || self.allow_new_task || saved.iter().any(|t| t == task) {
            return Ok(());
        }
        Err(format!(
            "{}: the dataset holds episodes of {}; recording {task:?} would make it a dataset of {} tasks. \
             Name the dataset's task in the session ([dataset] task = {:?}), record into another \
             [dataset] root, or add the task deliberately with `pact record --force`",
            self.root.display(),
            saved.iter().map(|t| format!("{t:?}")).collect::<Vec<_>>().join(", "),
            saved.len() + 1,
            saved.first().cloned().unwrap_or_default()
        ))
    }

    fn episode_list(&self) -> Vec<EpisodeSummary> {
        let failed = self.info.failed_episodes();
        self.lengths
            .iter()
            .enumerate()
            .map(|(i, n)| EpisodeSummary {
                index: i,
                frames: *n as usize,
                failed: failed.contains(&(i as u64)),
            })
            .collect()
    }

    fn delete_episode(&mut self, k: usize) -> Result<Deleted, DatasetError> {
        if self.current.is_some() {
            return Err(DatasetError::invalid(
                &self.root,
                "an episode is being recorded; stop recording before deleting one",
            ));
        }
        self.check_root()?;
        let done = delete::delete_locked(&self.root, k as u64)?;
        let info = Info::load(&self.root.join(INFO_PATH))?;
        let (tasks, stats, episodes) = Self::load_state(&self.root, &info)?;
        let (d, m, v) = Self::next_files(&info, &self.spec, &episodes);
        self.lengths = episodes.iter().map(|e| e.length).collect();
        self.info = info;
        self.tasks = tasks;
        self.stats = stats;
        self.next_data = d;
        self.next_meta = m;
        self.next_video = v;
        Ok(done)
    }

    fn discard_episode(&mut self) -> Result<(), DatasetError> {
        self.abort_current();
        Ok(())
    }

    fn totals(&self) -> (usize, usize) {
        (
            self.info.total_episodes as usize,
            self.info.total_frames as usize,
        )
    }

    fn take_notices(&mut self) -> Vec<String> {
        if self.notices_taken || self.recovery.is_clean() {
            return Vec::new();
        }
        self.notices_taken = true;
        self.recovery.lines()
    }

    fn finish(&mut self) -> Result<(), DatasetError> {
        if self.current.as_ref().is_some_and(|c| !c.actions.is_empty()) {
            tracing::warn!("finish(): discarding the unsaved episode in progress");
        }
        self.abort_current();
        let _ = std::fs::remove_dir(self.root.join(STAGING_DIR));
        Ok(())
    }
}
