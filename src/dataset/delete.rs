//! Deleting one episode from a v3.0 dataset. LeRobot needs `episode_index` 0..N-1 and a
//! global `index` without gaps, so every later episode is renumbered: the data and episodes
//! files holding the deleted episode or a later one are rewritten, its video files removed
//! (a video file other episodes share keeps the dead span), `stats.json` is re-aggregated
//! from the per-episode stats and `info.json` (totals, `failed_episodes`) is updated.
//!
//! Crash safety: every new file is first written under `.pact-delete/new/`, then a plan
//! (`.pact-delete/plan.json`: files to move in, files to remove) is written atomically. The
//! plan is the commit point: [`finish_interrupted`] (run by every open for writing and by
//! `pact dataset repair`) carries out a plan it finds, `info.json` last, or removes staged
//! files that have no plan (the dataset was not touched yet). The reader refuses a dataset
//! with an unfinished plan, naming the repair.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use arrow::array::{ArrayRef, BooleanArray};
use arrow::record_batch::RecordBatch;
use serde_json::json;

use super::atomic::{commit, read_parquet, write_bytes, write_parquet};
use super::columns::{i64_array, i64_values};
use super::episodes::{read_all_episodes, write_episodes_file, EpisodeMeta};
use super::info::{Info, INFO_PATH, STATS_PATH};
use super::lock::WriterLock;
use super::stats::{self, FeatureStats, Stats};
use super::DatasetError;

/// Scratch directory of a deletion in progress.
pub const DELETE_DIR: &str = ".pact-delete";
const PLAN: &str = "plan.json";

/// What a deletion did.
#[derive(Debug, Clone, PartialEq)]
pub struct Deleted {
    pub episode: u64,
    /// Frames the deleted episode had.
    pub frames: u64,
    /// It was tagged a failed demonstration.
    pub failed: bool,
    /// Later episodes renumbered (each moved down by one).
    pub renumbered: u64,
    pub episodes_left: u64,
    pub frames_left: u64,
}

impl std::fmt::Display for Deleted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "deleted episode {} ({} frames{}); {} later episode(s) renumbered; the dataset has {} episodes, {} frames",
            self.episode,
            self.frames,
            if self.failed { ", failed demonstration" } else { "" },
            self.renumbered,
            self.episodes_left,
            self.frames_left
        )
    }
}

/// Delete episode `k` of the dataset at `root`, taking its writer lock (`pact dataset delete`).
pub fn delete_episode(root: &Path, k: u64) -> Result<Deleted, DatasetError> {
    let _lock = WriterLock::acquire(root)?;
    finish_interrupted(root, &mut Vec::new())?;
    delete_locked(root, k)
}

/// An unfinished deletion's plan, if one was committed.
pub fn pending_plan(root: &Path) -> Option<PathBuf> {
    let p = root.join(DELETE_DIR).join(PLAN);
    p.exists().then_some(p)
}

fn rel(root: &Path, p: &Path) -> String {
    p.strip_prefix(root).unwrap_or(p).display().to_string()
}

/// Replace the int64 column `name` of `b` with `f` applied to each value.
fn map_i64(
    b: &RecordBatch,
    name: &str,
    path: &Path,
    f: impl Fn(i64) -> i64,
) -> Result<RecordBatch, DatasetError> {
    let Some(pos) = b.schema().index_of(name).ok() else {
        return Ok(b.clone());
    };
    let vals: Vec<i64> = i64_values(b, name, path)?.into_iter().map(f).collect();
    let mut cols: Vec<ArrayRef> = b.columns().to_vec();
    cols[pos] = i64_array(vals);
    RecordBatch::try_new(b.schema(), cols)
        .map_err(|e| DatasetError::invalid(path, format!("cannot renumber `{name}`: {e}")))
}

/// Per-episode stats of `episode_index` and `index` after renumbering (the rest is unchanged).
fn renumber_stats(stats: &mut Stats, ep: u64, from: u64, n: u64) {
    for (name, s) in stats.iter_mut() {
        let vals: Vec<f64> = match name.as_str() {
            "episode_index" => vec![ep as f64; n as usize],
            "index" => (from..from + n).map(|i| i as f64).collect(),
            _ => continue,
        };
        if let Some(new) = FeatureStats::from_rows(&vals, 1) {
            *s = new;
        }
    }
}

/// Delete episode `k`; the caller holds the writer lock and has finished any interrupted
/// deletion.
pub(crate) fn delete_locked(root: &Path, k: u64) -> Result<Deleted, DatasetError> {
    let done = plan_deletion(root, k)?;
    apply(root)?;
    Ok(done)
}

/// The first half of a deletion: write the new files under `.pact-delete/new/` and commit
/// the plan, without touching the dataset (the caller holds the writer lock). From here on
/// the deletion happens: [`finish_interrupted`] carries it out.
pub fn plan_deletion(root: &Path, k: u64) -> Result<Deleted, DatasetError> {
    let info_path = root.join(INFO_PATH);
    let info = Info::load(&info_path)?;
    let n = info.total_episodes;
    if k >= n {
        return Err(DatasetError::invalid(
            root,
            format!(
                "no episode {k}: the dataset has {n} (0..{})",
                n.saturating_sub(1)
            ),
        ));
    }
    if n == 1 {
        return Err(DatasetError::invalid(
            root,
            "episode 0 is the only episode: LeRobot cannot load an empty dataset; remove the folder instead",
        ));
    }
    let all = read_all_episodes(root, &info)?;
    if all.len() as u64 != n
        || all
            .iter()
            .enumerate()
            .any(|(i, (_, e))| e.episode_index != i as u64)
    {
        return Err(DatasetError::invalid(
            &info_path,
            format!(
                "the episode table does not match info.json; run `pact dataset repair {}` first",
                root.display()
            ),
        ));
    }
    let gone = all[k as usize].1.clone();
    let len = gone.length;
    let scratch = root.join(DELETE_DIR);
    if scratch.exists() {
        std::fs::remove_dir_all(&scratch).map_err(|e| DatasetError::io(&scratch, e))?;
    }
    let staged = |p: &Path| scratch.join("new").join(rel(root, p));
    let mut replace: Vec<String> = Vec::new();
    let mut remove: Vec<String> = Vec::new();

    // data files holding episode k or a later one
    let data_files: BTreeSet<PathBuf> = all[k as usize..]
        .iter()
        .map(|(_, e)| info.data_file(root, e.data_chunk, e.data_file))
        .collect();
    for path in &data_files {
        let table = read_parquet(path)?;
        let b = table.concat(path)?;
        let eps = i64_values(&b, "episode_index", path)?;
        let keep = BooleanArray::from(eps.iter().map(|e| *e != k as i64).collect::<Vec<_>>());
        let b = arrow::compute::filter_record_batch(&b, &keep)
            .map_err(|e| DatasetError::invalid(path, format!("cannot drop episode {k}: {e}")))?;
        if b.num_rows() == 0 {
            remove.push(rel(root, path));
            continue;
        }
        let k = k as i64;
        let b = map_i64(&b, "episode_index", path, |e| if e > k { e - 1 } else { e })?;
        let to = gone.dataset_to_index as i64;
        let b = map_i64(
            &b,
            "index",
            path,
            |i| if i >= to { i - len as i64 } else { i },
        )?;
        let kv: Vec<(String, String)> = table
            .kv
            .into_iter()
            .filter(|(key, _)| key != "ARROW:schema")
            .collect();
        write_parquet(&staged(path), &b, (!kv.is_empty()).then_some(kv))?;
        replace.push(rel(root, path));
    }

    // episodes files, renumbered rows
    let mut kept: Vec<EpisodeMeta> = Vec::new();
    let mut by_file: BTreeMap<PathBuf, Vec<EpisodeMeta>> = BTreeMap::new();
    let mut touched: BTreeSet<PathBuf> = BTreeSet::new();
    for (file, e) in &all {
        let mut e = e.clone();
        if e.episode_index >= k {
            touched.insert(file.clone());
        }
        if e.episode_index == k {
            continue;
        }
        if e.episode_index > k {
            e.episode_index -= 1;
            e.dataset_from_index -= len;
            e.dataset_to_index -= len;
            if let Some(s) = e.stats.as_mut() {
                renumber_stats(s, e.episode_index, e.dataset_from_index, e.length);
            }
        }
        by_file.entry(file.clone()).or_default().push(e.clone());
        kept.push(e);
    }
    for file in &touched {
        match by_file.get(file) {
            Some(rows) => {
                write_episodes_file(&staged(file), rows)?;
                replace.push(rel(root, file));
            }
            None => remove.push(rel(root, file)),
        }
    }

    // videos only episode k used
    for v in &gone.videos {
        let shared = kept.iter().any(|e| {
            e.videos
                .iter()
                .any(|w| w.key == v.key && w.chunk == v.chunk && w.file == v.file)
        });
        if !shared {
            remove.push(rel(root, &info.video_file(root, &v.key, v.chunk, v.file)));
        }
    }

    // stats.json from the remaining episodes' own stats
    let per: Option<Vec<&Stats>> = kept.iter().map(|e| e.stats.as_ref()).collect();
    match per {
        Some(p) => {
            let text = serde_json::to_string_pretty(&stats::to_json(&stats::aggregate(&p)))
                .unwrap_or_default();
            write_bytes(&staged(&root.join(STATS_PATH)), text.as_bytes())?;
            replace.push(STATS_PATH.to_string());
        }
        None => {
            let _ = std::fs::remove_dir_all(&scratch);
            return Err(DatasetError::invalid(
                root,
                "some episodes have no per-episode stats in meta/episodes, so stats.json cannot be rebuilt without them; nothing was deleted",
            ));
        }
    }

    // info.json: totals and the failed-demonstration tags, renumbered
    let was_failed = info.failed_episodes().contains(&k);
    let mut new_info = info.clone();
    new_info.total_episodes -= 1;
    new_info.total_frames -= len;
    new_info.set_failed_episodes(
        info.failed_episodes()
            .into_iter()
            .filter(|e| *e != k)
            .map(|e| if e > k { e - 1 } else { e })
            .collect(),
    );
    write_bytes(&staged(&info_path), new_info.to_pretty().as_bytes())?;

    let plan = json!({"episode": k, "replace": replace, "remove": remove});
    write_bytes(&scratch.join(PLAN), plan.to_string().as_bytes())?;
    Ok(Deleted {
        episode: k,
        frames: len,
        failed: was_failed,
        renumbered: n - k - 1,
        episodes_left: new_info.total_episodes,
        frames_left: new_info.total_frames,
    })
}

/// Carry out the committed plan: staged files in (`info.json` last), old ones out. Each step
/// can be repeated, so an interrupted apply is finished by running it again.
fn apply(root: &Path) -> Result<u64, DatasetError> {
    let scratch = root.join(DELETE_DIR);
    let plan_path = scratch.join(PLAN);
    let text = std::fs::read_to_string(&plan_path).map_err(|e| DatasetError::io(&plan_path, e))?;
    let plan: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| DatasetError::invalid(&plan_path, format!("not a deletion plan: {e}")))?;
    let list = |key: &str| -> Vec<String> {
        plan.get(key)
            .and_then(|v| v.as_array())
            .map(|a| {
                a.iter()
                    .filter_map(|s| s.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default()
    };
    let move_in = |r: &str| -> Result<(), DatasetError> {
        let from = scratch.join("new").join(r);
        if from.exists() {
            commit(&from, &root.join(r))?;
        }
        Ok(())
    };
    for r in list("replace") {
        move_in(&r)?;
    }
    for r in list("remove") {
        let p = root.join(&r);
        match std::fs::remove_file(&p) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(DatasetError::io(&p, e)),
        }
    }
    move_in(INFO_PATH)?;
    std::fs::remove_dir_all(&scratch).map_err(|e| DatasetError::io(&scratch, e))?;
    Ok(plan.get("episode").and_then(|v| v.as_u64()).unwrap_or(0))
}

/// Finish a deletion a crash interrupted (its plan was committed) or drop one that had not
/// got that far; one line per action in `log`. The caller holds the writer lock.
pub fn finish_interrupted(root: &Path, log: &mut Vec<String>) -> Result<(), DatasetError> {
    let scratch = root.join(DELETE_DIR);
    if pending_plan(root).is_some() {
        let k = apply(root)?;
        log.push(format!(
            "finished deleting episode {k} (the deletion was interrupted after it was committed)"
        ));
    } else if scratch.exists() {
        std::fs::remove_dir_all(&scratch).map_err(|e| DatasetError::io(&scratch, e))?;
        log.push(format!(
            "removed {} (an episode deletion interrupted before it changed anything)",
            scratch.display()
        ));
    }
    Ok(())
}
