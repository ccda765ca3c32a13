//! Feature statistics as LeRobot stores them: min/max/mean/std/count plus the quantiles
//! q01/q10/q50/q90/q99, per episode (computed from all frames) and aggregated over episodes
//! exactly like lerobot 0.4.4's `aggregate_stats`.

use serde_json::{json, Map, Value};

/// Quantile levels and their keys.
pub const QUANTILES: [(f64, &str); 5] = [
    (0.01, "q01"),
    (0.10, "q10"),
    (0.50, "q50"),
    (0.90, "q90"),
    (0.99, "q99"),
];
/// Every stat key, in the order LeRobot writes them.
pub const STAT_KEYS: [&str; 10] = [
    "min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99",
];

/// Statistics of one feature. Vectors have one value per dimension (or per channel, scaled
/// to [0, 1], for images).
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureStats {
    pub min: Vec<f64>,
    pub max: Vec<f64>,
    pub mean: Vec<f64>,
    pub std: Vec<f64>,
    pub count: u64,
    /// In the order of [`QUANTILES`].
    pub quantiles: [Vec<f64>; 5],
    /// Image/video statistics: serialised with shape (C, 1, 1).
    pub image: bool,
}

/// Named statistics of a dataset or an episode, in feature order.
pub type Stats = Vec<(String, FeatureStats)>;

/// Linear-interpolated quantile of sorted values (numpy's default method).
fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let frac = pos - lo as f64;
    sorted[lo] + (sorted[hi] - sorted[lo]) * frac
}

impl FeatureStats {
    /// Stats over rows of `width` values (row-major `values`). `None` when there are no rows.
    pub fn from_rows(values: &[f64], width: usize) -> Option<FeatureStats> {
        if width == 0 || values.is_empty() || !values.len().is_multiple_of(width) {
            return None;
        }
        let n = values.len() / width;
        let mut s = FeatureStats {
            min: vec![0.0; width],
            max: vec![0.0; width],
            mean: vec![0.0; width],
            std: vec![0.0; width],
            count: n as u64,
            quantiles: Default::default(),
            image: false,
        };
        let mut col = Vec::with_capacity(n);
        for d in 0..width {
            col.clear();
            col.extend((0..n).map(|i| values[i * width + d]));
            col.sort_by(f64::total_cmp);
            let mean = col.iter().sum::<f64>() / n as f64;
            let var = col.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
            s.min[d] = col[0];
            s.max[d] = col[n - 1];
            s.mean[d] = mean;
            s.std[d] = var.sqrt();
            for (k, (q, _)) in QUANTILES.iter().enumerate() {
                // lerobot: episodes with fewer than 2 rows get quantiles = mean
                let v = if n < 2 {
                    mean
                } else {
                    quantile_sorted(&col, *q)
                };
                s.quantiles[k].push(v);
            }
        }
        Some(s)
    }

    /// Combine per-episode stats (`aggregate_feature_stats` of lerobot 0.4.4): min/max
    /// elementwise, count-weighted mean, parallel variance, count-weighted quantiles.
    pub fn aggregate(parts: &[&FeatureStats]) -> Option<FeatureStats> {
        let first = parts.first()?;
        let dims = first.mean.len();
        if parts.iter().any(|p| p.mean.len() != dims) {
            return None;
        }
        let total: u64 = parts.iter().map(|p| p.count).sum();
        if total == 0 {
            return None;
        }
        let w = |p: &FeatureStats| p.count as f64 / total as f64;
        let mut out = FeatureStats {
            min: first.min.clone(),
            max: first.max.clone(),
            mean: vec![0.0; dims],
            std: vec![0.0; dims],
            count: total,
            quantiles: Default::default(),
            image: first.image,
        };
        for p in parts {
            for d in 0..dims {
                out.min[d] = out.min[d].min(p.min[d]);
                out.max[d] = out.max[d].max(p.max[d]);
                out.mean[d] += w(p) * p.mean[d];
            }
        }
        for d in 0..dims {
            let var: f64 = parts
                .iter()
                .map(|p| w(p) * (p.std[d].powi(2) + (p.mean[d] - out.mean[d]).powi(2)))
                .sum();
            out.std[d] = var.sqrt();
        }
        for k in 0..QUANTILES.len() {
            out.quantiles[k] = (0..dims)
                .map(|d| {
                    parts
                        .iter()
                        .map(|p| w(p) * p.quantiles[k].get(d).copied().unwrap_or(0.0))
                        .sum()
                })
                .collect();
        }
        Some(out)
    }

    fn shape_values(&self, v: &[f64]) -> Value {
        if self.image {
            Value::Array(v.iter().map(|x| json!([[x]])).collect())
        } else {
            json!(v)
        }
    }

    /// `{"min": [...], ..., "count": [N], "q01": [...], ...}`.
    pub fn to_json(&self) -> Value {
        let mut m = Map::new();
        m.insert("min".into(), self.shape_values(&self.min));
        m.insert("max".into(), self.shape_values(&self.max));
        m.insert("mean".into(), self.shape_values(&self.mean));
        m.insert("std".into(), self.shape_values(&self.std));
        m.insert("count".into(), json!([self.count]));
        for (k, (_, key)) in QUANTILES.iter().enumerate() {
            m.insert((*key).into(), self.shape_values(&self.quantiles[k]));
        }
        Value::Object(m)
    }

    /// Parse one feature's stats (any nesting); quantiles default to the mean if absent.
    pub fn from_json(v: &Value, image: bool) -> Option<FeatureStats> {
        let get = |k: &str| v.get(k).map(flatten_json);
        let mean = get("mean")?;
        let quantiles =
            std::array::from_fn(|k| get(QUANTILES[k].1).unwrap_or_else(|| mean.clone()));
        Some(FeatureStats {
            min: get("min")?,
            max: get("max")?,
            std: get("std")?,
            count: get("count")?.first().copied().unwrap_or(0.0) as u64,
            mean,
            quantiles,
            image,
        })
    }

    /// The value list of stat `key` ("count" gives `[count]`).
    pub fn values(&self, key: &str) -> Vec<f64> {
        match key {
            "min" => self.min.clone(),
            "max" => self.max.clone(),
            "mean" => self.mean.clone(),
            "std" => self.std.clone(),
            "count" => vec![self.count as f64],
            q => QUANTILES
                .iter()
                .position(|(_, k)| *k == q)
                .map(|i| self.quantiles[i].clone())
                .unwrap_or_default(),
        }
    }

    /// Rebuild from per-key flattened values (an episodes-parquet row).
    pub fn from_values(
        get: impl Fn(&str) -> Option<Vec<f64>>,
        image: bool,
    ) -> Option<FeatureStats> {
        let mean = get("mean")?;
        Some(FeatureStats {
            min: get("min")?,
            max: get("max")?,
            std: get("std")?,
            count: get("count")?.first().copied().unwrap_or(0.0) as u64,
            quantiles: std::array::from_fn(|k| get(QUANTILES[k].1).unwrap_or_else(|| mean.clone())),
            mean,
            image,
        })
    }
}

fn flatten_json(v: &Value) -> Vec<f64> {
    match v {
        Value::Array(a) => a.iter().flat_map(flatten_json).collect(),
        Value::Number(n) => vec![n.as_f64().unwrap_or(f64::NAN)],
        _ => vec![f64::NAN],
    }
}

/// Aggregate per-episode stats feature by feature (features missing somewhere are skipped).
pub fn aggregate(episodes: &[&Stats]) -> Stats {
    let Some(first) = episodes.first() else {
        return Vec::new();
    };
    first
        .iter()
        .filter_map(|(name, _)| {
            let parts: Vec<&FeatureStats> = episodes
                .iter()
                .filter_map(|e| e.iter().find(|(n, _)| n == name).map(|(_, s)| s))
                .collect();
            FeatureStats::aggregate(&parts).map(|s| (name.clone(), s))
        })
        .collect()
}

/// `meta/stats.json` content.
pub fn to_json(stats: &Stats) -> Value {
    let mut m = Map::new();
    for (n, s) in stats {
        m.insert(n.clone(), s.to_json());
    }
    Value::Object(m)
}

/// Parse `meta/stats.json`; features whose key contains "image" are image stats.
pub fn from_json(v: &Value) -> Option<Stats> {
    let o = v.as_object()?;
    o.iter()
        .map(|(n, s)| FeatureStats::from_json(s, n.contains("image")).map(|fs| (n.clone(), fs)))
        .collect()
}

/// Running per-channel statistics of RGB frames (exact, from 256-bin histograms), computed
/// on a stride-downsampled grid like lerobot's `auto_downsample_height_width` (~150 px).
#[derive(Debug, Clone)]
pub struct ImageStatsAcc {
    hist: [[u64; 256]; 3],
    frames: u64,
}

impl Default for ImageStatsAcc {
    fn default() -> Self {
        ImageStatsAcc {
            hist: [[0; 256]; 3],
            frames: 0,
        }
    }
}

impl ImageStatsAcc {
    pub fn add_frame(&mut self, rgb: &[u8], width: u32, height: u32) {
        let (w, h) = (width as usize, height as usize);
        if rgb.len() < w * h * 3 {
            return;
        }
        let big = w.max(h);
        let stride = if big >= 300 { (big / 150).max(1) } else { 1 };
        for y in (0..h).step_by(stride) {
            let row = &rgb[y * w * 3..(y + 1) * w * 3];
            for x in (0..w).step_by(stride) {
                for c in 0..3 {
                    self.hist[c][row[x * 3 + c] as usize] += 1;
                }
            }
        }
        self.frames += 1;
    }

    /// Stats in [0, 1] per channel; `count` is the number of frames (as in lerobot).
    pub fn finish(&self) -> Option<FeatureStats> {
        if self.frames == 0 {
            return None;
        }
        let mut s = FeatureStats {
            min: vec![],
            max: vec![],
            mean: vec![],
            std: vec![],
            count: self.frames,
            quantiles: Default::default(),
            image: true,
        };
        for h in &self.hist {
            let n: u64 = h.iter().sum();
            let min = h.iter().position(|c| *c > 0).unwrap_or(0);
            let max = h.iter().rposition(|c| *c > 0).unwrap_or(0);
            let mean = h
                .iter()
                .enumerate()
                .map(|(v, c)| v as f64 * *c as f64)
                .sum::<f64>()
                / n as f64;
            let var = h
                .iter()
                .enumerate()
                .map(|(v, c)| (v as f64 - mean).powi(2) * *c as f64)
                .sum::<f64>()
                / n as f64;
            // k-th smallest value (0-based) from the cumulative histogram
            let kth = |k: u64| -> f64 {
                let mut acc = 0;
                for (v, c) in h.iter().enumerate() {
                    acc += c;
                    if acc > k {
                        return v as f64;
                    }
                }
                255.0
            };
            s.min.push(min as f64 / 255.0);
            s.max.push(max as f64 / 255.0);
            s.mean.push(mean / 255.0);
            s.std.push(var.sqrt() / 255.0);
            for (k, (q, _)) in QUANTILES.iter().enumerate() {
                let pos = q * (n - 1) as f64;
                let lo = kth(pos.floor() as u64);
                let hi = kth(pos.ceil() as u64);
                s.quantiles[k].push((lo + (hi - lo) * (pos - pos.floor())) / 255.0);
            }
        }
        Some(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_stats_match_numpy() {
        // numpy: x = [[1, 10], [2, 20], [3, 30], [4, 40]]
        let v = [1.0, 10.0, 2.0, 20.0, 3.0, 30.0, 4.0, 40.0];
        let s = FeatureStats::from_rows(&v, 2).unwrap();
        assert_eq!(s.min, [1.0, 10.0]);
        assert_eq!(s.max, [4.0, 40.0]);
        assert_eq!(s.mean, [2.5, 25.0]);
        assert!((s.std[0] - 1.118033988749895).abs() < 1e-12); // population std
        assert_eq!(s.count, 4);
        // np.quantile([1,2,3,4], 0.1) = 1.3, 0.5 -> 2.5, 0.99 -> 3.97
        assert!((s.quantiles[1][0] - 1.3).abs() < 1e-12);
        assert!((s.quantiles[2][0] - 2.5).abs() < 1e-12);
        assert!((s.quantiles[4][0] - 3.97).abs() < 1e-12);
    }

    #[test]
    fn single_row_quantiles_are_the_mean() {
        let s = FeatureStats::from_rows(&[7.0], 1).unwrap();
        assert_eq!(s.quantiles[0], [7.0]);
        assert_eq!(s.std, [0.0]);
    }

    #[test]
    fn aggregation_equals_stats_of_the_concatenation_for_moments() {
        let a: Vec<f64> = (0..10).map(|i| i as f64).collect();
        let b: Vec<f64> = (0..30).map(|i| (i * i) as f64 * 0.1).collect();
        let all: Vec<f64> = a.iter().chain(&b).copied().collect();
        let sa = FeatureStats::from_rows(&a, 1).unwrap();
        let sb = FeatureStats::from_rows(&b, 1).unwrap();
        let agg = FeatureStats::aggregate(&[&sa, &sb]).unwrap();
        let exact = FeatureStats::from_rows(&all, 1).unwrap();
        assert_eq!(agg.count, 40);
        assert_eq!(agg.min, exact.min);
        assert_eq!(agg.max, exact.max);
        assert!((agg.mean[0] - exact.mean[0]).abs() < 1e-9);
        assert!((agg.std[0] - exact.std[0]).abs() < 1e-9);
        // quantiles: count-weighted mean of the parts (lerobot 0.4.4 behaviour)
        let q = 0.25 * sa.quantiles[2][0] + 0.75 * sb.quantiles[2][0];
        assert!((agg.quantiles[2][0] - q).abs() < 1e-12);
    }

    #[test]
    fn image_stats_are_per_channel_in_unit_range_and_serialise_as_c11() {
        let mut acc = ImageStatsAcc::default();
        // 2x1 image: pixel0 = (0, 255, 100), pixel1 = (255, 255, 100)
        acc.add_frame(&[0, 255, 100, 255, 255, 100], 2, 1);
        let s = acc.finish().unwrap();
        assert_eq!(s.min, [0.0, 1.0, 100.0 / 255.0]);
        assert_eq!(s.max, [1.0, 1.0, 100.0 / 255.0]);
        assert!((s.mean[0] - 0.5).abs() < 1e-12);
        assert!((s.std[0] - 0.5).abs() < 1e-12);
        assert_eq!(s.count, 1);
        let j = s.to_json();
        assert_eq!(j["min"], json!([[[0.0]], [[1.0]], [[100.0 / 255.0]]]));
        assert_eq!(j["count"], json!([1]));
        let back = FeatureStats::from_json(&j, true).unwrap();
        assert_eq!(back, s);
    }
}
