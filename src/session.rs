//! Session profiles (`sessions/*.toml`): which bench to drive, at what rate, with which
//! cameras, safety clamps, simulated faults, dataset and policy. Unknown keys and bad values
//! are errors that name the file, the key and what is allowed.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::robot::config::{ArmConfig, BackendKind};
use crate::robot::sim::{FaultConfig, TaskKind};

/// A session profile file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error("{path}: cannot read the session file: {source}")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}:{line}: {message}")]
    Parse {
        path: String,
        line: usize,
        message: String,
    },
    #[error("{path}: key `{key}`: {message}")]
    Value {
        path: String,
        key: String,
        message: String,
    },
}

/// `[session]`: rates and episode timing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionSection {
    pub name: String,
    pub backend: BackendKind,
    /// Control / recording rate, frames per second.
    #[serde(default = "default_fps")]
    pub fps: u32,
    /// Rate for plain teleoperation (armed Teleop, not recording, replaying or running a
    /// policy); the loop goes back to `fps` for every other mode. Default 60.
    #[serde(default = "default_teleop_fps")]
    pub teleop_fps: u32,
    /// Length of one recorded episode, seconds; also the maximum episode length for PACT's phase.
    #[serde(default = "default_episode_time")]
    pub episode_time_s: f64,
    /// Reset phase between episodes (teleop without recording), seconds.
    #[serde(default = "default_reset_time")]
    pub reset_time_s: f64,
    /// Episodes to record in one session.
    #[serde(default = "default_episodes")]
    pub episodes: usize,
}

fn default_fps() -> u32 {
    30
}
fn default_teleop_fps() -> u32 {
    60
}
fn default_episode_time() -> f64 {
    30.0
}
fn default_reset_time() -> f64 {
    5.0
}
fn default_episodes() -> usize {
    50
}

/// `[sim]`: the simulated bench.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimSection {
    pub task: TaskKind,
    #[serde(default)]
    pub seed: u64,
    /// Run the simulation paced to the wall clock (the console) or as fast as possible.
    #[serde(default = "default_true")]
    pub realtime: bool,
    /// Recording: an episode ends this many seconds after the task is done (as an operator
    /// ends a demonstration), so demonstrations do not end in long rests.
    #[serde(default = "default_settle_s")]
    pub settle_s: f64,
    /// Recording: run every episode for the full `episode_time_s` instead (an ablation).
    #[serde(default)]
    pub pad_episodes: bool,
    /// The follower's readings carry `observation.environment_state`, the task's object
    /// positions (layout per task in `robot::sim::tasks`), for checkpoints with that input.
    #[serde(default)]
    pub environment_state: bool,
}

fn default_true() -> bool {
    true
}

fn default_settle_s() -> f64 {
    0.5
}

impl SimSection {
    /// Seconds after success at which a recorded episode ends; None when episodes are padded.
    pub fn end_after_success_s(&self) -> Option<f64> {
        (!self.pad_episodes).then_some(self.settle_s)
    }
}

/// `[[cameras]]`: one camera.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSection {
    /// Feature name: the dataset key is `observation.images.<name>`.
    pub name: String,
    pub width: u32,
    pub height: u32,
    /// For real cameras: V4L2 index or device path. Ignored in the sim.
    #[serde(default)]
    pub device: Option<String>,
    #[serde(default = "default_fps")]
    pub fps: u32,
}

/// `[safety]`: clamps and watchdog thresholds. Everything is on by default.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetySection {
    /// Maximum change of a goal relative to the last observed position per tick (degrees;
    /// gripper units for the gripper). 0 disables the clamp (not recommended).
    pub max_relative_target: f32,
    /// Leader must be within this distance (per joint) of the follower to arm teleop.
    pub arm_distance: f32,
    /// Consecutive missed loop deadlines before an e-stop (one miss holds position).
    pub deadline_misses_to_estop: u32,
    /// A loop period longer than this factor × nominal counts as a missed deadline.
    pub deadline_factor: f64,
    /// Camera frame older than this (ms) → hold.
    pub max_frame_age_ms: f64,
    /// Consecutive bus failures before holding position.
    pub bus_failures_to_hold: u32,
    /// Consecutive bus failures before torque off.
    pub bus_failures_to_torque_off: u32,
    /// Servo temperature (°C) at which the run stops.
    pub max_temperature_c: f32,
    /// Servo load (% of max torque, absolute) held this many ticks → stop.
    pub max_load_pct: f32,
    pub overload_ticks: u32,
    /// Seconds for the parking ramp to the rest pose.
    pub park_time_s: f64,
}

impl Default for SafetySection {
    fn default() -> Self {
        SafetySection {
            max_relative_target: 10.0,
            arm_distance: 8.0,
            deadline_misses_to_estop: 5,
            deadline_factor: 1.5,
            max_frame_age_ms: 250.0,
            bus_failures_to_hold: 2,
            bus_failures_to_torque_off: 6,
            max_temperature_c: 65.0,
            max_load_pct: 90.0,
            overload_ticks: 30,
            park_time_s: 2.0,
        }
    }
}

/// `[dataset]`: where recordings go.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetSection {
    pub root: PathBuf,
    #[serde(default = "default_repo_id")]
    pub repo_id: String,
    /// Task string; defaults to the sim task's instruction.
    #[serde(default)]
    pub task: Option<String>,
    #[serde(default)]
    pub video: bool,
}

fn default_repo_id() -> String {
    "local/pact".to_string()
}

/// `[policy]`: the model to run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct PolicySection {
    /// Checkpoint directory to load at start (optional).
    pub checkpoint: Option<PathBuf>,
    /// Directories searched for checkpoints on the models screen.
    pub search: Vec<PathBuf>,
    /// Use temporal ensembling (model every tick).
    pub temporal_ensemble: Option<bool>,
    pub temporal_ensemble_coeff: Option<f32>,
    /// Where the model runs: `cpu` (absent: the CPU) or `cuda[:N]`.
    pub device: Option<crate::policy::PolicyDevice>,
}

/// `[ui]`: console look and keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct UiSection {
    /// Theme name (in `themes/`) or path to a theme TOML.
    pub theme: Option<String>,
    /// User keymap TOML overriding the defaults.
    pub keymap: Option<PathBuf>,
}

/// A whole session profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Session {
    pub session: SessionSection,
    #[serde(default)]
    pub sim: Option<SimSection>,
    #[serde(default)]
    pub robot: Option<ArmConfig>,
    #[serde(default)]
    pub leader: Option<ArmConfig>,
    #[serde(default)]
    pub cameras: Vec<CameraSection>,
    #[serde(default)]
    pub safety: SafetySection,
    #[serde(default)]
    pub faults: FaultConfig,
    #[serde(default)]
    pub dataset: Option<DatasetSection>,
    #[serde(default)]
    pub policy: PolicySection,
    #[serde(default)]
    pub ui: UiSection,
    /// The file this session was loaded from (not part of the TOML).
    #[serde(skip)]
    pub source: PathBuf,
}

impl Session {
    /// Load and validate a session file.
    pub fn load(path: &Path) -> Result<Session, SessionError> {
        let text = std::fs::read_to_string(path).map_err(|source| SessionError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parse and validate session TOML; `path` is used in messages.
    pub fn parse(text: &str, path: &Path) -> Result<Session, SessionError> {
        let p = path.display().to_string();
        let mut s: Session = toml::from_str(text).map_err(|e| {
            let line = e
                .span()
                .map(|r| text[..r.start.min(text.len())].matches('\n').count() + 1)
                .unwrap_or(0);
            SessionError::Parse {
                path: p.clone(),
                line,
                message: e.message().replace('\n', " "),
            }
        })?;
        s.source = path.to_path_buf();
        s.validate()?;
        Ok(s)
    }

    fn value_err(&self, key: &str, message: impl Into<String>) -> SessionError {
        SessionError::Value {
            path: self.source.display().to_string(),
            key: key.to_string(),
            message: message.into(),
        }
    }

    /// Check values serde cannot: ranges and cross-section consistency.
    pub fn validate(&self) -> Result<(), SessionError> {
        if let Some(sim) = &self.sim {
            if !(0.0..=5.0).contains(&sim.settle_s) {
                return Err(self.value_err(
                    "sim.settle_s",
                    format!("{} is out of range; use 0 to 5 seconds", sim.settle_s),
                ));
            }
        }
        let s = &self.session;
        if !(1..=240).contains(&s.fps) {
            return Err(self.value_err(
                "session.fps",
                format!("{} is out of range; use 1..=240", s.fps),
            ));
        }
        if !(1..=240).contains(&s.teleop_fps) {
            return Err(self.value_err(
                "session.teleop_fps",
                format!("{} is out of range; use 1..=240", s.teleop_fps),
            ));
        }
        if !(s.episode_time_s > 0.0 && s.episode_time_s <= 3600.0) {
            return Err(self.value_err(
                "session.episode_time_s",
                "must be > 0 and at most 3600 seconds",
            ));
        }
        if !(s.reset_time_s >= 0.0 && s.reset_time_s <= 3600.0) {
            return Err(
                self.value_err("session.reset_time_s", "must be between 0 and 3600 seconds")
            );
        }
        match s.backend {
            BackendKind::Sim => {
                if self.sim.is_none() {
                    return Err(self.value_err(
                        "sim",
                        "backend = \"sim\" needs a [sim] section with `task = \"feeding\"|\"wiping\"|\"fetching\"`",
                    ));
                }
            }
            _ => {
                if self.robot.is_none() {
                    return Err(self.value_err(
                        "robot",
                        format!(
                            "backend = \"{}\" needs a [robot] section with `port` and `id`",
                            s.backend.label()
                        ),
                    ));
                }
            }
        }
        let mut names = std::collections::HashSet::new();
        for (i, c) in self.cameras.iter().enumerate() {
            let key = format!("cameras[{i}]");
            if c.name.is_empty()
                || !c
                    .name
                    .chars()
                    .all(|ch| ch.is_ascii_alphanumeric() || ch == '_')
            {
                return Err(self.value_err(
                    &format!("{key}.name"),
                    format!(
                        "`{}` is not a valid camera name; use letters, digits and _",
                        c.name
                    ),
                ));
            }
            if !names.insert(c.name.clone()) {
                return Err(self.value_err(
                    &format!("{key}.name"),
                    format!("camera `{}` is listed twice", c.name),
                ));
            }
            if !(8..=4096).contains(&c.width) || !(8..=4096).contains(&c.height) {
                return Err(self.value_err(
                    &format!("{key}.width"),
                    format!(
                        "{}x{} is not a usable size; use 8..=4096 per side",
                        c.width, c.height
                    ),
                ));
            }
        }
        let f = &self.safety;
        if !(f.max_relative_target >= 0.0 && f.max_relative_target <= 180.0) {
            return Err(self.value_err(
                "safety.max_relative_target",
                "must be between 0 (off) and 180 degrees",
            ));
        }
        if f.deadline_factor < 1.0 {
            return Err(self.value_err("safety.deadline_factor", "must be at least 1.0"));
        }
        if f.bus_failures_to_torque_off < f.bus_failures_to_hold {
            return Err(self.value_err(
                "safety.bus_failures_to_torque_off",
                "must be at least safety.bus_failures_to_hold",
            ));
        }
        let q = &self.faults;
        if !(0.0..=1.0).contains(&q.drop_read_rate) {
            return Err(self.value_err("faults.drop_read_rate", "must be a probability in [0, 1]"));
        }
        if q.error_joint >= crate::robot::NUM_JOINTS {
            return Err(self.value_err("faults.error_joint", "must be a joint index 0..=5"));
        }
        if q.read_latency_ms < 0.0 || q.camera_stall_after_s < 0.0 || q.error_after_s < 0.0 {
            return Err(self.value_err("faults", "latencies and times must not be negative"));
        }
        if let Some(p) = &self.policy.temporal_ensemble_coeff {
            if !(0.0..=1.0).contains(p) {
                return Err(self.value_err(
                    "policy.temporal_ensemble_coeff",
                    "must be in [0, 1] (LeRobot uses 0.01)",
                ));
            }
        }
        Ok(())
    }

    /// Frames in one episode at the session rate: the PACT phase denominator.
    pub fn max_episode_frames(&self) -> usize {
        (self.session.episode_time_s * self.session.fps as f64).round() as usize
    }

    /// The task string recorded with episodes.
    pub fn task_string(&self) -> String {
        if let Some(t) = self.dataset.as_ref().and_then(|d| d.task.clone()) {
            return t;
        }
        match &self.sim {
            Some(sim) => sim.task.instruction().to_string(),
            None => "teleoperated demonstration".to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MIN: &str = r#"
[session]
name = "t"
backend = "sim"
[sim]
task = "feeding"
"#;

    #[test]
    fn minimal_sim_session_gets_defaults() {
        let s = Session::parse(MIN, Path::new("t.toml")).unwrap();
        assert_eq!(s.session.fps, 30);
        assert_eq!(s.safety.max_relative_target, 10.0);
        assert_eq!(s.max_episode_frames(), 900);
        assert!(!s.sim.unwrap().environment_state, "off by default");
    }

    #[test]
    fn environment_state_is_a_boolean() {
        let on = MIN.replace(
            "task = \"feeding\"",
            "task = \"feeding\"\nenvironment_state = true",
        );
        let s = Session::parse(&on, Path::new("t.toml")).unwrap();
        assert!(s.sim.unwrap().environment_state);
        let bad = MIN.replace(
            "task = \"feeding\"",
            "task = \"feeding\"\nenvironment_state = \"yes\"",
        );
        let e = Session::parse(&bad, Path::new("bad.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("bad.toml:7:") && e.contains("bool"), "{e}");
    }

    #[test]
    fn unknown_key_names_file_line_and_key() {
        let text = MIN.replace("task = \"feeding\"", "task = \"feeding\"\nspeed = 3");
        let e = Session::parse(&text, Path::new("bad.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("bad.toml:7:"), "{e}");
        assert!(e.contains("speed"), "{e}");
    }

    #[test]
    fn bad_task_lists_allowed_values() {
        let text = MIN.replace("feeding", "cooking");
        let e = Session::parse(&text, Path::new("bad.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("cooking") && e.contains("wiping"), "{e}");
    }

    #[test]
    fn out_of_range_value_names_key() {
        let text = format!("{MIN}\n[faults]\ndrop_read_rate = 2.0\n");
        let e = Session::parse(&text, Path::new("bad.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("faults.drop_read_rate"), "{e}");
    }
}
