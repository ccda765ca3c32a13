//! Checkpoints with an `observation.environment_state` input (LeRobot's env fixtures): the
//! runtime feeds the input's environment state and matches LeRobot, `pact policy latency` runs
//! them on an observation file's values or zeros, the sim publishes each task's documented
//! object positions with `[sim] environment_state = true`, such a checkpoint runs in the
//! control loop on it, and pre-flight refuses a session that gives none or another length.

mod common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use candle_core::{Device, Tensor};
use common::cli::pact;
use pact::control::bench::sim::build_sim_bench;
use pact::control::control_loop::{ControlLoop, ControlOptions};
use pact::control::snapshot::{ArmedMode, Command, SafetyState};
use pact::policy::{load_policy, Policy, PolicyError, PolicyInput, PolicySpec};
use pact::robot::sim::tasks::environment_state_names;
use pact::robot::sim::TaskKind;
use pact::session::Session;

/// State 6, environment state 4, action 6, no camera, temporal ensembling 0.01.
fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/act/env_post_te")
}

fn tensors(path: &Path) -> HashMap<String, Tensor> {
    candle_core::safetensors::load(path, &Device::Cpu).unwrap()
}

fn vec1(t: &HashMap<String, Tensor>, key: &str) -> Vec<f32> {
    t[key].flatten_all().unwrap().to_vec1().unwrap()
}

#[test]
fn predict_chunk_feeds_the_environment_state_and_matches_lerobot() {
    let mut policy = load_policy(&fixture()).unwrap();
    assert_eq!(policy.spec().env_state_dim, 4);
    for k in 0..2 {
        let inputs = tensors(&fixture().join(format!("inputs_{k}.safetensors")));
        let expected = tensors(&fixture().join(format!("expected_{k}.safetensors")));
        let want: Vec<Vec<f32>> = expected["action"].to_vec2().unwrap();
        let mut input = PolicyInput {
            state: vec1(&inputs, "observation.state"),
            images: Vec::new(),
            phase: 0.0,
            env_state: Some(vec1(&inputs, "observation.environment_state")),
        };
        let got = policy.predict_chunk(&input).unwrap();
        let d = got
            .iter()
            .flatten()
            .zip(want.iter().flatten())
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(d <= 1e-4, "case {k}: max |Δ| = {d}");
        // The values matter: zeros give another chunk.
        input.env_state = Some(vec![0.0; 4]);
        assert_ne!(policy.predict_chunk(&input).unwrap(), got);
    }
    let missing = PolicyInput {
        state: vec![0.0; 6],
        images: Vec::new(),
        phase: 0.0,
        env_state: None,
    };
    let e = policy.predict_chunk(&missing).unwrap_err().to_string();
    assert!(
        e.contains("observation.environment_state (4 values)")
            && e.contains("environment_state = true"),
        "{e}"
    );
    let short = PolicyInput {
        env_state: Some(vec![0.0; 5]),
        ..missing
    };
    let e = policy.predict_chunk(&short).unwrap_err().to_string();
    assert!(e.contains("has 5 values, the model expects 4"), "{e}");
}

#[test]
fn policy_bench_runs_an_env_state_checkpoint_on_zeros_or_the_observation_file() {
    let ck = fixture();
    let ck = ck.to_str().unwrap();
    let o = pact(&["policy", "latency", "--checkpoint", ck, "--steps", "3"]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(out.contains("environment state (4 values): zeros"), "{out}");
    assert!(
        out.contains("median") && out.contains("over 3 steps"),
        "{out}"
    );

    let obs = fixture().join("inputs_0.safetensors");
    let obs = obs.to_str().unwrap();
    let o = pact(&[
        "policy",
        "latency",
        "--checkpoint",
        ck,
        "--steps",
        "3",
        "--obs",
        obs,
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        out.contains(&format!(
            "environment state (4 values): observation.environment_state from {obs}"
        )),
        "{out}"
    );
    let o = pact(&[
        "policy",
        "latency",
        "--checkpoint",
        ck,
        "--steps",
        "3",
        "--obs",
        obs,
        "--json",
    ]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["steps"], 3);
    assert!(v["env_state"]
        .as_str()
        .unwrap()
        .ends_with("inputs_0.safetensors"));

    // A file without the tensor, and --obs for a model without the input, are refused.
    let no_env = fixture().join("expected_0.safetensors");
    let o = pact(&[
        "policy",
        "latency",
        "--checkpoint",
        ck,
        "--obs",
        no_env.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("expected_0.safetensors: has no observation.environment_state"),
        "{err}"
    );
    let camera_model =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/act/r18_post_1cam");
    let o = pact(&[
        "policy",
        "latency",
        "--checkpoint",
        camera_model.to_str().unwrap(),
        "--obs",
        obs,
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("has no observation.environment_state input"),
        "{err}"
    );
}

/// An unpaced sim session without cameras (the env fixtures have none).
fn session(task: &str, seed: u64, env_state: Option<bool>) -> Session {
    let key = env_state.map_or(String::new(), |on| format!("environment_state = {on}"));
    let text = format!(
        "[session]\nname = \"env\"\nbackend = \"sim\"\nfps = 30\nepisode_time_s = 1.0\n\
         reset_time_s = 0\n\n[sim]\ntask = \"{task}\"\nseed = {seed}\nrealtime = false\n{key}\n"
    );
    Session::parse(&text, Path::new("env.toml")).unwrap()
}

/// The follower's first reading on a fresh bench of `session`.
fn first_env_state(session: &Session) -> Option<Vec<f32>> {
    let mut bench = build_sim_bench(session).unwrap();
    bench.follower.connect().unwrap();
    bench.follower.read().unwrap().env_state
}

#[test]
fn the_sim_publishes_each_tasks_documented_object_positions() {
    let layouts = [
        ("feeding", TaskKind::Feeding, 5),
        ("wiping", TaskKind::Wiping, 4),
        ("fetching", TaskKind::Fetching, 5),
    ];
    for (name, kind, len) in layouts {
        assert_eq!(environment_state_names(kind).len(), len, "{name}");
        assert_eq!(
            first_env_state(&session(name, 3, None)),
            None,
            "{name}: off by default"
        );
        assert_eq!(first_env_state(&session(name, 3, Some(false))), None);
        let a = first_env_state(&session(name, 3, Some(true))).unwrap();
        let b = first_env_state(&session(name, 4, Some(true))).unwrap();
        assert_eq!(a.len(), len, "{name}: {a:?}");
        assert_eq!(
            first_env_state(&session(name, 3, Some(true))).unwrap(),
            a,
            "{name}: the same seed gives the same scene"
        );
        // Metres in base_link: the objects lie in front of the arm, within its reach.
        assert!(a.iter().all(|v| v.abs() < 0.4), "{name}: {a:?}");
        assert_ne!(a, b, "{name}: another seed places the objects elsewhere");
    }

    // The values follow the scene: the oracle's reset to another seed moves the objects.
    let s = session("fetching", 3, Some(true));
    let mut bench = build_sim_bench(&s).unwrap();
    bench.follower.connect().unwrap();
    let before = bench.follower.read().unwrap().env_state.unwrap();
    bench.oracle.as_mut().unwrap().reset_episode(4);
    let after = bench.follower.read().unwrap().env_state.unwrap();
    assert_eq!(
        after,
        first_env_state(&session("fetching", 4, Some(true))).unwrap()
    );
    assert_ne!(before, after);
    // The bottle stands on the table: its centre is half its height up.
    let half = (pact::robot::sim::tasks::fetching::BOTTLE_HEIGHT / 2.0) as f32;
    assert!((after[2] - half).abs() < 1e-6, "{after:?}");
}

/// Follow the scripted demonstrator (leader → follower at 30 Hz) until `done` holds for the
/// task status or `max_s` simulated seconds pass; returns the last reading's environment state.
fn follow_demonstrator(
    bench: &mut pact::robot::bench::Bench,
    done: impl Fn(&pact::robot::bench::TaskStatus) -> bool,
    max_s: f64,
) -> Vec<f32> {
    let leader = bench.leader.as_mut().unwrap();
    leader.connect().unwrap();
    let t0 = bench.clock.now();
    while bench.clock.now() - t0 < max_s {
        let goal = leader.read().unwrap();
        bench.follower.send_action(&goal).unwrap();
        bench.clock.advance_to(bench.clock.now() + 1.0 / 30.0);
        if done(&bench.oracle.as_ref().unwrap().status()) {
            break;
        }
    }
    bench.follower.read().unwrap().env_state.unwrap()
}

#[test]
fn the_environment_state_moves_with_the_objects() {
    // Fetching: the lifted bottle rises with the gripper.
    let mut bench = build_sim_bench(&session("fetching", 3, Some(true))).unwrap();
    bench.follower.connect().unwrap();
    let standing = bench.follower.read().unwrap().env_state.unwrap();
    let lifted = follow_demonstrator(&mut bench, |s| s.stage_index >= 3, 30.0);
    let st = bench.oracle.as_ref().unwrap().status();
    assert!(st.stages_reached.contains(&"lift".to_string()), "{st:?}");
    assert!(lifted[2] > standing[2] + 0.02, "{standing:?} → {lifted:?}");
    assert_eq!(lifted[3..], standing[3..], "the tray stays where it is");

    // Wiping: the box around the dirt still to clean shrinks as the sponge cleans.
    let mut bench = build_sim_bench(&session("wiping", 3, Some(true))).unwrap();
    bench.follower.connect().unwrap();
    let area = |b: &[f32]| (b[1] - b[0]) * (b[3] - b[2]);
    let dirty = bench.follower.read().unwrap().env_state.unwrap();
    let cleaner = follow_demonstrator(&mut bench, |s| s.stage_index >= 2, 60.0);
    let st = bench.oracle.as_ref().unwrap().status();
    assert!(
        st.stages_reached.contains(&"half_clean".to_string()),
        "{st:?}"
    );
    assert!(area(&cleaner) < area(&dirty), "{dirty:?} → {cleaner:?}");
}

/// The environment state of every input a [`Recording`] policy was given.
type Seen = Arc<Mutex<Vec<Option<Vec<f32>>>>>;

/// Delegates to the loaded checkpoint and keeps every input's environment state.
struct Recording {
    inner: Box<dyn Policy>,
    seen: Seen,
}

impl Policy for Recording {
    fn spec(&self) -> &PolicySpec {
        self.inner.spec()
    }
    fn predict_chunk(&mut self, input: &PolicyInput) -> Result<Vec<Vec<f32>>, PolicyError> {
        self.seen.lock().unwrap().push(input.env_state.clone());
        self.inner.predict_chunk(input)
    }
}

/// A control loop on `session` with the env fixture loaded (recording its inputs).
fn control_loop(session: &Session, dir: &Path) -> (ControlLoop, Seen) {
    let seen = Arc::new(Mutex::new(Vec::new()));
    let policy = Recording {
        inner: load_policy(&fixture()).unwrap(),
        seen: seen.clone(),
    };
    let opts = ControlOptions {
        policy: Some(Box::new(policy)),
        policy_name: Some("env_post_te".into()),
        trials_path: Some(dir.join("trials.jsonl")),
        ..Default::default()
    };
    let lp = ControlLoop::with_options(build_sim_bench(session).unwrap(), session.clone(), opts)
        .unwrap();
    (lp, seen)
}

#[test]
fn an_env_state_checkpoint_runs_in_the_control_loop_on_the_sim() {
    let dir = tempfile::tempdir().unwrap();
    let s = session("wiping", 2, Some(true));
    let (mut lp, seen) = control_loop(&s, dir.path());
    lp.handle(Command::Arm(ArmedMode::Policy));
    let snap = lp.snapshot();
    assert!(
        snap.safety.is_armed(),
        "refused: {:?}",
        snap.preflight_failures
    );
    let rest = snap.joints.follower;
    let mut moved = 0f32;
    for _ in 0..200 {
        lp.tick();
        let snap = lp.snapshot();
        if matches!(snap.safety, SafetyState::Armed(ArmedMode::Policy)) {
            for (a, b) in snap.joints.follower.iter().zip(rest.iter()) {
                moved = moved.max((a - b).abs());
            }
        }
        if matches!(snap.safety, SafetyState::Disarmed) {
            break;
        }
    }
    let snap = lp.snapshot();
    lp.close();
    let failures: Vec<&str> = snap
        .events
        .iter()
        .map(|e| e.message.as_str())
        .filter(|m| m.contains("inference failed"))
        .collect();
    assert!(failures.is_empty(), "{failures:?}");
    let seen = seen.lock().unwrap();
    // Temporal ensembling runs the model every tick of the one-second trial.
    assert!(seen.len() >= 25, "{} inferences", seen.len());
    assert!(seen
        .iter()
        .all(|e| e.as_ref().is_some_and(|v| v.len() == 4)));
    // The first tick's input is the scene's documented vector (the trial starts from the
    // session seed, the arm at rest, the spill untouched).
    assert_eq!(seen[0], first_env_state(&s));
    assert!(moved > 0.5, "the policy moved the arm ({moved:.2}°)");
}

#[test]
fn preflight_refuses_an_env_state_checkpoint_the_session_cannot_feed() {
    let dir = tempfile::tempdir().unwrap();
    for (s, want) in [
        (
            session("wiping", 2, None),
            "environment state: model needs 4 values | bench publishes none (set `environment_state = true` in the session's [sim] section",
        ),
        (
            session("feeding", 2, Some(true)),
            "environment state: model 4 values | bench 5",
        ),
    ] {
        let (mut lp, seen) = control_loop(&s, dir.path());
        lp.handle(Command::Arm(ArmedMode::Policy));
        let snap = lp.snapshot();
        lp.close();
        assert!(!snap.safety.is_armed());
        assert_eq!(snap.preflight_failures.len(), 1, "{:?}", snap.preflight_failures);
        assert!(
            snap.preflight_failures[0].starts_with(want),
            "{}",
            snap.preflight_failures[0]
        );
        assert!(seen.lock().unwrap().is_empty(), "nothing ran");
    }
}

#[test]
fn pact_eval_feeds_the_environment_state_of_the_task() {
    use pact::control::eval::{evaluate, EvalError, EvalOptions};
    let dir = tempfile::tempdir().unwrap();
    let opts = |out: &str| EvalOptions {
        trials: 1,
        out: Some(dir.path().join(out)),
        episode_time_s: 1.0,
        ..Default::default()
    };
    let s = evaluate(&fixture(), TaskKind::Wiping, &opts("wiping"), |_| {}).unwrap();
    assert_eq!((s.trials, s.outcomes.len()), (1, 1));
    // Feeding publishes five values; the model reads four.
    match evaluate(&fixture(), TaskKind::Feeding, &opts("feeding"), |_| {}) {
        Err(EvalError::Refused { reasons, .. }) => {
            assert!(
                reasons.contains("environment state: model 4 values | bench 5"),
                "{reasons}"
            )
        }
        other => panic!("expected a pre-flight refusal, got {other:?}"),
    }
}
