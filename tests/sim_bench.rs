//! The simulated bench through the public traits: session errors name the key, the follower
//! clamps and tracks, the leader is the demonstrator, cameras render the scene, faults inject
//! timeouts / error bits / temperature / stalls, the oracle resets and reports masks.

use std::path::Path;

use pact::control::bench::sim::build_sim_bench;
use pact::robot::sim::rest_pose;
use pact::robot::sim::TaskKind;
use pact::robot::{RobotError, ServoErrorBits};
use pact::session::Session;

fn session(extra: &str) -> Session {
    let text = format!(
        r#"
[session]
name = "t"
backend = "sim"
episode_time_s = 30.0
[sim]
task = "fetching"
seed = 5
realtime = false
[[cameras]]
name = "top"
width = 128
height = 96
[[cameras]]
name = "side"
width = 64
height = 48
{extra}
"#
    );
    Session::parse(&text, Path::new("test.toml")).expect("valid session")
}

#[test]
fn unknown_camera_name_says_which_names_exist() {
    let mut s = session("");
    s.cameras[1].name = "wrist".into();
    let e = build_sim_bench(&s).err().expect("must fail").to_string();
    assert!(
        e.contains("test.toml") && e.contains("cameras[1].name"),
        "{e}"
    );
    assert!(
        e.contains("wrist") && e.contains("top") && e.contains("side"),
        "{e}"
    );
}

#[test]
fn hardware_backend_is_refused_with_the_key() {
    let mut s = session("");
    s.session.backend = pact::robot::config::BackendKind::So101;
    let e = build_sim_bench(&s).err().expect("must fail").to_string();
    assert!(e.contains("session.backend"), "{e}");
}

#[test]
fn follower_clamps_to_limits_and_tracks_goals() {
    let mut b = build_sim_bench(&session("")).unwrap();
    assert_eq!(b.backend, "sim");
    b.follower.connect().unwrap();
    let sent = b
        .follower
        .send_action(&[500.0, -500.0, 10.0, 0.0, 0.0, 150.0])
        .unwrap();
    let lim = b.follower.limits();
    assert_eq!(sent[0], lim[0].max);
    assert_eq!(sent[1], lim[1].min);
    assert_eq!(sent[5], 100.0);
    let goal = [10.0, -40.0, 60.0, 30.0, 5.0, 50.0];
    b.follower.send_action(&goal).unwrap();
    b.clock.advance_to(b.clock.now() + 2.0);
    let obs = b.follower.read().unwrap();
    for (p, g) in obs.position.iter().zip(goal.iter()) {
        assert!((p - g).abs() < 0.5, "{:?} vs {goal:?}", obs.position);
    }
    assert!((obs.timestamp - b.clock.now()).abs() < 1e-9);
    assert!(b.clock.is_simulated());
}

#[test]
fn leader_starts_at_rest_and_then_moves() {
    let mut b = build_sim_bench(&session("")).unwrap();
    let leader = b.leader.as_mut().unwrap();
    let rest = rest_pose(TaskKind::Fetching);
    let start = leader.read().unwrap();
    for (a, r) in start.iter().zip(rest.iter()) {
        assert!((a - r).abs() < 0.5);
    }
    b.clock.advance_to(1.0);
    let later = b.leader.as_mut().unwrap().read().unwrap();
    assert!(
        later
            .iter()
            .zip(rest.iter())
            .any(|(a, r)| (a - r).abs() > 3.0),
        "{later:?}"
    );
}

#[test]
fn cameras_render_at_their_sizes_and_frames_advance_with_time() {
    let mut b = build_sim_bench(&session("")).unwrap();
    assert_eq!(b.cameras[0].name(), "top");
    assert_eq!(b.cameras[1].shape(), (48, 64));
    let f0 = b.cameras[1].latest().unwrap();
    assert_eq!((f0.width, f0.height, f0.rgb.len()), (64, 48, 64 * 48 * 3));
    let again = b.cameras[1].latest().unwrap();
    assert_eq!(again.seq, f0.seq, "same time → same frame");
    let leader = b.leader.as_mut().unwrap().read().unwrap();
    b.follower.connect().unwrap();
    b.follower.send_action(&leader).unwrap();
    b.clock.advance_to(1.5);
    let f1 = b.cameras[1].latest().unwrap();
    assert!(f1.seq > f0.seq && f1.captured_at > f0.captured_at);
    // Not a flat image: the scene has many colours.
    let mut colours = std::collections::HashSet::new();
    for px in f1.rgb.chunks(3) {
        colours.insert([px[0], px[1], px[2]]);
    }
    assert!(colours.len() > 30, "{}", colours.len());
}

#[test]
fn dropped_reads_time_out() {
    let mut b = build_sim_bench(&session("[faults]\ndrop_read_rate = 1.0\n")).unwrap();
    b.follower.connect().unwrap();
    match b.follower.read() {
        Err(RobotError::Timeout { .. }) => {}
        other => panic!("expected a timeout, got {other:?}"),
    }
}

#[test]
fn error_bits_and_temperature_appear_after_the_configured_time() {
    let faults =
        "[faults]\nerror_bits = 0x20\nerror_joint = 3\nerror_after_s = 1.0\ntemperature_c = 58.0\n";
    let mut b = build_sim_bench(&session(faults)).unwrap();
    b.follower.connect().unwrap();
    let before = b.follower.read().unwrap();
    assert_eq!(before.health[3].error_bits, 0);
    assert_eq!(before.health[0].temperature_c, 58.0);
    b.clock.advance_to(1.2);
    let after = b.follower.read().unwrap();
    assert_eq!(after.health[3].error_bits, ServoErrorBits::OVERLOAD);
    assert_eq!(after.health[3].load_pct, 100.0);
    assert_eq!(after.health[2].error_bits, 0);
}

#[test]
fn read_latency_is_added() {
    let mut b = build_sim_bench(&session("[faults]\nread_latency_ms = 20.0\n")).unwrap();
    b.follower.connect().unwrap();
    let t = std::time::Instant::now();
    b.follower.read().unwrap();
    assert!(t.elapsed().as_secs_f64() >= 0.019);
}

#[test]
fn stalled_camera_repeats_its_last_frame() {
    let mut b = build_sim_bench(&session(
        "[faults]\ncamera_stall_after_s = 0.5\ncamera_stall_name = \"top\"\n",
    ))
    .unwrap();
    b.clock.advance_to(0.4);
    let top0 = b.cameras[0].latest().unwrap();
    let side0 = b.cameras[1].latest().unwrap();
    b.clock.advance_to(1.0);
    let top1 = b.cameras[0].latest().unwrap();
    let side1 = b.cameras[1].latest().unwrap();
    assert_eq!(top1.seq, top0.seq);
    assert_eq!(top1.captured_at, top0.captured_at);
    assert!(side1.seq > side0.seq);
}

#[test]
fn oracle_resets_the_scene_and_reports_object_masks() {
    let mut b = build_sim_bench(&session("")).unwrap();
    let oracle = b.oracle.as_mut().unwrap();
    let st = oracle.status();
    assert_eq!(st.task, "fetching");
    assert_eq!(st.stages, vec!["reach", "grasp", "lift", "place", "rest"]);
    assert!(!st.success && st.stage_index == 0);
    assert_eq!(st.time_limit_s, 30.0);
    let masks = oracle.object_masks();
    assert_eq!(masks.len(), 2);
    assert_eq!(masks[0].0, "top");
    assert_eq!(masks[0].1.len(), 128 * 96);
    let on = masks[0].1.iter().filter(|m| **m).count();
    assert!(on > 50 && on < 128 * 96 / 2, "{on}");
    let before = b.cameras[0].latest().unwrap();
    b.oracle.as_mut().unwrap().reset_episode(77);
    b.clock.advance_to(b.clock.now() + 0.1);
    let after = b.cameras[0].latest().unwrap();
    assert_ne!(before.rgb, after.rgb, "a new seed must give a new scene");
    assert!(b.oracle.as_ref().unwrap().status().elapsed_s < 0.2);
}

#[test]
fn torque_off_ignores_goals() {
    let mut b = build_sim_bench(&session("")).unwrap();
    b.follower.connect().unwrap();
    b.follower.set_torque(false).unwrap();
    assert!(!b.follower.torque_enabled());
    let start = b.follower.read().unwrap().position;
    b.follower
        .send_action(&[40.0, 0.0, 0.0, 0.0, 0.0, 80.0])
        .unwrap();
    b.clock.advance_to(1.0);
    let end = b.follower.read().unwrap().position;
    assert!((end[0] - start[0]).abs() < 1.0, "{start:?} → {end:?}");
}
