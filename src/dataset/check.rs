//! Cheap consistency checks of what `meta/info.json` counts against the files on disk: the
//! episode rows, the totals, that every data and video file a counted episode needs exists,
//! that data parquet footers read and that their row counts match. Footers only, no rows:
//! `pact dataset info` and opening for writing run them; `validate` reads everything.

use std::collections::BTreeMap;
use std::fmt;
use std::fs::File;
use std::path::{Path, PathBuf};

use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use super::episodes::EpisodeMeta;
use super::info::{Info, INFO_PATH};
use super::DatasetError;

/// One mismatch between the metadata and the files.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    pub path: PathBuf,
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.message)
    }
}

/// Rows of a parquet file from its footer; a missing or truncated file is an error naming it.
pub fn footer_rows(path: &Path) -> Result<u64, DatasetError> {
    let file = File::open(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => DatasetError::invalid(path, "missing"),
        _ => DatasetError::io(path, e),
    })?;
    let b = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| {
        DatasetError::invalid(
            path,
            format!("not a readable parquet file ({e}); it is probably truncated"),
        )
    })?;
    Ok(b.metadata().file_metadata().num_rows().max(0) as u64)
}

/// Why episode `e` (the `k`-th counted one, expected to start at global row `from`) cannot be
/// used, looking at its row and its files. `file_rows` caches footer row counts and
/// `claimed` is what all episode rows say each data file holds.
pub(crate) fn episode_problem(
    root: &Path,
    info: &Info,
    e: &EpisodeMeta,
    k: u64,
    from: u64,
    claimed: &BTreeMap<PathBuf, u64>,
    file_rows: &mut BTreeMap<PathBuf, Result<u64, String>>,
) -> Option<String> {
    if e.episode_index != k {
        return Some(format!("episode {k} has no row in meta/episodes"));
    }
    if e.length == 0 {
        return Some(format!("episode {k} is empty"));
    }
    if e.dataset_from_index != from || e.dataset_to_index != from + e.length {
        return Some(format!(
            "episode {k} covers rows [{}, {}) but should cover [{from}, {})",
            e.dataset_from_index,
            e.dataset_to_index,
            from + e.length
        ));
    }
    let data = info.data_file(root, e.data_chunk, e.data_file);
    let rows = file_rows
        .entry(data.clone())
        .or_insert_with(|| footer_rows(&data).map_err(|e| e.to_string()))
        .clone();
    match rows {
        Err(m) => return Some(format!("episode {k}: {m}")),
        Ok(n) => {
            let want = claimed.get(&data).copied().unwrap_or(0);
            if n != want {
                return Some(format!(
                    "episode {k}: {} holds {n} rows but meta/episodes gives its episodes {want}",
                    data.display()
                ));
            }
        }
    }
    for v in &e.videos {
        let p = info.video_file(root, &v.key, v.chunk, v.file);
        if !p.is_file() {
            return Some(format!("episode {k}: {} is missing", p.display()));
        }
    }
    None
}

/// Rows each data file should hold according to the episode rows given.
pub(crate) fn claimed_rows(
    root: &Path,
    info: &Info,
    rows: &[&EpisodeMeta],
) -> BTreeMap<PathBuf, u64> {
    let mut m = BTreeMap::new();
    for e in rows {
        *m.entry(info.data_file(root, e.data_chunk, e.data_file))
            .or_insert(0) += e.length;
    }
    m
}

/// Problems with the episodes info.json counts (`episode_index < total_episodes`); rows
/// beyond are an unfinished save's leftovers and not checked here. Empty = consistent.
pub fn check_counted(root: &Path, info: &Info, episodes: &[EpisodeMeta]) -> Vec<Problem> {
    let ipath = root.join(INFO_PATH);
    let mut out = Vec::new();
    let mut counted: Vec<&EpisodeMeta> = episodes
        .iter()
        .filter(|e| e.episode_index < info.total_episodes)
        .collect();
    counted.sort_by_key(|e| e.episode_index);
    if counted.len() as u64 != info.total_episodes {
        out.push(Problem {
            path: ipath.clone(),
            message: format!(
                "counts {} episode(s) but meta/episodes holds {} of them",
                info.total_episodes,
                counted.len()
            ),
        });
    }
    let claimed = claimed_rows(root, info, &counted);
    let mut file_rows = BTreeMap::new();
    let mut from = 0;
    for (k, e) in counted.iter().enumerate() {
        if let Some(m) = episode_problem(root, info, e, k as u64, from, &claimed, &mut file_rows) {
            out.push(Problem {
                path: root.join("meta/episodes"),
                message: m,
            });
        }
        from += e.length;
    }
    let frames: u64 = counted.iter().map(|e| e.length).sum();
    if frames != info.total_frames {
        out.push(Problem {
            path: ipath,
            message: format!(
                "total_frames is {} but the episodes hold {frames}",
                info.total_frames
            ),
        });
    }
    out
}
