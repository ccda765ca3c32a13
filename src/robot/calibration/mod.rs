//! LeRobot calibration files (`{motor: {id, drive_mode, homing_offset, range_min, range_max}}`,
//! 4-space indented JSON as draccus writes it): reading, writing byte-compatibly, locating them
//! in LeRobot's calibration directory, the raw ↔ normalised formulas (RANGE_M100_100,
//! RANGE_0_100, DEGREES) exactly as LeRobot computes them, and half-turn homing.

pub mod procedure;

use std::path::{Path, PathBuf};

use serde::Serialize;

/// Calibration problems, each naming the file or motor and the fix.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error("{path}: cannot read the calibration file: {source}")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a LeRobot calibration file: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: cannot write the calibration file: {source}")]
    Write {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("no calibration `{id}.json` found; looked in: {searched}. Run `pact calibrate` first")]
    NotFound { id: String, searched: String },
    #[error("calibration does not match the arm: motor `{motor}`: {why}")]
    Mismatch { motor: String, why: String },
    #[error("motor `{motor}`: {why}")]
    Homing { motor: String, why: String },
}

/// One motor's entry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct MotorCalibration {
    pub id: i64,
    pub drive_mode: i64,
    pub homing_offset: i64,
    pub range_min: i64,
    pub range_max: i64,
}

/// A calibration file: motors in file (= bus) order.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub motors: Vec<(String, MotorCalibration)>,
    /// Whether the file ended with a newline (kept on write for a byte-identical round trip).
    pub trailing_newline: bool,
}

const FIELDS: [&str; 5] = [
    "id",
    "drive_mode",
    "homing_offset",
    "range_min",
    "range_max",
];

impl Calibration {
    /// Parse file text; `path` is only used in messages.
    pub fn parse(text: &str, path: &Path) -> Result<Calibration, CalibrationError> {
        let p = path.display().to_string();
        let err = |message: String| CalibrationError::Parse {
            path: p.clone(),
            message,
        };
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| err(e.to_string()))?;
        let obj = value
            .as_object()
            .ok_or_else(|| err("the top level must be an object keyed by motor name (this looks like the pre-0.2 list format; recalibrate)".into()))?;
        let mut motors = Vec::with_capacity(obj.len());
        for (name, m) in obj {
            let m = m.as_object().ok_or_else(|| {
                err(format!(
                    "motor `{name}` must be an object with {}",
                    FIELDS.join(", ")
                ))
            })?;
            let mut vals = [0i64; 5];
            for (i, f) in FIELDS.iter().enumerate() {
                vals[i] = m
                    .get(*f)
                    .and_then(serde_json::Value::as_i64)
                    .ok_or_else(|| {
                        err(format!(
                            "motor `{name}`: field `{f}` is missing or not an integer"
                        ))
                    })?;
            }
            if let Some(extra) = m.keys().find(|k| !FIELDS.contains(&k.as_str())) {
                return Err(err(format!("motor `{name}`: unknown field `{extra}`")));
            }
            let c = MotorCalibration {
                id: vals[0],
                drive_mode: vals[1],
                homing_offset: vals[2],
                range_min: vals[3],
                range_max: vals[4],
            };
            if c.range_min > c.range_max {
                return Err(err(format!(
                    "motor `{name}`: range_min {} > range_max {}",
                    c.range_min, c.range_max
                )));
            }
            motors.push((name.clone(), c));
        }
        Ok(Calibration {
            motors,
            trailing_newline: text.ends_with('\n'),
        })
    }

    pub fn load(path: &Path) -> Result<Calibration, CalibrationError> {
        let text = std::fs::read_to_string(path).map_err(|source| CalibrationError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Calibration::parse(&text, path)
    }

    /// The JSON text LeRobot writes (`json.dump(..., indent=4)`).
    pub fn to_json(&self) -> String {
        let mut map = serde_json::Map::new();
        for (name, m) in &self.motors {
            map.insert(name.clone(), serde_json::to_value(m).unwrap_or_default());
        }
        let mut out = Vec::new();
        let fmt = serde_json::ser::PrettyFormatter::with_indent(b"    ");
        let mut ser = serde_json::Serializer::with_formatter(&mut out, fmt);
        // Serialising a Map of integers cannot fail.
        let _ = serde_json::Value::Object(map).serialize(&mut ser);
        let mut s = String::from_utf8(out).unwrap_or_default();
        if self.trailing_newline {
            s.push('\n');
        }
        s
    }

    /// Write the file, creating its directory.
    pub fn save(&self, path: &Path) -> Result<(), CalibrationError> {
        let werr = |source| CalibrationError::Write {
            path: path.display().to_string(),
            source,
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(werr)?;
        }
        std::fs::write(path, self.to_json()).map_err(werr)
    }

    pub fn get(&self, motor: &str) -> Option<&MotorCalibration> {
        self.motors.iter().find(|(n, _)| n == motor).map(|(_, m)| m)
    }

    /// Check the file covers exactly these motors with these ids.
    pub fn check_motors(&self, motors: &[(&str, u8)]) -> Result<(), CalibrationError> {
        for (name, id) in motors {
            let m = self.get(name).ok_or_else(|| CalibrationError::Mismatch {
                motor: name.to_string(),
                why: "missing from the calibration file".into(),
            })?;
            if m.id != *id as i64 {
                return Err(CalibrationError::Mismatch {
                    motor: name.to_string(),
                    why: format!("file says id {}, the arm uses id {id}", m.id),
                });
            }
        }
        if let Some((extra, _)) = self
            .motors
            .iter()
            .find(|(n, _)| !motors.iter().any(|(m, _)| m == n))
        {
            return Err(CalibrationError::Mismatch {
                motor: extra.clone(),
                why: "not a motor of this arm".into(),
            });
        }
        Ok(())
    }
}

/// LeRobot's normalisation modes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NormMode {
    RangeM100_100,
    Range0_100,
    Degrees,
}

/// Steps per turn minus one (LeRobot's `resolution - 1`).
pub const MAX_RES: f64 = 4095.0;

/// Raw Present_Position → normalised value (LeRobot `_normalize`).
pub fn normalize(raw: i64, c: &MotorCalibration, mode: NormMode, apply_drive_mode: bool) -> f64 {
    let (min, max) = (c.range_min as f64, c.range_max as f64);
    let inv = apply_drive_mode && c.drive_mode != 0;
    match mode {
        NormMode::RangeM100_100 => {
            if max == min {
                return 0.0;
            }
            let b = (raw as f64).clamp(min, max);
            let n = (b - min) / (max - min) * 200.0 - 100.0;
            if inv {
                -n
            } else {
                n
            }
        }
        NormMode::Range0_100 => {
            if max == min {
                return 0.0;
            }
            let b = (raw as f64).clamp(min, max);
            let n = (b - min) / (max - min) * 100.0;
            if inv {
                100.0 - n
            } else {
                n
            }
        }
        NormMode::Degrees => {
            let mid = (min + max) / 2.0;
            (raw as f64 - mid) * 360.0 / MAX_RES
        }
    }
}

/// Normalised goal → raw Goal_Position (LeRobot `_unnormalize`, `int()` truncation).
pub fn unnormalize(
    value: f64,
    c: &MotorCalibration,
    mode: NormMode,
    apply_drive_mode: bool,
) -> i64 {
    let (min, max) = (c.range_min as f64, c.range_max as f64);
    let inv = apply_drive_mode && c.drive_mode != 0;
    let v = if value.is_finite() { value } else { 0.0 };
    match mode {
        NormMode::RangeM100_100 => {
            let n = if inv { -v } else { v }.clamp(-100.0, 100.0);
            (((n + 100.0) / 200.0) * (max - min) + min) as i64
        }
        NormMode::Range0_100 => {
            let n = if inv { 100.0 - v } else { v }.clamp(0.0, 100.0);
            ((n / 100.0) * (max - min) + min) as i64
        }
        NormMode::Degrees => {
            let mid = (min + max) / 2.0;
            (v * MAX_RES / 360.0 + mid) as i64
        }
    }
}

/// The range of normalised values a calibrated joint can reach.
pub fn normalized_range(c: &MotorCalibration, mode: NormMode) -> (f64, f64) {
    match mode {
        NormMode::RangeM100_100 => (-100.0, 100.0),
        NormMode::Range0_100 => (0.0, 100.0),
        NormMode::Degrees => (
            normalize(c.range_min, c, mode, false),
            normalize(c.range_max, c, mode, false),
        ),
    }
}

/// Feetech half-turn homing: `offset = pos − 2047`, which must fit the 11-bit magnitude.
pub fn half_turn_offset_feetech(motor: &str, raw: i64) -> Result<i64, CalibrationError> {
    let off = raw - 2047;
    if off.abs() > 2047 {
        return Err(CalibrationError::Homing {
            motor: motor.to_string(),
            why: format!("raw position {raw} gives offset {off}, beyond ±2047; move the joint a little off its end stop and retry"),
        });
    }
    Ok(off)
}

/// Dynamixel half-turn homing: `offset = 2047 − pos`.
pub fn half_turn_offset_dynamixel(raw: i64) -> i64 {
    2047 - raw
}

/// Robots (followers) or teleoperators (leaders): LeRobot's two calibration subtrees.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeviceKind {
    Robot,
    Teleoperator,
}

impl DeviceKind {
    pub fn dir(self) -> &'static str {
        match self {
            DeviceKind::Robot => "robots",
            DeviceKind::Teleoperator => "teleoperators",
        }
    }
}

/// LeRobot's calibration root: `HF_LEROBOT_CALIBRATION`, else `HF_LEROBOT_HOME/calibration`,
/// else `HF_HOME/lerobot/calibration`, else `~/.cache/huggingface/lerobot/calibration`.
pub fn calibration_root() -> PathBuf {
    let env = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    if let Some(p) = env("HF_LEROBOT_CALIBRATION") {
        return p;
    }
    if let Some(p) = env("HF_LEROBOT_HOME") {
        return p.join("calibration");
    }
    let hf_home = env("HF_HOME").unwrap_or_else(|| {
        env("HOME")
            .unwrap_or_else(|| PathBuf::from("."))
            .join(".cache")
            .join("huggingface")
    });
    hf_home.join("lerobot").join("calibration")
}

/// Every path a calibration `id` may live at, newest LeRobot layout first.
pub fn candidate_paths(root: &Path, kind: DeviceKind, classes: &[&str], id: &str) -> Vec<PathBuf> {
    classes
        .iter()
        .map(|c| root.join(kind.dir()).join(c).join(format!("{id}.json")))
        .collect()
}

/// Find an existing calibration file (`dir` overrides the root and is searched directly too).
pub fn find(
    dir: Option<&Path>,
    kind: DeviceKind,
    classes: &[&str],
    id: &str,
) -> Result<PathBuf, CalibrationError> {
    let mut candidates = Vec::new();
    if let Some(d) = dir {
        candidates.push(d.join(format!("{id}.json")));
        candidates.extend(candidate_paths(d, kind, classes, id));
    } else {
        candidates.extend(candidate_paths(&calibration_root(), kind, classes, id));
    }
    candidates
        .iter()
        .find(|p| p.is_file())
        .cloned()
        .ok_or_else(|| CalibrationError::NotFound {
            id: id.to_string(),
            searched: candidates
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = r#"{
    "shoulder_pan": {
        "id": 1,
        "drive_mode": 0,
        "homing_offset": -1399,
        "range_min": 874,
        "range_max": 2979
    },
    "shoulder_lift": {
        "id": 2,
        "drive_mode": 0,
        "homing_offset": -766,
        "range_min": 970,
        "range_max": 3048
    },
    "elbow_flex": {
        "id": 3,
        "drive_mode": 0,
        "homing_offset": 1011,
        "range_min": 1005,
        "range_max": 3219
    },
    "wrist_flex": {
        "id": 4,
        "drive_mode": 0,
        "homing_offset": -877,
        "range_min": 908,
        "range_max": 3076
    },
    "wrist_roll": {
        "id": 5,
        "drive_mode": 0,
        "homing_offset": 1512,
        "range_min": 0,
        "range_max": 4095
    },
    "gripper": {
        "id": 6,
        "drive_mode": 0,
        "homing_offset": 1316,
        "range_min": 2021,
        "range_max": 3469
    }
}"#;

    fn cal(min: i64, max: i64) -> MotorCalibration {
        MotorCalibration {
            id: 1,
            drive_mode: 0,
            homing_offset: 0,
            range_min: min,
            range_max: max,
        }
    }

    #[test]
    fn lerobot_file_round_trips_byte_for_byte() {
        let c = Calibration::parse(EXAMPLE, Path::new("x.json")).unwrap();
        assert_eq!(c.motors.len(), 6);
        assert_eq!(c.get("elbow_flex").unwrap().homing_offset, 1011);
        assert_eq!(c.to_json(), EXAMPLE);
        let with_nl = format!("{EXAMPLE}\n");
        assert_eq!(
            Calibration::parse(&with_nl, Path::new("x"))
                .unwrap()
                .to_json(),
            with_nl
        );
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("robots/so_follower/arm.json");
        c.save(&p).unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), EXAMPLE);
    }

    #[test]
    fn bad_files_name_the_problem() {
        let e = Calibration::parse("[1,2]", Path::new("old.json"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("old.json") && e.contains("pre-0.2"), "{e}");
        let e = Calibration::parse(r#"{"gripper": {"id": 6}}"#, Path::new("a.json"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("drive_mode"), "{e}");
        let c = Calibration::parse(EXAMPLE, Path::new("x")).unwrap();
        let e = c
            .check_motors(&[("shoulder_pan", 2)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("shoulder_pan") && e.contains("id 1"), "{e}");
    }

    #[test]
    fn worked_normalisation_vectors() {
        let pan = cal(874, 2979);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-5;
        assert!(close(
            normalize(874, &pan, NormMode::Degrees, true),
            -92.527473
        ));
        assert!(close(
            normalize(2047, &pan, NormMode::Degrees, true),
            10.593407
        ));
        assert!(close(
            normalize(2979, &pan, NormMode::Degrees, true),
            92.527473
        ));
        assert!(close(
            normalize(3029, &pan, NormMode::Degrees, true),
            96.923077
        ));
        assert!(close(
            normalize(874, &pan, NormMode::RangeM100_100, true),
            -100.0
        ));
        assert!(close(
            normalize(2047, &pan, NormMode::RangeM100_100, true),
            11.448931
        ));
        assert!(close(
            normalize(3029, &pan, NormMode::RangeM100_100, true),
            100.0
        ));
        let roll = cal(0, 4095);
        assert!(close(normalize(0, &roll, NormMode::Degrees, true), -180.0));
        assert!(close(
            normalize(4095, &roll, NormMode::Degrees, true),
            180.0
        ));
        assert!(close(
            normalize(2047, &roll, NormMode::Degrees, true),
            -0.043956
        ));
        let grip = cal(2021, 3469);
        assert!(close(
            normalize(2021, &grip, NormMode::Range0_100, true),
            0.0
        ));
        assert!(close(
            normalize(2745, &grip, NormMode::Range0_100, true),
            50.0
        ));
        assert!(close(
            normalize(2047, &grip, NormMode::Range0_100, true),
            1.795580
        ));
        assert_eq!(unnormalize(10.5, &pan, NormMode::Degrees, true), 2045);
        assert_eq!(unnormalize(-90.0, &pan, NormMode::Degrees, true), 902);
        assert_eq!(unnormalize(90.0, &pan, NormMode::Degrees, true), 2950);
        assert_eq!(unnormalize(10.5, &pan, NormMode::RangeM100_100, true), 2037);
        assert_eq!(unnormalize(-90.0, &pan, NormMode::RangeM100_100, true), 979);
        assert_eq!(unnormalize(25.0, &grip, NormMode::Range0_100, true), 2383);
        assert_eq!(unnormalize(120.0, &grip, NormMode::Range0_100, true), 3469);
    }

    #[test]
    fn drive_mode_inverts_range_modes_only() {
        let mut c = cal(1000, 3000);
        c.drive_mode = 1;
        assert_eq!(normalize(1000, &c, NormMode::RangeM100_100, true), 100.0);
        assert_eq!(normalize(1000, &c, NormMode::RangeM100_100, false), -100.0);
        assert_eq!(normalize(1000, &c, NormMode::Range0_100, true), 100.0);
        assert_eq!(unnormalize(100.0, &c, NormMode::Range0_100, true), 1000);
        assert_eq!(normalize(2000, &c, NormMode::Degrees, true), 0.0);
    }

    #[test]
    fn half_turn_homing() {
        let h = |raw| half_turn_offset_feetech("m", raw).ok();
        assert_eq!(h(0), Some(-2047));
        assert_eq!(h(1000), Some(-1047));
        assert_eq!(h(3000), Some(953));
        assert_eq!(h(4094), Some(2047));
        assert_eq!(h(4095), None);
        assert_eq!(half_turn_offset_dynamixel(3000), -953);
    }

    #[test]
    fn finds_files_in_both_lerobot_folders() {
        let dir = tempfile::tempdir().unwrap();
        let classes = ["so_follower", "so101_follower"];
        let e = find(Some(dir.path()), DeviceKind::Robot, &classes, "arm")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("so101_follower") && e.contains("pact calibrate"),
            "{e}"
        );
        let old = dir.path().join("robots/so101_follower/arm.json");
        std::fs::create_dir_all(old.parent().unwrap()).unwrap();
        std::fs::write(&old, EXAMPLE).unwrap();
        assert_eq!(
            find(Some(dir.path()), DeviceKind::Robot, &classes, "arm").unwrap(),
            old
        );
        let new = dir.path().join("robots/so_follower/arm.json");
        std::fs::create_dir_all(new.parent().unwrap()).unwrap();
        std::fs::write(&new, EXAMPLE).unwrap();
        assert_eq!(
            find(Some(dir.path()), DeviceKind::Robot, &classes, "arm").unwrap(),
            new
        );
    }
}
