//! `validate`: every rule of the LeRobot 0.4.4 loader (dataset_format.md §2.8) plus the
//! structural invariants it relies on, each violation one line naming the file.

use std::collections::HashSet;
use std::fmt;
use std::path::Path;

use serde_json::Value;

use super::atomic::read_parquet;
use super::columns::{f64_values, i64_values, image_bytes};
use super::episodes::{episode_files, read_episodes_file, sorted_nested, EpisodeMeta};
use super::info::{parse_major, Info, DEFAULT_FEATURES, INFO_PATH, STATS_PATH, TASKS_PATH};
use super::png::decode_rgb;
use super::stats::STAT_KEYS;
use super::tasks::read_tasks;

/// One broken rule.
#[derive(Debug, Clone, PartialEq)]
pub struct Violation {
    /// The file (relative to the dataset root) the problem is in.
    pub file: String,
    pub message: String,
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.file, self.message)
    }
}

struct Report<'a> {
    root: &'a Path,
    out: Vec<Violation>,
}

impl Report<'_> {
    fn add(&mut self, file: &Path, message: impl Into<String>) {
        let rel = file.strip_prefix(self.root).unwrap_or(file);
        self.out.push(Violation {
            file: rel.display().to_string(),
            message: message.into(),
        });
    }
}

/// Check the dataset at `root` against what lerobot 0.4.4 needs to load, train on and append
/// to it. Empty result = valid.
pub fn validate(root: &Path) -> Vec<Violation> {
    let mut r = Report {
        root,
        out: Vec::new(),
    };
    let info_path = root.join(INFO_PATH);
    let info = match Info::load(&info_path) {
        Ok(i) => i,
        Err(e) => {
            let msg = e.to_string();
            let msg = msg
                .strip_prefix(&format!("{}: ", info_path.display()))
                .unwrap_or(&msg)
                .to_string();
            r.add(&info_path, msg);
            return r.out;
        }
    };
    check_info(&mut r, &info, &info_path);
    if info.total_episodes == 0 {
        r.add(
            &info_path,
            "total_episodes is 0: LeRobot cannot load a dataset without episodes (no meta/episodes \
             or data files to load); record an episode into it or delete the folder",
        );
    }
    let tasks = check_tasks(&mut r, &info);
    let episodes = check_episodes(&mut r, &info);
    check_data(&mut r, &info, &episodes, tasks.as_deref());
    check_videos(&mut r, &info, &episodes);
    check_stats(&mut r, &info);
    r.out
}

fn check_info(r: &mut Report, info: &Info, path: &Path) {
    if parse_major(&info.codebase_version) != Some(3) {
        r.add(
            path,
            format!("codebase_version {} is not v3.x", info.codebase_version),
        );
    }
    for (name, dtype) in DEFAULT_FEATURES {
        match info.feature(name) {
            None => r.add(path, format!("default feature `{name}` is not declared")),
            Some(f) if f.dtype != dtype && !(name == "timestamp" && f.dtype == "float64") => r.add(
                path,
                format!("feature `{name}` has dtype {} (expected {dtype})", f.dtype),
            ),
            _ => {}
        }
    }
    for (name, f) in &info.features {
        if name.contains('/') {
            r.add(
                path,
                format!(
                    "feature name `{name}` contains '/' (it separates meta/episodes column names)"
                ),
            );
        }
        if f.is_visual() {
            if f.shape.len() != 3 || !f.names.is_array() {
                r.add(
                    path,
                    format!(
                        "{} feature `{name}` needs a 3-D shape and a names list",
                        f.dtype
                    ),
                );
            }
            if f.image_hw().is_some_and(|(h, w)| h == 0 || w == 0) {
                r.add(path, format!("feature `{name}` has an empty frame size"));
            }
        }
    }
    let has_video = info.features.iter().any(|(_, f)| f.dtype == "video");
    if has_video && info.video_path.is_none() {
        r.add(path, "there are video features but `video_path` is null");
    }
}

fn check_tasks(r: &mut Report, info: &Info) -> Option<Vec<String>> {
    let path = r.root.join(TASKS_PATH);
    if !path.exists() {
        r.add(&path, "missing");
        return None;
    }
    match read_parquet(&path) {
        Err(e) => {
            r.add(&path, e.to_string());
            return None;
        }
        Ok(t) => {
            let pandas = t
                .metadata("pandas")
                .and_then(|p| serde_json::from_str::<Value>(&p).ok());
            let index_ok = pandas
                .as_ref()
                .and_then(|p| p.get("index_columns"))
                .and_then(Value::as_array)
                .is_some_and(|a| !a.is_empty());
            if !index_ok {
                r.add(&path, "no pandas index metadata: LeRobot would return the row number instead of the task text");
            }
            if let Ok(b) = t.concat(&path) {
                if let Ok(idx) = i64_values(&b, "task_index", &path) {
                    if idx.iter().enumerate().any(|(i, v)| *v != i as i64) {
                        r.add(&path, "task_index must equal the row number (LeRobot looks tasks up by position)");
                    }
                }
            }
        }
    }
    match read_tasks(r.root) {
        Ok(tasks) => {
            let uniq: HashSet<&String> = tasks.iter().collect();
            if uniq.len() != tasks.len() {
                r.add(&path, "task strings are not unique");
            }
            if tasks.len() as u64 != info.total_tasks {
                r.add(
                    &r.root.join(INFO_PATH),
                    format!(
                        "total_tasks is {} but tasks.parquet has {}",
                        info.total_tasks,
                        tasks.len()
                    ),
                );
            }
            Some(tasks)
        }
        Err(e) => {
            r.add(&path, e.to_string());
            None
        }
    }
}

fn check_episodes(r: &mut Report, info: &Info) -> Vec<EpisodeMeta> {
    let files = match episode_files(r.root) {
        Ok(f) => f,
        Err(e) => {
            r.add(&r.root.join("meta/episodes"), e.to_string());
            return Vec::new();
        }
    };
    if files.is_empty() && info.total_episodes > 0 {
        r.add(
            &r.root.join("meta/episodes"),
            "missing: no episode metadata files",
        );
    }
    let mut all = Vec::new();
    for f in &files {
        if let Ok(t) = read_parquet(f) {
            for (name, feat) in &info.features {
                if feat.dtype == "string" {
                    continue;
                }
                let missing: Vec<&str> = STAT_KEYS
                    .iter()
                    .copied()
                    .filter(|k| {
                        t.schema
                            .field_with_name(&format!("stats/{name}/{k}"))
                            .is_err()
                    })
                    .collect();
                if !missing.is_empty() {
                    r.add(f, format!("no stats/{name}/{{{}}} columns (LeRobot --resume would make the dataset unloadable)", missing.join(",")));
                }
            }
        }
        match read_episodes_file(f, info) {
            Ok(rows) => all.extend(rows),
            Err(e) => r.add(f, e.to_string()),
        }
    }
    let ipath = r.root.join(INFO_PATH);
    if all.len() as u64 != info.total_episodes {
        r.add(
            &ipath,
            format!(
                "total_episodes is {} but meta/episodes holds {}; `pact dataset repair {}` keeps the intact episodes",
                info.total_episodes,
                all.len(),
                r.root.display()
            ),
        );
    }
    let mut expect_from = 0;
    for (i, e) in all.iter().enumerate() {
        let f = r.root.join("meta/episodes");
        if e.episode_index != i as u64 {
            r.add(
                &f,
                format!(
                    "row {i} is episode {} (rows must be sorted and contiguous from 0)",
                    e.episode_index
                ),
            );
        }
        if e.dataset_from_index != expect_from
            || e.dataset_to_index != e.dataset_from_index + e.length
        {
            r.add(
                &f,
                format!(
                    "episode {} covers [{}, {}) but should cover [{expect_from}, {}) (length {})",
                    e.episode_index,
                    e.dataset_from_index,
                    e.dataset_to_index,
                    expect_from + e.length,
                    e.length
                ),
            );
        }
        if e.length == 0 {
            r.add(&f, format!("episode {} is empty", e.episode_index));
        }
        expect_from += e.length;
    }
    if expect_from != info.total_frames {
        r.add(
            &ipath,
            format!(
                "total_frames is {} but the episodes hold {expect_from}",
                info.total_frames
            ),
        );
    }
    all
}

fn check_data(r: &mut Report, info: &Info, episodes: &[EpisodeMeta], tasks: Option<&[String]>) {
    let files = sorted_nested(&r.root.join("data"), "parquet").unwrap_or_default();
    let declared: HashSet<&str> = info
        .features
        .iter()
        .filter(|(_, f)| f.dtype != "video")
        .map(|(n, _)| n.as_str())
        .collect();
    let referenced: HashSet<_> = episodes
        .iter()
        .map(|e| info.data_file(r.root, e.data_chunk, e.data_file))
        .collect();
    let fps = info.fps as f64;
    let mut row = 0i64;
    let mut lengths: std::collections::HashMap<i64, u64> = Default::default();
    for f in &files {
        if !referenced.contains(f) {
            r.add(f, format!("no episode in meta/episodes points to this file (left over from an interrupted recording); `pact dataset repair {}` removes it", r.root.display()));
        }
        let t = match read_parquet(f) {
            Ok(t) => t,
            Err(e) => {
                r.add(f, e.to_string());
                continue;
            }
        };
        for field in t.schema.fields() {
            if !declared.contains(field.name().as_str()) {
                r.add(f, format!("column `{}` is not declared in info.json features (LeRobot fails with CastError)", field.name()));
            }
        }
        for name in &declared {
            if t.schema.field_with_name(name).is_err() {
                r.add(
                    f,
                    format!(
                        "declared feature `{name}` has no column (LeRobot fails on item access)"
                    ),
                );
            }
        }
        let Ok(b) = t.concat(f) else { continue };
        let (Ok(idx), Ok(fi), Ok(ts), Ok(ep)) = (
            i64_values(&b, "index", f),
            i64_values(&b, "frame_index", f),
            f64_values(&b, "timestamp", f),
            i64_values(&b, "episode_index", f),
        ) else {
            continue;
        };
        let mut reported = (false, false);
        for i in 0..b.num_rows() {
            if idx[i] != row && !reported.0 {
                r.add(f, format!("row {i}: index is {} but the row is global row {row} (index must count rows across the sorted data files)", idx[i]));
                reported.0 = true;
            }
            if (ts[i] - fi[i] as f64 / fps).abs() > 1e-4 && !reported.1 {
                r.add(
                    f,
                    format!(
                        "row {i}: timestamp {} is not frame_index/fps = {} (±1e-4 s)",
                        ts[i],
                        fi[i] as f64 / fps
                    ),
                );
                reported.1 = true;
            }
            *lengths.entry(ep[i]).or_default() += 1;
            row += 1;
        }
        if let (Some(tasks), Ok(ti)) = (tasks, i64_values(&b, "task_index", f)) {
            if let Some(bad) = ti.iter().find(|t| **t < 0 || **t as usize >= tasks.len()) {
                r.add(f, format!("task_index {bad} is not in meta/tasks.parquet"));
            }
        }
        for (name, feat) in &info.features {
            if feat.dtype != "image" || b.num_rows() == 0 {
                continue;
            }
            match image_bytes(&b.slice(0, 1), name, f) {
                Err(e) => r.add(f, e.to_string()),
                Ok(v) => match v.first().map(|bytes| decode_rgb(bytes)) {
                    Some(Ok((w, h, _))) if Some((h, w)) != feat.image_hw() => r.add(
                        f,
                        format!(
                            "`{name}` images are {w}x{h} but info.json declares {:?} (h, w)",
                            feat.image_hw()
                        ),
                    ),
                    Some(Err(e)) => r.add(f, format!("`{name}` row 0: {e}")),
                    _ => {}
                },
            }
        }
    }
    if row as u64 != info.total_frames {
        r.add(
            &r.root.join(INFO_PATH),
            format!(
                "total_frames is {} but the data files hold {row} rows",
                info.total_frames
            ),
        );
    }
    for e in episodes {
        let got = lengths.get(&(e.episode_index as i64)).copied().unwrap_or(0);
        if got != e.length {
            r.add(
                &r.root.join("data"),
                format!(
                    "episode {} has {got} rows but meta/episodes says length {}",
                    e.episode_index, e.length
                ),
            );
        }
    }
}

fn check_videos(r: &mut Report, info: &Info, episodes: &[EpisodeMeta]) {
    for e in episodes {
        for v in &e.videos {
            let path = info.video_file(r.root, &v.key, v.chunk, v.file);
            if !path.exists() {
                r.add(
                    &path,
                    format!("missing (episode {} {} needs it)", e.episode_index, v.key),
                );
            }
            let frames = (v.to_timestamp - v.from_timestamp) * info.fps as f64;
            if v.from_timestamp < 0.0 || (frames - e.length as f64).abs() > 1.0 {
                r.add(
                    &r.root.join("meta/episodes"),
                    format!(
                        "episode {} {}: [{}, {}) s spans {frames:.1} frames at {} fps, the episode has {}",
                        e.episode_index, v.key, v.from_timestamp, v.to_timestamp, info.fps, e.length
                    ),
                );
            }
        }
    }
}

fn check_stats(r: &mut Report, info: &Info) {
    let path = r.root.join(STATS_PATH);
    let v: Value = match std::fs::read_to_string(&path) {
        Err(_) => {
            r.add(
                &path,
                "missing: policies trained on this dataset get no normalisation stats",
            );
            return;
        }
        Ok(t) => match serde_json::from_str(&t) {
            Ok(v) => v,
            Err(e) => {
                r.add(&path, format!("not valid JSON: {e}"));
                return;
            }
        },
    };
    if info.total_episodes == 0 {
        return;
    }
    for (name, f) in &info.features {
        if f.dtype == "string" {
            continue;
        }
        let Some(s) = v.get(name) else {
            r.add(&path, format!("no stats for feature `{name}`"));
            continue;
        };
        let missing: Vec<&str> = STAT_KEYS
            .iter()
            .copied()
            .filter(|k| s.get(k).is_none())
            .collect();
        if !missing.is_empty() {
            r.add(&path, format!("`{name}` lacks {}", missing.join(", ")));
        }
        if s.get("count")
            .and_then(Value::as_array)
            .is_none_or(|a| a.len() != 1)
        {
            r.add(&path, format!("`{name}` count must be a 1-element list"));
        }
        if name.contains("image") {
            let ok = |k: &str| {
                s.get(k).and_then(Value::as_array).is_some_and(|c| {
                    c.len() == 3
                        && c.iter().all(|x| {
                            x.as_array().is_some_and(|y| {
                                y.len() == 1 && y[0].as_array().is_some_and(|z| z.len() == 1)
                            })
                        })
                })
            };
            if !["min", "max", "mean", "std"].iter().all(|k| ok(k)) {
                r.add(&path, format!("`{name}` stats must have shape (3, 1, 1)"));
            }
        }
    }
}
