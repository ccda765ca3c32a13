//! Crash recovery. `meta/info.json` is the commit record: an episode exists once info.json
//! counts it. What a killed writer leaves beyond that (temp files, staged frames, data, video
//! and episodes files of the episode being saved, an unused new task) is removed when the
//! dataset is reopened for writing. Episodes info.json counts but whose files are missing or
//! broken are never dropped silently: reopening refuses, and `pact dataset repair`
//! ([`Mode::Repair`]) rolls info.json back to the intact episodes. Both return a
//! [`RecoveryReport`] of what was kept and what was dropped.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::{Path, PathBuf};

use arrow::array::BooleanArray;
use arrow::compute::filter_record_batch;

use super::atomic::{read_parquet, write_bytes, write_parquet, TMP_SUFFIX};
use super::check::{claimed_rows, episode_problem};
use super::columns::i64_values;
use super::episodes::EpisodeMeta;
use super::episodes::{episode_files, read_episodes_file, sorted_nested, write_episodes_file};
use super::info::{Info, INFO_PATH, STATS_PATH};
use super::stats::{self, Stats};
use super::tasks::{read_tasks, write_tasks};
use super::DatasetError;

/// Where the writer stages the episode in progress.
pub const STAGING_DIR: &str = ".pact-staging";
/// Present while the first episode of a new dataset is being saved (before info.json exists).
pub const CREATING_MARKER: &str = ".pact-creating";

/// What recovery may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Reopening for writing: remove only what no counted episode uses; refuse (changing
    /// nothing) if a counted episode is missing or broken.
    Reopen,
    /// `pact dataset repair`: also roll info.json back to the intact counted episodes.
    Repair,
}

/// What recovery kept and dropped.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecoveryReport {
    pub root: PathBuf,
    pub kept_episodes: u64,
    pub kept_frames: u64,
    /// Counted episodes given up because their files are missing or broken (repair only).
    pub dropped_episodes: Vec<u64>,
    /// One line per file removed or rewritten, and per correction of info.json.
    pub actions: Vec<String>,
}

impl RecoveryReport {
    /// Nothing had to be done.
    pub fn is_clean(&self) -> bool {
        self.actions.is_empty() && self.dropped_episodes.is_empty()
    }

    /// One summary line then one line per action.
    pub fn lines(&self) -> Vec<String> {
        let mut out = vec![if self.is_clean() {
            format!(
                "{}: consistent, {} episode(s) / {} frame(s); nothing to repair",
                self.root.display(),
                self.kept_episodes,
                self.kept_frames
            )
        } else {
            let dropped = if self.dropped_episodes.is_empty() {
                "no saved episode dropped".to_string()
            } else {
                format!(
                    "dropped saved episode(s) {}",
                    self.dropped_episodes
                        .iter()
                        .map(|k| k.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            };
            format!(
                "{}: kept {} episode(s) / {} frame(s); {dropped}; {} leftover(s) removed or corrected:",
                self.root.display(),
                self.kept_episodes,
                self.kept_frames,
                self.actions.len()
            )
        }];
        out.extend(self.actions.iter().map(|a| format!("  {a}")));
        out
    }
}

impl fmt::Display for RecoveryReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.lines().join("\n"))
    }
}

fn remove(path: &Path, what: &str, log: &mut Vec<String>) -> Result<(), DatasetError> {
    let r = if path.is_dir() {
        std::fs::remove_dir_all(path)
    } else {
        std::fs::remove_file(path)
    };
    r.map_err(|e| DatasetError::io(path, e))?;
    log.push(format!("removed {what} {}", path.display()));
    Ok(())
}

fn tmp_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            tmp_files(&p, out);
        } else if p.to_string_lossy().ends_with(TMP_SUFFIX) {
            out.push(p);
        }
    }
}

/// Remove the staging directory and half-written temp files (never part of a dataset).
pub(crate) fn remove_scratch(root: &Path, log: &mut Vec<String>) -> Result<(), DatasetError> {
    let staging = root.join(STAGING_DIR);
    if staging.exists() {
        remove(&staging, "the unsaved episode in progress at", log)?;
    }
    let mut tmps = Vec::new();
    for d in ["meta", "data", "videos"] {
        tmp_files(&root.join(d), &mut tmps);
    }
    for t in tmps {
        remove(&t, "half-written file", log)?;
    }
    Ok(())
}

/// Keep only the rows of episodes `< keep` in a data file holding several episodes.
fn truncate_data_file(path: &Path, keep: u64, log: &mut Vec<String>) -> Result<(), DatasetError> {
    let t = read_parquet(path)?;
    let b = t.concat(path)?;
    let ep = i64_values(&b, "episode_index", path)?;
    let mask: BooleanArray = ep
        .iter()
        .map(|e| Some(*e >= 0 && (*e as u64) < keep))
        .collect();
    let kept = filter_record_batch(&b, &mask)
        .map_err(|e| DatasetError::invalid(path, format!("cannot filter rows: {e}")))?;
    let dropped = b.num_rows() - kept.num_rows();
    write_parquet(path, &kept, Some(t.kv.clone()))?;
    log.push(format!(
        "removed {dropped} row(s) of dropped episodes from {}",
        path.display()
    ));
    Ok(())
}

/// Bring the dataset at `root` back to its last committed state (see [`Mode`]). Returns the
/// corrected info and the report. In [`Mode::Reopen`] nothing is modified when it fails.
pub fn recover(
    root: &Path,
    mut info: Info,
    mode: Mode,
) -> Result<(Info, RecoveryReport), DatasetError> {
    let ipath = root.join(INFO_PATH);
    let committed = info.total_episodes;
    // every episode row, per file; an unreadable episodes file counts as missing rows
    let mut rows: Vec<(PathBuf, EpisodeMeta)> = Vec::new();
    let mut bad_files: Vec<(PathBuf, String)> = Vec::new();
    for f in episode_files(root)? {
        match read_episodes_file(&f, &info) {
            Ok(r) => rows.extend(r.into_iter().map(|e| (f.clone(), e))),
            Err(e) => bad_files.push((f, e.to_string())),
        }
    }
    let mut counted: Vec<&EpisodeMeta> = rows
        .iter()
        .map(|(_, e)| e)
        .filter(|e| e.episode_index < committed)
        .collect();
    counted.sort_by_key(|e| e.episode_index);
    let all: Vec<&EpisodeMeta> = rows.iter().map(|(_, e)| e).collect();
    let claimed = claimed_rows(root, &info, &all);
    // the longest prefix of counted episodes whose rows and files are intact
    let mut file_rows = BTreeMap::new();
    let mut intact = 0u64;
    let mut frames = 0u64;
    let mut why: Option<String> = None;
    for e in &counted {
        match episode_problem(root, &info, e, intact, frames, &claimed, &mut file_rows) {
            None => {
                intact += 1;
                frames += e.length;
            }
            Some(m) => {
                why = Some(m);
                break;
            }
        }
    }
    if why.is_none() && intact < committed {
        why = Some(format!(
            "{} counts {committed} episode(s) but meta/episodes holds {intact}",
            ipath.display()
        ));
    }
    if let (None, Some((f, m))) = (&why, bad_files.first()) {
        why = Some(format!("{}: {m}", f.display()));
    }
    let frames_wrong = why.is_none() && frames != info.total_frames;
    if frames_wrong {
        why = Some(format!(
            "{}: total_frames is {} but the episodes hold {frames}",
            ipath.display(),
            info.total_frames
        ));
    }
    if let (Some(m), Mode::Reopen) = (&why, mode) {
        let dropped = committed.saturating_sub(intact);
        return Err(DatasetError::invalid(
            root,
            format!(
                "the dataset is inconsistent, not opened for writing: {m}. \
                 Fix: `pact dataset repair {}` keeps the {intact} intact episode(s) ({frames} frames){}",
                root.display(),
                if dropped > 0 {
                    format!(" and drops {dropped} that info.json counts")
                } else {
                    " and corrects info.json".into()
                }
            ),
        ));
    }

    if mode == Mode::Repair && intact == 0 && committed > 0 {
        return Err(DatasetError::invalid(
            root,
            format!(
                "none of the {committed} episode(s) info.json counts is intact ({}); there is \
                 nothing to keep: delete the folder",
                why.as_deref().unwrap_or("unknown")
            ),
        ));
    }
    let mut scratch = Vec::new();
    remove_scratch(root, &mut scratch)?;
    let mut log = Vec::new();
    for (f, m) in &bad_files {
        remove(f, &format!("unreadable episode metadata ({m}):"), &mut log)?;
    }
    // episodes files holding rows beyond the intact prefix
    let files: BTreeSet<PathBuf> = rows.iter().map(|(f, _)| f.clone()).collect();
    let mut kept: Vec<EpisodeMeta> = Vec::new();
    for f in files {
        let here: Vec<&EpisodeMeta> = rows
            .iter()
            .filter(|(p, _)| *p == f)
            .map(|(_, e)| e)
            .collect();
        let keep: Vec<EpisodeMeta> = here
            .iter()
            .filter(|e| e.episode_index < intact)
            .map(|e| (*e).clone())
            .collect();
        if keep.is_empty() {
            let idx: Vec<String> = here.iter().map(|e| e.episode_index.to_string()).collect();
            remove(
                &f,
                &format!("metadata of unsaved episode(s) {}:", idx.join(", ")),
                &mut log,
            )?;
        } else if keep.len() < here.len() {
            write_episodes_file(&f, &keep)?;
            log.push(format!(
                "dropped {} unsaved episode row(s) from {}",
                here.len() - keep.len(),
                f.display()
            ));
        }
        kept.extend(keep);
    }
    kept.sort_by_key(|e| e.episode_index);
    let dropped_episodes: Vec<u64> = (intact..committed).collect();
    if intact < committed || frames_wrong {
        log.push(format!(
            "{} counted {committed} episode(s) / {} frame(s); corrected to {intact} / {frames}{}",
            ipath.display(),
            info.total_frames,
            why.as_deref()
                .map(|w| format!(" ({w})"))
                .unwrap_or_default()
        ));
        info.total_episodes = intact;
        info.total_frames = frames;
    }
    // data and video files no kept episode points to; shared files lose the dropped rows
    let data_used: BTreeSet<PathBuf> = kept
        .iter()
        .map(|e| info.data_file(root, e.data_chunk, e.data_file))
        .collect();
    for f in sorted_nested(&root.join("data"), "parquet")? {
        if !data_used.contains(&f) {
            remove(&f, "frames of an unsaved or dropped episode:", &mut log)?;
        } else if claimed.get(&f).copied()
            != Some(
                kept.iter()
                    .filter(|e| info.data_file(root, e.data_chunk, e.data_file) == f)
                    .map(|e| e.length)
                    .sum::<u64>(),
            )
        {
            truncate_data_file(&f, intact, &mut log)?;
        }
    }
    for (key, feat) in info.visual_features() {
        if feat.dtype != "video" {
            continue;
        }
        let used: BTreeSet<PathBuf> = kept
            .iter()
            .flat_map(|e| e.videos.iter().filter(|v| &v.key == key))
            .map(|v| info.video_file(root, key, v.chunk, v.file))
            .collect();
        for f in sorted_nested(&root.join("videos").join(key), "mp4")? {
            if !used.contains(&f) {
                remove(&f, "video of an unsaved or dropped episode:", &mut log)?;
            }
        }
    }
    let report = |mut log: Vec<String>| {
        scratch.append(&mut log);
        RecoveryReport {
            root: root.to_path_buf(),
            kept_episodes: intact,
            kept_frames: frames,
            dropped_episodes: dropped_episodes.clone(),
            actions: scratch,
        }
    };
    // staging and temp files alone do not touch the metadata
    if log.is_empty() {
        return Ok((info, report(log)));
    }
    // tasks appended by the lost episodes
    let mut tasks = read_tasks(root)?;
    let used_tasks = kept
        .iter()
        .flat_map(|e| e.tasks.iter())
        .collect::<BTreeSet<_>>();
    while tasks.len() as u64 > info.total_tasks
        && tasks.last().is_some_and(|t| !used_tasks.contains(t))
    {
        let t = tasks.pop().unwrap_or_default();
        log.push(format!(
            "removed task {t:?} that only an unsaved episode used"
        ));
    }
    write_tasks(root, &tasks)?;
    info.total_tasks = tasks.len() as u64;
    // stats from the kept episodes
    let per_ep: Option<Vec<&Stats>> = kept.iter().map(|e| e.stats.as_ref()).collect();
    if let Some(per_ep) = per_ep {
        let text = if per_ep.is_empty() {
            "{}".to_string()
        } else {
            let agg = stats::aggregate(&per_ep);
            serde_json::to_string_pretty(&stats::to_json(&agg)).unwrap_or_default()
        };
        write_bytes(&root.join(STATS_PATH), text.as_bytes())?;
        log.push(format!(
            "rebuilt {} from {} episode(s)",
            root.join(STATS_PATH).display(),
            kept.len()
        ));
    }
    write_bytes(&ipath, info.to_pretty().as_bytes())?;
    Ok((info, report(log)))
}
