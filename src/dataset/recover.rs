//! Crash recovery. `meta/info.json` is the commit record: an episode exists once info.json
//! counts it. Everything a killed writer left beyond that (temp files, staged frames, data,
//! video and episodes files of the episode in progress, an unused new task) is removed, and
//! the aggregated stats are rebuilt from the committed episodes. Each action is reported.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use super::atomic::{write_bytes, TMP_SUFFIX};
use super::episodes::{read_all_episodes, sorted_nested, write_episodes_file, EpisodeMeta};
use super::info::{Info, INFO_PATH, STATS_PATH};
use super::stats::{self, Stats};
use super::tasks::{read_tasks, write_tasks};
use super::DatasetError;

/// Where the writer stages the episode in progress.
pub const STAGING_DIR: &str = ".pact-staging";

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

/// Bring the dataset at `root` back to its last committed state. Returns the corrected
/// info (unchanged unless info.json claimed episodes that do not exist) and what was done.
pub fn recover(root: &Path, mut info: Info) -> Result<(Info, Vec<String>), DatasetError> {
    let mut log = Vec::new();
    let staging = root.join(STAGING_DIR);
    if staging.exists() {
        remove(&staging, "the unsaved episode in progress at", &mut log)?;
    }
    let mut tmps = Vec::new();
    for d in ["meta", "data", "videos"] {
        tmp_files(&root.join(d), &mut tmps);
    }
    for t in tmps {
        remove(&t, "half-written file", &mut log)?;
    }

    let committed = info.total_episodes;
    let all = read_all_episodes(root, &info)?;
    // episodes files holding uncommitted rows
    let files: BTreeSet<PathBuf> = all.iter().map(|(f, _)| f.clone()).collect();
    let mut kept: Vec<EpisodeMeta> = Vec::new();
    for f in files {
        let rows: Vec<&EpisodeMeta> = all
            .iter()
            .filter(|(p, _)| *p == f)
            .map(|(_, e)| e)
            .collect();
        let keep: Vec<EpisodeMeta> = rows
            .iter()
            .filter(|e| e.episode_index < committed)
            .map(|e| (*e).clone())
            .collect();
        if keep.is_empty() {
            remove(&f, "episode metadata of an unsaved episode:", &mut log)?;
        } else if keep.len() < rows.len() {
            write_episodes_file(&f, &keep)?;
            log.push(format!(
                "dropped {} uncommitted episode row(s) from {}",
                rows.len() - keep.len(),
                f.display()
            ));
        }
        kept.extend(keep);
    }
    kept.sort_by_key(|e| e.episode_index);
    let mut changed = !log.is_empty();
    // info.json claims more episodes than exist (LeRobot's crash mode): roll info back to
    // the contiguous prefix that really exists
    let contiguous = kept
        .iter()
        .enumerate()
        .take_while(|(i, e)| e.episode_index == *i as u64)
        .count();
    if (contiguous as u64) < committed {
        kept.truncate(contiguous);
        let frames: u64 = kept.iter().map(|e| e.length).sum();
        log.push(format!(
            "{} counted {} episode(s) / {} frame(s) but only {} episode(s) / {} frame(s) exist; corrected",
            root.join(INFO_PATH).display(),
            committed,
            info.total_frames,
            contiguous,
            frames
        ));
        info.total_episodes = contiguous as u64;
        info.total_frames = frames;
        changed = true;
    }
    // data and video files no committed episode points to
    let data_used: BTreeSet<PathBuf> = kept
        .iter()
        .map(|e| info.data_file(root, e.data_chunk, e.data_file))
        .collect();
    for f in sorted_nested(&root.join("data"), "parquet")? {
        if !data_used.contains(&f) {
            remove(&f, "frames of an unsaved episode:", &mut log)?;
            changed = true;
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
                remove(&f, "video of an unsaved episode:", &mut log)?;
                changed = true;
            }
        }
    }
    if !changed {
        return Ok((info, log));
    }
    // tasks appended by the lost episode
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
            "removed task {t:?} that only the unsaved episode used"
        ));
    }
    write_tasks(root, &tasks)?;
    info.total_tasks = tasks.len() as u64;
    // stats from the committed episodes
    let per_ep: Option<Vec<&Stats>> = kept.iter().map(|e| e.stats.as_ref()).collect();
    if let Some(per_ep) = per_ep {
        let agg = stats::aggregate(&per_ep);
        let text = serde_json::to_string_pretty(&stats::to_json(&agg)).unwrap_or_default();
        write_bytes(&root.join(STATS_PATH), text.as_bytes())?;
        log.push(format!(
            "rebuilt {} from {} episode(s)",
            root.join(STATS_PATH).display(),
            kept.len()
        ));
    }
    write_bytes(&root.join(INFO_PATH), info.to_pretty().as_bytes())?;
    Ok((info, log))
}
