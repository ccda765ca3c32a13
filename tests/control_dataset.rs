//! Recording through the loop into the real LeRobot v3.0 writer, then replaying the saved
//! episode from the dataset reader: the follower gets the recorded (clamped) actions back.

mod common;

use common::*;
use pact::control::snapshot::{ArmedMode, Command, SafetyState};
use pact::control::wiring::{open_sink, DatasetEpisodes};
use pact::control::{ControlLoop, ControlOptions};
use pact::dataset::DatasetReader;

#[test]
fn record_into_a_dataset_and_replay_it() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let st = shared();
    let mut b = bench(&st, true);
    b.cameras.clear();
    let s = {
        // 0.5 s episodes, one episode.
        let text = "[session]\nname = \"rec\"\nbackend = \"sim\"\nfps = 30\nepisode_time_s = 0.5\nreset_time_s = 0\nepisodes = 1\n[sim]\ntask = \"feeding\"\nrealtime = false\n";
        pact::session::Session::parse(text, std::path::Path::new("rec.toml")).unwrap()
    };
    let sink = open_sink(&s, Some(&root), false).unwrap();
    let opts = ControlOptions {
        sink: Some(Box::new(sink)),
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(b, s.clone(), opts).unwrap();
    lp.handle(Command::Arm(ArmedMode::Record));
    assert!(
        lp.snapshot().safety.is_armed(),
        "{:?}",
        lp.snapshot().preflight_failures
    );
    for i in 0..100 {
        let i = (i as f32).min(40.0);
        st.lock().unwrap().leader = [i * 0.5, 0.0, 0.0, 0.0, 0.0, 50.0 - i];
        lp.tick();
    }
    assert_eq!(lp.snapshot().safety, SafetyState::Disarmed);
    lp.close();
    let events: Vec<String> = lp
        .snapshot()
        .events
        .iter()
        .map(|e| e.message.clone())
        .collect();
    assert!(
        events
            .iter()
            .any(|m| m.starts_with("saved episode 0 (15 frames)")),
        "{events:?}"
    );
    drop(lp);

    let reader = DatasetReader::open(&root).unwrap();
    assert_eq!(reader.num_episodes(), 1);
    assert_eq!(reader.num_frames(), 15);
    let ep = reader.load_episode_numeric(0).unwrap();
    // The gripper starts at 0 and the leader at 50: the first action is clamped to +10.
    assert_eq!(ep.actions[0][5], 10.0);

    // Replay it on a fresh bench.
    let st2 = shared();
    let mut b2 = bench(&st2, true);
    b2.cameras.clear();
    let src = DatasetEpisodes::open(&root).unwrap();
    let opts = ControlOptions {
        replay: Some(Box::new(src)),
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(b2, s, opts).unwrap();
    assert_eq!(lp.snapshot().replay_episodes, vec![(0, 15)]);
    lp.handle(Command::SelectReplayEpisode(0));
    lp.handle(Command::Arm(ArmedMode::Replay));
    let n = calls(&st2).len();
    for _ in 0..15 {
        lp.tick();
    }
    let sent: Vec<[f32; 6]> = calls(&st2)[n..]
        .iter()
        .filter_map(|(_, c)| match c {
            Call::Send(g) => Some(*g),
            _ => None,
        })
        .collect();
    let expected: Vec<[f32; 6]> = ep
        .actions
        .iter()
        .map(|a| a.as_slice().try_into().unwrap())
        .collect();
    assert_eq!(sent, expected);
    lp.handle(Command::SelectReplayEpisode(5));
    assert!(lp.snapshot().events.iter().any(|e| e
        .message
        .contains("cannot change the episode while replaying")));
}
