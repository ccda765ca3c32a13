//! Recording on the real simulated bench (`control::bench::sim::build_sim_bench`, built-in sim-feeding
//! session, realtime off). After idle time the scripted demonstrator (the leader) has wandered
//! 20-40° from the resting follower — the console's old refusal — yet Record arms: arming
//! resets the scene before pre-flight and the leader-distance check is waived for the
//! demonstrator, while every goal stays within `max_relative_target` of the follower. Two
//! episodes are recorded and the episode frame counter advances.

use pact::control::bench::expert::builtin_session;
use pact::control::snapshot::{ArmedMode, Command, RecordPhase, SafetyState};
use pact::control::wiring::open_sink;
use pact::control::{ControlLoop, ControlOptions};
use pact::dataset::DatasetReader;
use pact::robot::sim::TaskKind;

#[test]
fn the_sim_demonstrator_arms_record_and_records_an_episode() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let mut s = builtin_session(TaskKind::Feeding);
    s.sim.as_mut().unwrap().realtime = false;
    s.session.episodes = 2;
    s.session.episode_time_s = 1.0;
    s.session.reset_time_s = 0.0;
    let max_step = s.safety.max_relative_target;
    let bench = pact::control::bench::sim::build_sim_bench(&s).unwrap();
    let opts = ControlOptions {
        sink: Some(Box::new(open_sink(&s, Some(&root), true).unwrap())),
        trials_path: Some(dir.path().join("t.jsonl")),
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(bench, s.clone(), opts).unwrap();
    // Idle (disarmed) time, as in the console before the operator presses Record: the
    // demonstrator runs on and ends up far from the resting follower.
    for _ in 0..90 {
        lp.tick();
    }
    let gap = |snap: &pact::control::Snapshot| {
        let leader = snap.joints.leader.unwrap();
        leader
            .iter()
            .zip(snap.joints.follower.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max)
    };
    let before = gap(&lp.snapshot());
    assert!(
        before > s.safety.arm_distance,
        "the demonstrator should have wandered off (gap {before:.1})"
    );
    lp.handle(Command::Arm(ArmedMode::Record));
    let snap = lp.snapshot();
    assert!(snap.safety.is_armed(), "{:?}", snap.preflight_failures);

    let mut frames = Vec::new();
    let mut max_phase = 0f32;
    for i in 0..800 {
        lp.tick();
        let snap = lp.snapshot();
        // Each goal is within max_relative_target of the position it was clamped against.
        if let (Some(goal), true) = (snap.joints.goal, snap.safety.is_armed()) {
            let step = goal
                .iter()
                .zip(snap.joints.follower.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(step <= max_step + 1e-3, "tick {i}: goal jumped {step:.2}°");
        }
        frames.push(snap.episode.frame);
        if snap.episode.record_phase == Some(RecordPhase::Episode) {
            // The phase clock follows the recorded frame: frame / max episode frames.
            assert_eq!(snap.phase.frame, snap.episode.frame);
            let expected = snap.episode.frame as f32 / snap.phase.max_frames.max(1) as f32;
            assert!((snap.phase.phase - expected).abs() < 1e-6);
            max_phase = max_phase.max(snap.phase.phase);
        }
        if snap.safety == SafetyState::Disarmed {
            break;
        }
    }
    assert_eq!(lp.snapshot().safety, SafetyState::Disarmed);
    assert!(
        frames.windows(2).any(|w| w[1] > w[0]) && frames.iter().max() >= Some(&20),
        "frame counter must advance: {frames:?}"
    );
    assert!(
        max_phase > 0.0,
        "the phase clock must advance during a recording"
    );
    lp.close();
    drop(lp);
    let r = DatasetReader::open(&root).unwrap();
    assert_eq!(r.num_episodes(), 2);
    assert_eq!(r.num_frames(), 60);
}
