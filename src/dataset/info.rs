//! `meta/info.json`: the dataset's feature schema and totals, its path templates, and the
//! chunk/file numbering rules of LeRobotDataset v3.0.

use std::path::{Path, PathBuf};

use serde_json::{json, Map, Value};

use super::{DatasetError, DatasetSpec};

pub const CODEBASE_VERSION: &str = "v3.0";
pub const DEFAULT_CHUNKS_SIZE: u64 = 1000;
pub const DEFAULT_DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
pub const DEFAULT_VIDEO_PATH: &str =
    "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
pub const EPISODES_DIR: &str = "meta/episodes";
pub const INFO_PATH: &str = "meta/info.json";
pub const STATS_PATH: &str = "meta/stats.json";
pub const TASKS_PATH: &str = "meta/tasks.parquet";
/// The five columns every LeRobot dataset has.
pub const DEFAULT_FEATURES: [(&str, &str); 5] = [
    ("timestamp", "float32"),
    ("frame_index", "int64"),
    ("episode_index", "int64"),
    ("index", "int64"),
    ("task_index", "int64"),
];
pub const IMAGE_PREFIX: &str = "observation.images.";

/// One entry of `features`.
#[derive(Debug, Clone, PartialEq)]
pub struct Feature {
    pub dtype: String,
    pub shape: Vec<usize>,
    /// `names` exactly as stored (list, dict or null).
    pub names: Value,
    /// The whole JSON object (keeps `info` and unknown keys when rewriting).
    pub raw: Map<String, Value>,
}

impl Feature {
    fn new(dtype: &str, shape: Vec<usize>, names: Value) -> Self {
        let mut raw = Map::new();
        raw.insert("dtype".into(), json!(dtype));
        raw.insert("shape".into(), json!(shape));
        raw.insert("names".into(), names.clone());
        Feature {
            dtype: dtype.into(),
            shape,
            names,
            raw,
        }
    }
    pub fn is_visual(&self) -> bool {
        self.dtype == "image" || self.dtype == "video"
    }
    /// (height, width) of an image/video feature, from `names` (HWC or CHW) or `info`.
    pub fn image_hw(&self) -> Option<(u32, u32)> {
        if self.shape.len() != 3 {
            return None;
        }
        let names: Vec<String> = self
            .names
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|v| v.as_str().map(str::to_lowercase))
                    .collect()
            })
            .unwrap_or_default();
        let s = &self.shape;
        let is_c = |n: &str| n == "c" || n.starts_with("channel");
        if names.len() == 3 && is_c(&names[0]) {
            return Some((s[1] as u32, s[2] as u32));
        }
        if names.len() == 3 && is_c(&names[2]) {
            return Some((s[0] as u32, s[1] as u32));
        }
        let info = self.raw.get("info");
        let h = info
            .and_then(|i| i.get("video.height"))
            .and_then(Value::as_u64);
        let w = info
            .and_then(|i| i.get("video.width"))
            .and_then(Value::as_u64);
        match (h, w) {
            (Some(h), Some(w)) => Some((h as u32, w as u32)),
            _ if s[2] == 3 => Some((s[0] as u32, s[1] as u32)),
            _ => Some((s[1] as u32, s[2] as u32)),
        }
    }
    /// Number of scalar values per row of a numeric feature.
    pub fn width(&self) -> usize {
        self.shape.iter().product::<usize>().max(1)
    }
    /// Same dtype/shape/names (the `info` block is descriptive and ignored).
    pub fn same_schema(&self, other: &Feature) -> bool {
        self.dtype == other.dtype && self.shape == other.shape && self.names == other.names
    }
}

/// `info.json` key of [`Info::max_episode_frames`].
pub const MAX_EPISODE_FRAMES_KEY: &str = "max_episode_frames";
/// `info.json` key of [`Info::failed_episodes`]: LeRobot keeps unknown keys (a resumed
/// recording rewrites info.json with them), so the tags survive a LeRobot append.
pub const FAILED_EPISODES_KEY: &str = "failed_episodes";

/// The parsed `meta/info.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct Info {
    pub codebase_version: String,
    pub robot_type: Option<String>,
    pub total_episodes: u64,
    pub total_frames: u64,
    pub total_tasks: u64,
    pub chunks_size: u64,
    pub fps: u32,
    pub data_path: String,
    pub video_path: Option<String>,
    pub features: Vec<(String, Feature)>,
    /// The whole JSON object, for keys this program does not interpret.
    pub raw: Map<String, Value>,
}

/// Dataset feature names for a spec, in the order they are written.
pub fn features_for_spec(spec: &DatasetSpec) -> Vec<(String, Feature)> {
    let n = spec.joint_names.len();
    let names = json!(spec.joint_names);
    let mut f = vec![
        (
            "observation.state".to_string(),
            Feature::new("float32", vec![n], names.clone()),
        ),
        (
            "action".to_string(),
            Feature::new("float32", vec![n], names.clone()),
        ),
        (
            "action.leader".to_string(),
            Feature::new("float32", vec![n], names),
        ),
    ];
    for (cam, h, w) in &spec.cameras {
        let dtype = if spec.video { "video" } else { "image" };
        f.push((
            format!("{IMAGE_PREFIX}{cam}"),
            Feature::new(
                dtype,
                vec![*h as usize, *w as usize, 3],
                json!(["height", "width", "channels"]),
            ),
        ));
    }
    f.push((
        "wall_time".into(),
        Feature::new("float64", vec![1], Value::Null),
    ));
    if spec.record_stage {
        f.push((
            "observation.stage".into(),
            Feature::new("int64", vec![1], Value::Null),
        ));
    }
    for (name, dtype) in DEFAULT_FEATURES {
        f.push((name.into(), Feature::new(dtype, vec![1], Value::Null)));
    }
    f
}

impl Info {
    /// A fresh, empty dataset description for `spec`.
    pub fn for_spec(spec: &DatasetSpec) -> Info {
        Info {
            codebase_version: CODEBASE_VERSION.into(),
            robot_type: Some(spec.robot_type.clone()),
            total_episodes: 0,
            total_frames: 0,
            total_tasks: 0,
            chunks_size: DEFAULT_CHUNKS_SIZE,
            fps: spec.fps,
            data_path: DEFAULT_DATA_PATH.into(),
            video_path: spec.video.then(|| DEFAULT_VIDEO_PATH.to_string()),
            features: features_for_spec(spec),
            raw: Map::new(),
        }
    }

    /// The longest episode the session profile it was recorded with allowed, in frames (`episode_time_s × fps`),
    /// when pact recorded it: PACT's phase denominator. Demonstrations that end when the task
    /// is done are shorter, so the longest recorded episode is not it. LeRobot ignores the key.
    pub fn max_episode_frames(&self) -> Option<usize> {
        self.raw
            .get(MAX_EPISODE_FRAMES_KEY)
            .and_then(Value::as_u64)
            .map(|n| n as usize)
    }

    /// Record [`Self::max_episode_frames`], keeping the larger of it and any value already there
    /// (a dataset recorded by sessions with different limits keeps the longest).
    pub fn note_max_episode_frames(&mut self, frames: usize) {
        let n = self.max_episode_frames().unwrap_or(0).max(frames);
        self.raw.insert(MAX_EPISODE_FRAMES_KEY.into(), json!(n));
    }

    /// Episodes tagged as failed demonstrations (kept in the dataset; training skips them
    /// unless asked), sorted, only those the dataset counts.
    pub fn failed_episodes(&self) -> Vec<u64> {
        let mut v: Vec<u64> = self
            .raw
            .get(FAILED_EPISODES_KEY)
            .and_then(Value::as_array)
            .map(|a| a.iter().filter_map(Value::as_u64).collect())
            .unwrap_or_default();
        v.retain(|e| *e < self.total_episodes);
        v.sort_unstable();
        v.dedup();
        v
    }

    /// Set the failed-demonstration tags (the key is left out when there are none).
    pub fn set_failed_episodes(&mut self, mut eps: Vec<u64>) {
        eps.sort_unstable();
        eps.dedup();
        if eps.is_empty() {
            self.raw.remove(FAILED_EPISODES_KEY);
        } else {
            self.raw.insert(FAILED_EPISODES_KEY.into(), json!(eps));
        }
    }

    pub fn feature(&self, name: &str) -> Option<&Feature> {
        self.features
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, f)| f)
    }

    /// Camera features (`image` or `video`), in order.
    pub fn visual_features(&self) -> impl Iterator<Item = (&String, &Feature)> {
        self.features
            .iter()
            .filter(|(_, f)| f.is_visual())
            .map(|(n, f)| (n, f))
    }

    /// Parse and check an `info.json` file.
    pub fn load(path: &Path) -> Result<Info, DatasetError> {
        let text = std::fs::read_to_string(path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => DatasetError::invalid(
                path,
                "missing: this directory is not a LeRobot dataset (meta/info.json not found)",
            ),
            _ => DatasetError::io(path, e),
        })?;
        let v: Value = serde_json::from_str(&text)
            .map_err(|e| DatasetError::invalid(path, format!("not valid JSON: {e}")))?;
        Info::from_json(v, path)
    }

    pub fn from_json(v: Value, path: &Path) -> Result<Info, DatasetError> {
        let Value::Object(raw) = v else {
            return Err(DatasetError::invalid(path, "expected a JSON object"));
        };
        let bad = |m: String| DatasetError::invalid(path, m);
        let version = raw
            .get("codebase_version")
            .and_then(Value::as_str)
            .ok_or_else(|| bad("`codebase_version` is missing".into()))?
            .to_string();
        let major = parse_major(&version)
            .ok_or_else(|| bad(format!("`codebase_version` {version:?} is not a version")))?;
        if major > 3 {
            return Err(bad(format!(
                "codebase_version {version} is newer than the LeRobotDataset v3.x this program \
                 reads; upgrade pact or convert the dataset to v3.0"
            )));
        }
        if major < 3 {
            return Err(bad(format!(
                "codebase_version {version} is an old LeRobotDataset format; convert it with \
                 `python -m lerobot.datasets.v30.convert_dataset_v21_to_v30 --repo-id=<id>`"
            )));
        }
        let uint = |k: &str| -> Result<u64, DatasetError> {
            raw.get(k)
                .and_then(Value::as_u64)
                .ok_or_else(|| bad(format!("`{k}` is missing or not a non-negative integer")))
        };
        let fps = raw
            .get("fps")
            .and_then(|v| v.as_f64())
            .filter(|f| *f > 0.0 && f.fract() == 0.0)
            .ok_or_else(|| bad("`fps` is missing or not a positive integer".into()))?
            as u32;
        let Some(Value::Object(fmap)) = raw.get("features") else {
            return Err(bad("`features` is missing or not an object".into()));
        };
        let mut features = Vec::new();
        for (name, f) in fmap {
            let Value::Object(fo) = f else {
                return Err(bad(format!("feature `{name}` is not an object")));
            };
            let dtype = fo
                .get("dtype")
                .and_then(Value::as_str)
                .ok_or_else(|| bad(format!("feature `{name}` has no `dtype`")))?;
            let shape = fo
                .get("shape")
                .and_then(Value::as_array)
                .and_then(|a| {
                    a.iter()
                        .map(|x| x.as_u64().map(|u| u as usize))
                        .collect::<Option<Vec<_>>>()
                })
                .ok_or_else(|| bad(format!("feature `{name}` has no valid `shape`")))?;
            features.push((
                name.clone(),
                Feature {
                    dtype: dtype.into(),
                    shape,
                    names: fo.get("names").cloned().unwrap_or(Value::Null),
                    raw: fo.clone(),
                },
            ));
        }
        Ok(Info {
            codebase_version: version,
            robot_type: raw
                .get("robot_type")
                .and_then(Value::as_str)
                .map(String::from),
            total_episodes: uint("total_episodes")?,
            total_frames: uint("total_frames")?,
            total_tasks: raw.get("total_tasks").and_then(Value::as_u64).unwrap_or(0),
            chunks_size: raw
                .get("chunks_size")
                .and_then(Value::as_u64)
                .filter(|c| *c > 0)
                .unwrap_or(DEFAULT_CHUNKS_SIZE),
            fps,
            data_path: raw
                .get("data_path")
                .and_then(Value::as_str)
                .unwrap_or(DEFAULT_DATA_PATH)
                .to_string(),
            video_path: raw
                .get("video_path")
                .and_then(Value::as_str)
                .map(String::from),
            features,
            raw,
        })
    }

    /// The JSON LeRobot writes (`indent=4`), unknown keys preserved.
    pub fn to_json(&self) -> Value {
        let mut m = self.raw.clone();
        let mut set = |k: &str, v: Value| {
            m.insert(k.to_string(), v);
        };
        set("codebase_version", json!(self.codebase_version));
        set("robot_type", json!(self.robot_type));
        set("total_episodes", json!(self.total_episodes));
        set("total_frames", json!(self.total_frames));
        set("total_tasks", json!(self.total_tasks));
        set("chunks_size", json!(self.chunks_size));
        if !self.raw.contains_key("data_files_size_in_mb") {
            set("data_files_size_in_mb", json!(100));
            set("video_files_size_in_mb", json!(200));
        }
        set("fps", json!(self.fps));
        set(
            "splits",
            json!({"train": format!("0:{}", self.total_episodes)}),
        );
        set("data_path", json!(self.data_path));
        set("video_path", json!(self.video_path));
        let mut fm = Map::new();
        for (n, f) in &self.features {
            let mut o = f.raw.clone();
            o.insert("dtype".into(), json!(f.dtype));
            o.insert("shape".into(), json!(f.shape));
            o.insert("names".into(), f.names.clone());
            fm.insert(n.clone(), Value::Object(o));
        }
        set("features", Value::Object(fm));
        Value::Object(m)
    }

    pub fn to_pretty(&self) -> String {
        let mut buf = Vec::new();
        let fmt = serde_json::ser::PrettyFormatter::with_indent(b"    ");
        let mut ser = serde_json::Serializer::with_formatter(&mut buf, fmt);
        serde::Serialize::serialize(&self.to_json(), &mut ser).ok();
        String::from_utf8(buf).unwrap_or_default()
    }

    /// Data file of (chunk, file).
    pub fn data_file(&self, root: &Path, chunk: u64, file: u64) -> PathBuf {
        root.join(format_template(&self.data_path, "", chunk, file))
    }

    /// Video file of (key, chunk, file).
    pub fn video_file(&self, root: &Path, key: &str, chunk: u64, file: u64) -> PathBuf {
        let t = self.video_path.as_deref().unwrap_or(DEFAULT_VIDEO_PATH);
        root.join(format_template(t, key, chunk, file))
    }

    /// Why `self` (an existing dataset) cannot take episodes described by `want`, if it can't.
    pub fn incompatibility(&self, want: &Info) -> Option<String> {
        if self.fps != want.fps {
            return Some(format!(
                "fps is {} but the session records at {}",
                self.fps, want.fps
            ));
        }
        if self.robot_type != want.robot_type {
            return Some(format!(
                "robot_type is {:?} but the session's robot is {:?}",
                self.robot_type, want.robot_type
            ));
        }
        for (name, f) in &want.features {
            match self.feature(name) {
                None => return Some(format!("feature `{name}` is not in the dataset")),
                Some(g) if !g.same_schema(f) => {
                    return Some(format!(
                        "feature `{name}` is {} {:?} names {} in the dataset but {} {:?} names {} in the session",
                        g.dtype, g.shape, g.names, f.dtype, f.shape, f.names
                    ))
                }
                _ => {}
            }
        }
        for (name, _) in &self.features {
            if want.feature(name).is_none() {
                return Some(format!(
                    "the dataset has feature `{name}` which the session does not record"
                ));
            }
        }
        None
    }
}

/// Major version of "v3.0" / "3.1" / "v3".
pub fn parse_major(v: &str) -> Option<u64> {
    let v = v.trim().trim_start_matches(['v', 'V']);
    v.split('.').next()?.parse().ok()
}

/// Expand a LeRobot path template (`{chunk_index:03d}`, `{file_index:03d}`, `{video_key}`).
pub fn format_template(t: &str, key: &str, chunk: u64, file: u64) -> String {
    let mut out = String::new();
    let mut rest = t;
    while let Some(start) = rest.find('{') {
        out.push_str(&rest[..start]);
        let Some(end) = rest[start..].find('}') else {
            out.push_str(&rest[start..]);
            return out;
        };
        let spec = &rest[start + 1..start + end];
        let (name, fmt) = spec.split_once(':').unwrap_or((spec, ""));
        let width: usize = fmt
            .trim_end_matches('d')
            .trim_start_matches('0')
            .parse()
            .unwrap_or(0);
        match name {
            "chunk_index" => out.push_str(&format!("{chunk:0width$}")),
            "file_index" => out.push_str(&format!("{file:0width$}")),
            "video_key" => out.push_str(key),
            other => out.push_str(&format!("{{{other}}}")),
        }
        rest = &rest[start + end + 1..];
    }
    out.push_str(rest);
    out
}

/// The (chunk, file) after `(chunk, file)` (`update_chunk_file_indices`).
pub fn next_chunk_file(chunk: u64, file: u64, chunks_size: u64) -> (u64, u64) {
    if file + 1 >= chunks_size {
        (chunk + 1, 0)
    } else {
        (chunk, file + 1)
    }
}

/// `meta/episodes/chunk-C/file-F.parquet`.
pub fn episodes_file(root: &Path, chunk: u64, file: u64) -> PathBuf {
    root.join(EPISODES_DIR)
        .join(format!("chunk-{chunk:03}"))
        .join(format!("file-{file:03}.parquet"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> DatasetSpec {
        DatasetSpec {
            fps: 30,
            robot_type: "so101_follower".into(),
            joint_names: vec!["a.pos".into(), "b.pos".into()],
            cameras: vec![("top".into(), 48, 64)],
            video: false,
            record_stage: true,
        }
    }

    #[test]
    fn template_expansion_matches_python_format() {
        assert_eq!(
            format_template(DEFAULT_DATA_PATH, "", 1, 7),
            "data/chunk-001/file-007.parquet"
        );
        assert_eq!(
            format_template(DEFAULT_VIDEO_PATH, "observation.images.top", 0, 12),
            "videos/observation.images.top/chunk-000/file-012.mp4"
        );
    }

    #[test]
    fn next_file_rolls_chunk_at_chunks_size() {
        assert_eq!(next_chunk_file(0, 3, 1000), (0, 4));
        assert_eq!(next_chunk_file(0, 999, 1000), (1, 0));
    }

    #[test]
    fn info_round_trips_and_keeps_unknown_keys() {
        let mut info = Info::for_spec(&spec());
        info.raw.insert("custom".into(), json!(1));
        let text = info.to_pretty();
        let back = Info::from_json(serde_json::from_str(&text).unwrap(), Path::new("x")).unwrap();
        assert_eq!(back.features.len(), info.features.len());
        for ((n1, f1), (n2, f2)) in back.features.iter().zip(&info.features) {
            assert_eq!(n1, n2);
            assert!(f1.same_schema(f2), "{n1}");
        }
        assert_eq!(back.fps, 30);
        assert_eq!(back.raw.get("custom"), Some(&json!(1)));
        let names: Vec<&str> = back.features.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(
            names,
            [
                "observation.state",
                "action",
                "action.leader",
                "observation.images.top",
                "wall_time",
                "observation.stage",
                "timestamp",
                "frame_index",
                "episode_index",
                "index",
                "task_index"
            ]
        );
        assert!(text.contains("\n    \"codebase_version\": \"v3.0\""));
        assert_eq!(
            back.feature("observation.images.top").unwrap().image_hw(),
            Some((48, 64))
        );
    }

    #[test]
    fn versions_other_than_3_are_refused_with_a_fix() {
        let mut j = Info::for_spec(&spec()).to_json();
        j["codebase_version"] = json!("v4.0");
        let e = Info::from_json(j.clone(), Path::new("meta/info.json"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("meta/info.json") && e.contains("newer"), "{e}");
        j["codebase_version"] = json!("v2.1");
        let e = Info::from_json(j.clone(), Path::new("m"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("convert_dataset_v21_to_v30"), "{e}");
        j["codebase_version"] = json!("3.1");
        assert!(Info::from_json(j, Path::new("m")).is_ok());
    }

    #[test]
    fn compatibility_names_the_difference() {
        let a = Info::for_spec(&spec());
        let mut s = spec();
        assert_eq!(a.incompatibility(&Info::for_spec(&s)), None);
        s.fps = 60;
        assert!(a
            .incompatibility(&Info::for_spec(&s))
            .unwrap()
            .contains("fps"));
        let mut s = spec();
        s.cameras[0].1 = 96;
        assert!(a
            .incompatibility(&Info::for_spec(&s))
            .unwrap()
            .contains("observation.images.top"));
        let mut s = spec();
        s.robot_type = "koch".into();
        assert!(a
            .incompatibility(&Info::for_spec(&s))
            .unwrap()
            .contains("robot_type"));
    }
}
