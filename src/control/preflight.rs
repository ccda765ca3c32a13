//! Pre-flight checks run while arming: calibration present and matching (hardware backends),
//! the policy's input features (camera names and count, image sizes, state dimension, fps,
//! environment state) against the connected bench, and the leader close to the follower for teleop and recording.
//! Any mismatch refuses to arm; each problem is one readable diff line for the console.

use std::path::{Path, PathBuf};

use super::snapshot::ArmedMode;
use crate::policy::PolicySpec;
use crate::robot::config::BackendKind;
use crate::robot::{Joints, JOINT_NAMES, NUM_JOINTS};
use crate::session::Session;

/// What the connected bench offers, gathered by the loop before the checks.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchFacts {
    /// (name, height, width) of each connected camera, in bench order.
    pub cameras: Vec<(String, u32, u32)>,
    pub state_dim: usize,
    /// Length of the `observation.environment_state` the follower's readings carry (the sim
    /// with `[sim] environment_state = true`); None when they carry none.
    pub env_state_dim: Option<usize>,
    pub fps: u32,
    /// Last observed follower position (None if the read failed).
    pub follower: Option<Joints>,
    /// Leader position (None if there is no leader or the read failed).
    pub leader: Option<Joints>,
    pub has_leader: bool,
}

/// The calibration file of a hardware arm, or why there is none.
#[derive(Debug, Clone, PartialEq)]
pub enum CalibrationStatus {
    /// The simulator needs no calibration.
    NotNeeded,
    /// Found and consistent with the arm's motors.
    Ok(PathBuf),
    /// Problems, one line each.
    Bad(Vec<String>),
}

/// Everything pre-flight compares, for one arming request.
pub struct PreflightInput<'a> {
    pub mode: ArmedMode,
    pub bench: &'a BenchFacts,
    pub policy: Option<&'a PolicySpec>,
    pub calibration: &'a CalibrationStatus,
    /// Per-joint distance the leader may be from the follower to arm teleop.
    pub arm_distance: f32,
    /// A replay episode is selected and loaded (Replay only).
    pub replay_ready: bool,
    /// A dataset sink is attached (Record only).
    pub sink_ready: bool,
}

/// Per-joint |leader − follower| for the teleop arming display.
pub fn leader_distance(leader: &Joints, follower: &Joints) -> Joints {
    let mut d = [0f32; NUM_JOINTS];
    for (i, v) in d.iter_mut().enumerate() {
        *v = (leader[i] - follower[i]).abs();
    }
    d
}

/// Run every check for the mode; `Err` holds the diff lines.
pub fn check(input: &PreflightInput<'_>) -> Result<(), Vec<String>> {
    let mut lines = Vec::new();
    if let CalibrationStatus::Bad(problems) = input.calibration {
        lines.extend(problems.iter().cloned());
    }
    let b = input.bench;
    if b.follower.is_none() {
        lines.push("follower: could not read the arm's position (check the bus and power)".into());
    }
    match input.mode {
        ArmedMode::Teleop | ArmedMode::Record => {
            check_leader(b, input.arm_distance, &mut lines);
            if input.mode == ArmedMode::Record && !input.sink_ready {
                lines.push("record: no dataset is open (set [dataset] root in the session)".into());
            }
        }
        ArmedMode::Replay => {
            if !input.replay_ready {
                lines.push("replay: no episode selected (pick one on the replay screen)".into());
            }
        }
        ArmedMode::Policy => match input.policy {
            None => {
                lines.push("policy: no checkpoint loaded (load one on the models screen)".into())
            }
            Some(spec) => check_features(spec, b, &mut lines),
        },
    }
    if lines.is_empty() {
        Ok(())
    } else {
        Err(lines)
    }
}

fn check_leader(b: &BenchFacts, arm_distance: f32, lines: &mut Vec<String>) {
    if !b.has_leader {
        lines.push("leader: this bench has no leader arm (add a [leader] section)".into());
        return;
    }
    let (Some(leader), Some(follower)) = (b.leader, b.follower) else {
        lines.push("leader: could not read the leader's position".into());
        return;
    };
    let d = leader_distance(&leader, &follower);
    for (j, dist) in d.iter().enumerate() {
        if *dist > arm_distance {
            lines.push(format!(
                "leader: {} is {:.1} away from the follower (leader {:.1}, follower {:.1}; must be within {:.1}): move the leader closer",
                JOINT_NAMES[j], dist, leader[j], follower[j], arm_distance
            ));
        }
    }
}

/// The model's input features against the bench, as `model … | bench …` lines.
pub fn check_features(spec: &PolicySpec, b: &BenchFacts, lines: &mut Vec<String>) {
    if spec.state_dim != b.state_dim {
        lines.push(format!(
            "state dim: model {} | bench {}",
            spec.state_dim, b.state_dim
        ));
    }
    if spec.action_dim != b.state_dim {
        lines.push(format!(
            "action dim: model {} | bench {}",
            spec.action_dim, b.state_dim
        ));
    }
    check_env_state(spec, b, lines);
    if let Some(fps) = spec.fps {
        if fps != b.fps {
            lines.push(format!("fps: model {fps} | session {}", b.fps));
        }
    }
    let model_names: Vec<&str> = spec.cameras.iter().map(|(n, _)| n.as_str()).collect();
    let bench_names: Vec<&str> = b.cameras.iter().map(|(n, _, _)| n.as_str()).collect();
    if model_names.len() != bench_names.len() {
        lines.push(format!(
            "camera count: model {} [{}] | bench {} [{}]",
            model_names.len(),
            model_names.join(", "),
            bench_names.len(),
            bench_names.join(", ")
        ));
    }
    for (name, [c, h, w]) in &spec.cameras {
        match b.cameras.iter().find(|(n, _, _)| n == name) {
            None => lines.push(format!(
                "camera `{name}`: model expects it | bench has no such camera (have: {})",
                bench_names.join(", ")
            )),
            Some((_, bh, bw)) => {
                if *c != 3 || *h != *bh as usize || *w != *bw as usize {
                    lines.push(format!(
                        "camera `{name}`: model {c}x{h}x{w} | bench 3x{bh}x{bw}"
                    ));
                }
            }
        }
    }
    for name in &bench_names {
        if !model_names.contains(name) {
            lines.push(format!(
                "camera `{name}`: model does not use it | bench has it"
            ));
        }
    }
}

/// A model with an environment-state input needs a bench that publishes one of its length.
fn check_env_state(spec: &PolicySpec, b: &BenchFacts, lines: &mut Vec<String>) {
    let want = spec.env_state_dim;
    match b.env_state_dim {
        _ if want == 0 => {}
        None => lines.push(format!(
            "environment state: model needs {want} values | bench publishes none (set `environment_state = true` in the session's [sim] section; only the sim has one)"
        )),
        Some(n) if n != want => lines.push(format!(
            "environment state: model {want} values | bench {n} (this task's [sim] environment_state layout is not the one the model was trained on)"
        )),
        Some(_) => {}
    }
}

/// Where LeRobot keeps calibration files: `--calibration_dir`, `HF_LEROBOT_CALIBRATION`,
/// `HF_LEROBOT_HOME/calibration`, `HF_HOME/lerobot/calibration`, `~/.cache/huggingface/...`.
fn calibration_roots() -> Vec<PathBuf> {
    let mut roots = Vec::new();
    if let Some(p) = std::env::var_os("HF_LEROBOT_CALIBRATION") {
        roots.push(PathBuf::from(p));
    }
    if let Some(p) = std::env::var_os("HF_LEROBOT_HOME") {
        roots.push(PathBuf::from(p).join("calibration"));
    }
    if let Some(p) = std::env::var_os("HF_HOME") {
        roots.push(PathBuf::from(p).join("lerobot").join("calibration"));
    }
    if let Some(home) = std::env::var_os("HOME") {
        roots.push(PathBuf::from(home).join(".cache/huggingface/lerobot/calibration"));
    }
    roots
}

/// Candidate calibration files of the session's follower, in lookup order.
pub fn calibration_candidates(session: &Session) -> Vec<PathBuf> {
    let Some(robot) = &session.robot else {
        return Vec::new();
    };
    let file = format!("{}.json", robot.id);
    if let Some(dir) = &robot.calibration_dir {
        return vec![dir.join(&file)];
    }
    let classes: &[&str] = match session.session.backend {
        BackendKind::So100 => &["so100_follower", "so_follower"],
        BackendKind::So101 => &["so101_follower", "so_follower"],
        BackendKind::Koch => &["koch_follower"],
        BackendKind::Sim => &[],
    };
    let mut out = Vec::new();
    for root in calibration_roots() {
        for class in classes {
            out.push(root.join("robots").join(class).join(&file));
        }
    }
    out
}

/// Find and check the follower's calibration file.
pub fn calibration_status(session: &Session) -> CalibrationStatus {
    if session.session.backend == BackendKind::Sim {
        return CalibrationStatus::NotNeeded;
    }
    let candidates = calibration_candidates(session);
    let Some(path) = candidates.iter().find(|p| p.is_file()) else {
        let looked: Vec<String> = candidates.iter().map(|p| p.display().to_string()).collect();
        return CalibrationStatus::Bad(vec![format!(
            "calibration: no file found (looked in {}); run `pact calibrate`",
            looked.join(", ")
        )]);
    };
    match check_calibration_file(path) {
        Ok(()) => CalibrationStatus::Ok(path.clone()),
        Err(lines) => CalibrationStatus::Bad(lines),
    }
}

/// A LeRobot calibration file must name the six motors in bus order with ids 1–6 and a
/// non-empty raw range each.
pub fn check_calibration_file(path: &Path) -> Result<(), Vec<String>> {
    let p = path.display();
    let text = std::fs::read_to_string(path)
        .map_err(|e| vec![format!("calibration {p}: cannot read: {e}")])?;
    let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
        vec![format!(
            "calibration {p}: not valid JSON: {e}; run `pact calibrate` again"
        )]
    })?;
    let Some(map) = value.as_object() else {
        return Err(vec![format!(
            "calibration {p}: expected an object keyed by motor name"
        )]);
    };
    let mut lines = Vec::new();
    for (i, name) in JOINT_NAMES.iter().enumerate() {
        let Some(m) = map.get(*name) else {
            lines.push(format!("calibration {p}: motor `{name}` is missing (old pre-0.2 format?); run `pact calibrate`"));
            continue;
        };
        let field = |k: &str| m.get(k).and_then(serde_json::Value::as_i64);
        match field("id") {
            Some(id) if id == i as i64 + 1 => {}
            other => lines.push(format!(
                "calibration {p}: `{name}` has id {other:?}, the arm has id {}",
                i + 1
            )),
        }
        match (field("range_min"), field("range_max")) {
            (Some(lo), Some(hi)) if lo < hi => {}
            (lo, hi) => lines.push(format!(
                "calibration {p}: `{name}` range {lo:?}..{hi:?} is empty or missing; recalibrate"
            )),
        }
    }
    if lines.is_empty() {
        Ok(())
    } else {
        Err(lines)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bench() -> BenchFacts {
        BenchFacts {
            cameras: vec![("top".into(), 96, 128), ("side".into(), 96, 128)],
            state_dim: 6,
            env_state_dim: None,
            fps: 30,
            follower: Some([0.0; 6]),
            leader: Some([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            has_leader: true,
        }
    }

    fn spec() -> PolicySpec {
        PolicySpec {
            arch: "pact".into(),
            dim: 64,
            chunk_size: 20,
            n_action_steps: 20,
            temporal_ensemble_coeff: None,
            state_dim: 6,
            action_dim: 6,
            cameras: vec![("top".into(), [3, 96, 128]), ("side".into(), [3, 96, 128])],
            fps: Some(30),
            num_parameters: 1,
            max_episode_length: None,
            env_state_dim: 0,
        }
    }

    fn run(mode: ArmedMode, b: &BenchFacts, s: Option<&PolicySpec>) -> Result<(), Vec<String>> {
        check(&PreflightInput {
            mode,
            bench: b,
            policy: s,
            calibration: &CalibrationStatus::NotNeeded,
            arm_distance: 8.0,
            replay_ready: true,
            sink_ready: true,
        })
    }

    #[test]
    fn matching_features_pass() {
        let s = spec();
        assert_eq!(run(ArmedMode::Policy, &bench(), Some(&s)), Ok(()));
        assert_eq!(run(ArmedMode::Teleop, &bench(), None), Ok(()));
    }

    #[test]
    fn feature_mismatch_gives_a_readable_diff() {
        let mut s = spec();
        s.cameras = vec![
            ("top".into(), [3, 480, 640]),
            ("wrist".into(), [3, 96, 128]),
        ];
        s.fps = Some(50);
        s.state_dim = 7;
        let lines = run(ArmedMode::Policy, &bench(), Some(&s)).unwrap_err();
        assert_eq!(
            lines,
            vec![
                "state dim: model 7 | bench 6",
                "fps: model 50 | session 30",
                "camera `top`: model 3x480x640 | bench 3x96x128",
                "camera `wrist`: model expects it | bench has no such camera (have: top, side)",
                "camera `side`: model does not use it | bench has it",
            ]
        );
    }

    #[test]
    fn environment_state_must_be_published_with_the_model_length() {
        let mut s = spec();
        s.env_state_dim = 4;
        let lines = run(ArmedMode::Policy, &bench(), Some(&s)).unwrap_err();
        assert_eq!(lines.len(), 1, "{lines:?}");
        assert!(
            lines[0].starts_with("environment state: model needs 4 values | bench publishes none")
                && lines[0].contains("`environment_state = true`")
                && lines[0].contains("[sim]"),
            "{}",
            lines[0]
        );
        let mut b = bench();
        b.env_state_dim = Some(5);
        let lines = run(ArmedMode::Policy, &b, Some(&s)).unwrap_err();
        assert_eq!(lines.len(), 1, "{lines:?}");
        assert!(
            lines[0].starts_with("environment state: model 4 values | bench 5"),
            "{}",
            lines[0]
        );
        b.env_state_dim = Some(4);
        assert_eq!(run(ArmedMode::Policy, &b, Some(&s)), Ok(()));
        // A model without the input runs on a bench that publishes one.
        assert_eq!(run(ArmedMode::Policy, &b, Some(&spec())), Ok(()));
    }

    #[test]
    fn leader_far_from_follower_names_the_joint_and_distance() {
        let mut b = bench();
        b.leader = Some([0.0, 0.0, 30.0, 0.0, 0.0, 0.0]);
        let lines = run(ArmedMode::Teleop, &b, None).unwrap_err();
        assert_eq!(lines.len(), 1);
        assert!(
            lines[0].starts_with("leader: elbow_flex is 30.0 away"),
            "{}",
            lines[0]
        );
    }

    #[test]
    fn calibration_file_checks_ids_and_ranges() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("arm.json");
        let mut obj = serde_json::Map::new();
        for (i, n) in JOINT_NAMES.iter().enumerate() {
            obj.insert(
                n.to_string(),
                serde_json::json!({"id": i + 1, "drive_mode": 0, "homing_offset": 0, "range_min": 100, "range_max": 4000}),
            );
        }
        std::fs::write(&path, serde_json::Value::Object(obj.clone()).to_string()).unwrap();
        assert_eq!(check_calibration_file(&path), Ok(()));
        obj.insert(
            "gripper".into(),
            serde_json::json!({"id": 9, "range_min": 5, "range_max": 5}),
        );
        obj.remove("wrist_roll");
        std::fs::write(&path, serde_json::Value::Object(obj).to_string()).unwrap();
        let lines = check_calibration_file(&path).unwrap_err();
        assert_eq!(lines.len(), 3, "{lines:?}");
        assert!(lines[0].contains("`wrist_roll` is missing"));
    }
}
