//! The Run and Replay screens. Run shows the joints with their health beside the traces, the
//! joint's unit on the traces' y axis, the executed action on top of the measured position
//! (with TE on they coincide and the executed trace used to vanish under it), and all six
//! joints' traces on demand (`J`). Replay shows its progress through the episode, the phase
//! clock following it and the cameras; the loop publishes that progress without touching the
//! session's episode count (which used to show the frame count and stick into Run).
//! Pinned as insta text snapshots at 80×24, 100×40 and 160×48, and checked in every theme.
//! Accept changes with `INSTA_UPDATE=always cargo test --test ui_run_replay`, then review.

mod common;

use std::sync::Arc;

use common::ui_fixture::demo_snapshot;
use common::{bench, session, shared};
use pact::control::modes::replay::{MemoryEpisodes, ReplayEpisode};
use pact::control::snapshot::{ArmedMode, Command, ReplayProgress, SafetyState, Snapshot};
use pact::control::{ControlLoop, ControlOptions};
use pact::robot::JOINT_NAMES;
use pact::ui::{App, Key, Keymap, Role, ScreenId, Theme};
use ratatui::backend::TestBackend;
use ratatui::Terminal;

const SIZES: [(u16, u16); 3] = [(80, 24), (100, 40), (160, 48)];

fn app_on(snapshot: Snapshot, screen: ScreenId) -> App {
    let mut app = App::new(Arc::new(snapshot), Keymap::defaults());
    app.camera_names = vec!["top".into(), "side".into()];
    app.screen = screen;
    app
}

fn render(app: &App, theme: &Theme, w: u16, h: u16) -> Terminal<TestBackend> {
    let mut terminal = Terminal::new(TestBackend::new(w, h)).expect("test backend");
    terminal
        .draw(|f| pact::ui::draw(f, app, theme))
        .expect("draw");
    terminal
}

fn text_of(t: &Terminal<TestBackend>) -> String {
    let buf = t.backend().buffer();
    (0..buf.area.height)
        .map(|y| {
            (0..buf.area.width)
                .map(|x| buf[(x, y)].symbol().to_string())
                .collect::<String>()
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn themes() -> Vec<(&'static str, Theme)> {
    pact::ui::theme::BUILTIN_THEMES
        .iter()
        .map(|(n, _)| (*n, Theme::builtin(n).expect("builtin theme")))
        .collect()
}

/// A policy trial under way with TE on.
fn running() -> Snapshot {
    let mut s = demo_snapshot(7);
    s.safety = SafetyState::Armed(ArmedMode::Policy);
    s.episode.record_phase = None;
    s
}

/// Braille cells drawn in `role`'s colour.
fn braille_cells(t: &Terminal<TestBackend>, theme: &Theme, role: Role) -> usize {
    let fg = theme.style(role).fg;
    t.backend()
        .buffer()
        .content()
        .iter()
        .filter(|c| {
            let ch = c.symbol().chars().next().unwrap_or(' ');
            ('\u{2801}'..='\u{28ff}').contains(&ch) && Some(c.fg) == fg
        })
        .count()
}

#[test]
fn run_screen_shows_joints_health_and_traces_with_units() {
    for (w, h) in SIZES {
        let app = app_on(running(), ScreenId::Run);
        let t = render(&app, &Theme::default(), w, h);
        insta::assert_snapshot!(format!("run_{w}x{h}"), t.backend());
        for (name, theme) in themes() {
            let text = text_of(&render(&app, &theme, w, h));
            for needle in ["Joints", "°C", "load", "shoulder_pan", "gripper", "Policy"] {
                assert!(text.contains(needle), "{name} {w}x{h}: no {needle}\n{text}");
            }
            // The y axis of the selected joint (shoulder_pan) is in degrees.
            assert!(
                text.lines().any(|l| l.contains("°│") || l.contains("° │")),
                "{name} {w}x{h}: no unit on the y axis\n{text}"
            );
        }
    }
}

#[test]
fn executed_trace_stays_visible_when_it_tracks_the_measured_position() {
    // TE on, perfect tracking: executed == measured at every sample.
    let mut s = running();
    let mut traces = (*s.traces).clone();
    for smp in traces.iter_mut() {
        smp.smoothed = Some(smp.measured);
    }
    s.traces = Arc::new(traces);
    for (name, theme) in themes() {
        assert_ne!(
            theme.style(Role::TraceSmoothed).fg,
            theme.style(Role::TraceMeasured).fg,
            "{name}: the two traces need two colours"
        );
        for (w, h) in SIZES {
            for screen in [ScreenId::Run, ScreenId::Dashboard] {
                let app = app_on(s.clone(), screen);
                let t = render(&app, &theme, w, h);
                let exec = braille_cells(&t, &theme, Role::TraceSmoothed);
                assert!(
                    exec > 10,
                    "{name} {w}x{h} {screen:?}: executed trace in {exec} cells"
                );
            }
        }
    }
}

#[test]
fn all_six_joints_on_demand() {
    for (w, h) in SIZES {
        let mut app = app_on(running(), ScreenId::Run);
        app.handle_key(Key::parse("J").unwrap());
        assert!(app.all_joints);
        let t = render(&app, &Theme::default(), w, h);
        insta::assert_snapshot!(format!("run_all_joints_{w}x{h}"), t.backend());
        let text = text_of(&t);
        // Each joint's chart is titled with its name; the joint table names them too.
        for j in JOINT_NAMES {
            assert!(
                text.matches(j).count() >= 2,
                "{w}x{h}: {j} not charted\n{text}"
            );
        }
        if h >= 40 {
            // six charts under one colour key
            assert!(
                text.contains("executed (TE/chunk)"),
                "{w}x{h}: no legend\n{text}"
            );
        } else {
            // too short for six charts: a row of newest values per joint
            assert!(
                text.contains("Traces: all joints") && text.contains("exec    meas"),
                "{w}x{h}: no value table\n{text}"
            );
        }
        app.handle_key(Key::parse("J").unwrap());
        assert!(!app.all_joints);
        let text = text_of(&render(&app, &Theme::default(), w, h));
        assert!(
            !text.contains("wrist_roll") || text.matches("wrist_roll").count() == 1,
            "{w}x{h}: back to one joint\n{text}"
        );
    }
}

fn replaying(frame: usize) -> Snapshot {
    let mut s = demo_snapshot(7);
    s.safety = SafetyState::Armed(ArmedMode::Replay);
    s.episode.record_phase = None;
    s.replay = Some(ReplayProgress {
        episode: 1,
        frame,
        frames: 1187,
        fps: 30,
    });
    s.phase.frame = frame;
    s
}

#[test]
fn replay_screen_shows_progress_phase_and_cameras() {
    for (w, h) in SIZES {
        let app = app_on(replaying(299), ScreenId::Replay);
        let t = render(&app, &Theme::default(), w, h);
        insta::assert_snapshot!(format!("replay_playing_{w}x{h}"), t.backend());
        for (name, theme) in themes() {
            let text = text_of(&render(&app, &theme, w, h));
            assert!(
                text.contains("episode 1 playing: frame 300 / 1187"),
                "{name} {w}x{h}\n{text}"
            );
            assert!(
                text.contains("frame 299 / 1200"),
                "{name} {w}x{h}: phase clock\n{text}"
            );
            assert!(
                text.contains("top") && text.contains("side"),
                "{name} {w}x{h}: cameras\n{text}"
            );
        }
    }
    let mut done = replaying(1186);
    done.safety = SafetyState::Disarmed;
    let app = app_on(done, ScreenId::Replay);
    let text = text_of(&render(&app, &Theme::default(), 100, 40));
    assert!(
        text.contains("episode 1 played: frame 1187 / 1187"),
        "{text}"
    );
    let mut none = replaying(0);
    none.replay = None;
    none.safety = SafetyState::Disarmed;
    let text = text_of(&render(
        &app_on(none, ScreenId::Replay),
        &Theme::default(),
        100,
        40,
    ));
    assert!(text.contains("nothing replayed yet"), "{text}");
}

#[test]
fn the_loop_publishes_replay_progress_and_leaves_the_episode_count_alone() {
    let st = shared();
    let actions: Vec<[f32; 6]> = (0..60)
        .map(|i| [i as f32 * 0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
        .collect();
    let src = MemoryEpisodes(vec![ReplayEpisode {
        index: 3,
        fps: 30,
        actions,
    }]);
    let opts = ControlOptions {
        replay: Some(Box::new(src)),
        ..Default::default()
    };
    // The session plans 2 episodes.
    let mut lp = ControlLoop::with_options(bench(&st, true), session(""), opts).unwrap();
    lp.handle(Command::SelectReplayEpisode(3));
    lp.handle(Command::Arm(ArmedMode::Replay));
    assert_eq!(lp.snapshot().safety, SafetyState::Armed(ArmedMode::Replay));
    let mut frames = Vec::new();
    for _ in 0..30 {
        lp.tick();
        let s = lp.snapshot();
        let r = s.replay.expect("replay progress");
        assert_eq!((r.episode, r.frames, r.fps), (3, 60, 30));
        assert_eq!(s.phase.frame, r.frame, "the phase clock follows the replay");
        assert_eq!(s.episode.total, 2, "the session's episode count");
        frames.push(r.frame);
    }
    assert!(frames.windows(2).all(|w| w[1] >= w[0]), "{frames:?}");
    assert!(frames[29] >= 28, "{frames:?}");
    for _ in 0..400 {
        lp.tick();
        if lp.snapshot().safety == SafetyState::Disarmed {
            break;
        }
    }
    let s = lp.snapshot();
    assert_eq!(s.safety, SafetyState::Disarmed);
    assert_eq!(s.replay.map(|r| r.frame), Some(59));
    let app = app_on((*s).clone(), ScreenId::Replay);
    let text = text_of(&render(&app, &Theme::default(), 100, 40));
    assert!(text.contains("episode 3 played: frame 60 / 60"), "{text}");
    // Run's Session box still counts the session's episodes, not the replayed frames.
    let app = app_on((*s).clone(), ScreenId::Run);
    let text = text_of(&render(&app, &Theme::default(), 100, 40));
    assert!(text.contains("episode 1 / 2"), "{text}");
    assert!(!text.contains("/ 60"), "{text}");
}
