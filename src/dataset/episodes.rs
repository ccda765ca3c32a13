//! `meta/episodes/chunk-C/file-F.parquet`: one row per episode with its length, global row
//! range, data/video file locations and per-episode statistics (`stats/<feature>/<stat>`).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::ArrayRef;
use arrow::datatypes::{Field, Schema};
use arrow::record_batch::RecordBatch;

use super::atomic::{read_parquet, write_parquet};
use super::columns::{
    chw111_list, f64_array, f64_flattened, f64_list, f64_values, i64_array, i64_list, i64_values,
    string_list, string_lists,
};
use super::info::{Info, EPISODES_DIR};
use super::stats::{FeatureStats, Stats, STAT_KEYS};
use super::DatasetError;

/// Where one camera's frames of an episode live.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoSpan {
    pub key: String,
    pub chunk: u64,
    pub file: u64,
    pub from_timestamp: f64,
    pub to_timestamp: f64,
}

/// One row of the episodes table.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeMeta {
    pub episode_index: u64,
    pub tasks: Vec<String>,
    pub length: u64,
    pub data_chunk: u64,
    pub data_file: u64,
    pub dataset_from_index: u64,
    pub dataset_to_index: u64,
    pub videos: Vec<VideoSpan>,
    pub meta_chunk: u64,
    pub meta_file: u64,
    /// Per-episode stats (absent in files written without `stats/*` columns).
    pub stats: Option<Stats>,
}

/// Write the rows of one episodes file atomically.
pub fn write_episodes_file(path: &Path, rows: &[EpisodeMeta]) -> Result<(), DatasetError> {
    let Some(first) = rows.first() else {
        return Err(DatasetError::invalid(
            path,
            "refusing to write an empty episodes file",
        ));
    };
    let mut fields: Vec<Field> = Vec::new();
    let mut cols: Vec<ArrayRef> = Vec::new();
    let mut push = |name: &str, a: ArrayRef| {
        fields.push(Field::new(name, a.data_type().clone(), true));
        cols.push(a);
    };
    let u = |f: &dyn Fn(&EpisodeMeta) -> u64| i64_array(rows.iter().map(|r| f(r) as i64).collect());
    push("episode_index", u(&|r| r.episode_index));
    push(
        "tasks",
        string_list(&rows.iter().map(|r| r.tasks.clone()).collect::<Vec<_>>()),
    );
    push("length", u(&|r| r.length));
    push("data/chunk_index", u(&|r| r.data_chunk));
    push("data/file_index", u(&|r| r.data_file));
    push("dataset_from_index", u(&|r| r.dataset_from_index));
    push("dataset_to_index", u(&|r| r.dataset_to_index));
    for (vi, span) in first.videos.iter().enumerate() {
        let get = |r: &EpisodeMeta| r.videos.get(vi).cloned();
        let spans: Vec<VideoSpan> = rows
            .iter()
            .map(|r| get(r).filter(|s| s.key == span.key))
            .collect::<Option<_>>()
            .ok_or_else(|| {
                DatasetError::invalid(path, "episodes disagree on their video features")
            })?;
        let k = &span.key;
        push(
            &format!("videos/{k}/chunk_index"),
            i64_array(spans.iter().map(|s| s.chunk as i64).collect()),
        );
        push(
            &format!("videos/{k}/file_index"),
            i64_array(spans.iter().map(|s| s.file as i64).collect()),
        );
        push(
            &format!("videos/{k}/from_timestamp"),
            f64_array(spans.iter().map(|s| s.from_timestamp).collect()),
        );
        push(
            &format!("videos/{k}/to_timestamp"),
            f64_array(spans.iter().map(|s| s.to_timestamp).collect()),
        );
    }
    if let Some(stats) = &first.stats {
        for (fi, (name, fs)) in stats.iter().enumerate() {
            let all: Vec<&FeatureStats> = rows
                .iter()
                .map(|r| {
                    r.stats
                        .as_ref()
                        .and_then(|s| s.get(fi))
                        .filter(|(n, _)| n == name)
                        .map(|(_, s)| s)
                })
                .collect::<Option<_>>()
                .ok_or_else(|| {
                    DatasetError::invalid(path, "episodes disagree on their stats features")
                })?;
            for key in STAT_KEYS {
                let col = if key == "count" {
                    i64_list(&all.iter().map(|s| vec![s.count as i64]).collect::<Vec<_>>())
                } else {
                    let v: Vec<Vec<f64>> = all.iter().map(|s| s.values(key)).collect();
                    if fs.image {
                        chw111_list(&v)
                    } else {
                        f64_list(&v)
                    }
                };
                push(&format!("stats/{name}/{key}"), col);
            }
        }
    }
    push("meta/episodes/chunk_index", u(&|r| r.meta_chunk));
    push("meta/episodes/file_index", u(&|r| r.meta_file));
    let batch = RecordBatch::try_new(Arc::new(Schema::new(fields)), cols)
        .map_err(|e| DatasetError::invalid(path, format!("cannot build episodes table: {e}")))?;
    write_parquet(path, &batch, None)
}

/// Every `meta/episodes/*/*.parquet` in the sorted order LeRobot loads them.
pub fn episode_files(root: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    sorted_nested(&root.join(EPISODES_DIR), "parquet")
}

/// `dir/*/*.<ext>`, sorted by path.
pub fn sorted_nested(dir: &Path, ext: &str) -> Result<Vec<PathBuf>, DatasetError> {
    let mut out = Vec::new();
    let Ok(chunks) = std::fs::read_dir(dir) else {
        return Ok(out);
    };
    for c in chunks {
        let c = c.map_err(|e| DatasetError::io(dir, e))?.path();
        if !c.is_dir() {
            continue;
        }
        for f in std::fs::read_dir(&c).map_err(|e| DatasetError::io(&c, e))? {
            let f = f.map_err(|e| DatasetError::io(&c, e))?.path();
            if f.extension().and_then(|e| e.to_str()) == Some(ext) {
                out.push(f);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Read one episodes file.
pub fn read_episodes_file(path: &Path, info: &Info) -> Result<Vec<EpisodeMeta>, DatasetError> {
    let table = read_parquet(path)?;
    let b = table.concat(path)?;
    let n = b.num_rows();
    let opt_u = |name: &str| -> Result<Vec<u64>, DatasetError> {
        if b.column_by_name(name).is_none() {
            return Ok(vec![0; n]);
        }
        Ok(i64_values(&b, name, path)?
            .into_iter()
            .map(|v| v.max(0) as u64)
            .collect())
    };
    let req_u = |name: &str| -> Result<Vec<u64>, DatasetError> {
        let v = i64_values(&b, name, path)?;
        if let Some(bad) = v.iter().find(|x| **x < 0) {
            return Err(DatasetError::invalid(
                path,
                format!("column `{name}` has negative value {bad}"),
            ));
        }
        Ok(v.into_iter().map(|x| x as u64).collect())
    };
    let ep = req_u("episode_index")?;
    let length = req_u("length")?;
    let from = req_u("dataset_from_index")?;
    let to = req_u("dataset_to_index")?;
    let dchunk = opt_u("data/chunk_index")?;
    let dfile = opt_u("data/file_index")?;
    let mchunk = opt_u("meta/episodes/chunk_index")?;
    let mfile = opt_u("meta/episodes/file_index")?;
    let tasks = if b.column_by_name("tasks").is_some() {
        string_lists(&b, "tasks", path)?
    } else {
        vec![Vec::new(); n]
    };
    let mut videos: Vec<Vec<VideoSpan>> = vec![Vec::new(); n];
    for (key, f) in info.visual_features() {
        if f.dtype != "video" {
            continue;
        }
        let c = |s: &str| format!("videos/{key}/{s}");
        let chunk = req_u(&c("chunk_index"))?;
        let file = req_u(&c("file_index"))?;
        let from_ts = f64_values(&b, &c("from_timestamp"), path)?;
        let to_ts = f64_values(&b, &c("to_timestamp"), path)?;
        for i in 0..n {
            videos[i].push(VideoSpan {
                key: key.clone(),
                chunk: chunk[i],
                file: file[i],
                from_timestamp: from_ts[i],
                to_timestamp: to_ts[i],
            });
        }
    }
    // stats/<feature>/<key>, flattened per row
    let mut stats: Vec<Option<Stats>> = vec![Some(Vec::new()); n];
    let mut any_stats = false;
    for (name, f) in &info.features {
        if f.dtype == "string" {
            continue;
        }
        let mut per_key: Vec<(&str, Vec<Vec<f64>>)> = Vec::new();
        for key in STAT_KEYS {
            let Some(col) = b.column_by_name(&format!("stats/{name}/{key}")) else {
                continue;
            };
            let vals = f64_flattened(col).ok_or_else(|| {
                DatasetError::invalid(
                    path,
                    format!("column `stats/{name}/{key}` has null or non-numeric values"),
                )
            })?;
            per_key.push((key, vals));
        }
        if per_key.is_empty() {
            continue;
        }
        any_stats = true;
        for (i, slot) in stats.iter_mut().enumerate() {
            let get = |k: &str| {
                per_key
                    .iter()
                    .find(|(kk, _)| *kk == k)
                    .map(|(_, v)| v[i].clone())
            };
            match (slot.as_mut(), FeatureStats::from_values(get, f.is_visual())) {
                (Some(s), Some(fs)) => s.push((name.clone(), fs)),
                _ => *slot = None,
            }
        }
    }
    Ok((0..n)
        .map(|i| EpisodeMeta {
            episode_index: ep[i],
            tasks: tasks[i].clone(),
            length: length[i],
            data_chunk: dchunk[i],
            data_file: dfile[i],
            dataset_from_index: from[i],
            dataset_to_index: to[i],
            videos: videos[i].clone(),
            meta_chunk: mchunk[i],
            meta_file: mfile[i],
            stats: if any_stats { stats[i].clone() } else { None },
        })
        .collect())
}

/// All episodes of the dataset, in file order.
pub fn read_all_episodes(
    root: &Path,
    info: &Info,
) -> Result<Vec<(PathBuf, EpisodeMeta)>, DatasetError> {
    let mut out = Vec::new();
    for f in episode_files(root)? {
        for e in read_episodes_file(&f, info)? {
            out.push((f.clone(), e));
        }
    }
    Ok(out)
}
