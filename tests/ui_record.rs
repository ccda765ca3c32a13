//! The Record screen and its stop key against the real control loop (mock bench, the real
//! dataset writer): keys go through the default keymap and reducer into the loop, and the
//! screen is drawn from the loop's snapshots. Checked: `x` saves the episode in progress (as
//! its help text says), the stop is logged once, and the recording banner and REC badge go
//! away once the recording has stopped.

mod common;

use common::*;
use pact::control::snapshot::{ArmedMode, Command, SafetyState};
use pact::control::wiring::open_sink;
use pact::control::{ControlLoop, ControlOptions};
use pact::dataset::DatasetReader;
use pact::ui::{Action, App, Key, Keymap, ScreenId, Theme};
use ratatui::backend::TestBackend;
use ratatui::Terminal;

/// Press `key`, send what it means to the loop, tick once, show the new snapshot.
fn press(app: &mut App, lp: &mut ControlLoop, key: char) -> Vec<Command> {
    let cmds = app.handle_key(Key::ch(key));
    lp.handle_all(cmds.clone());
    tick(app, lp);
    cmds
}

fn tick(app: &mut App, lp: &mut ControlLoop) {
    lp.tick();
    app.set_snapshot(lp.snapshot());
}

fn screen_text(app: &App) -> String {
    let mut t = Terminal::new(TestBackend::new(80, 24)).expect("test backend");
    t.draw(|f| pact::ui::draw(f, app, &Theme::default()))
        .expect("draw");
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

#[test]
fn stop_saves_the_episode_in_progress_logs_once_and_clears_the_banner() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path().join("ds");
    let st = shared();
    let mut b = bench(&st, true);
    b.cameras.clear();
    // 2 s episodes (60 frames): `x` comes well before the first one ends.
    let text = "[session]\nname = \"rec\"\nbackend = \"sim\"\nfps = 30\nepisode_time_s = 2\nreset_time_s = 0\nepisodes = 3\n[sim]\ntask = \"feeding\"\nrealtime = false\n";
    let s = pact::session::Session::parse(text, std::path::Path::new("rec.toml")).unwrap();
    let sink = open_sink(&s, Some(&root), false).unwrap();
    let opts = ControlOptions {
        sink: Some(Box::new(sink)),
        ..Default::default()
    };
    let mut lp = ControlLoop::with_options(b, s, opts).unwrap();
    let mut app = App::new(lp.snapshot(), Keymap::defaults());

    press(&mut app, &mut lp, '3');
    assert_eq!(app.screen, ScreenId::Record);
    assert!(press(&mut app, &mut lp, 'a').contains(&Command::Arm(ArmedMode::Record)));
    for _ in 0..20 {
        tick(&mut app, &mut lp);
    }
    assert_eq!(app.snapshot.safety, SafetyState::Armed(ArmedMode::Record));
    let shown = screen_text(&app);
    assert!(
        shown.contains("● RECORDING EPISODE") && shown.contains(" REC "),
        "{shown}"
    );

    assert_eq!(press(&mut app, &mut lp, 'x'), vec![Command::StopRecording]);
    for _ in 0..300 {
        if app.snapshot.safety == SafetyState::Disarmed {
            break;
        }
        tick(&mut app, &mut lp);
    }
    assert_eq!(app.snapshot.safety, SafetyState::Disarmed);
    // The loop keeps its last episode view; the screen must not show it as recording.
    let shown = screen_text(&app);
    for stale in ["RECORDING", " REC ", "s left"] {
        assert!(!shown.contains(stale), "`{stale}` after the stop:\n{shown}");
    }
    assert!(shown.contains("not recording"), "{shown}");

    let events: Vec<String> = app
        .snapshot
        .events
        .iter()
        .map(|e| e.message.clone())
        .collect();
    // Counted with the log's folded repeats: "… ×2" is logging it twice.
    let stops: u32 = app
        .snapshot
        .events
        .iter()
        .filter(|e| e.message.starts_with("recording stopped after"))
        .map(|e| e.count)
        .sum();
    assert_eq!(stops, 1, "{events:?}");
    // What the help promises: the unfinished episode is saved.
    assert!(Action::StopRecording
        .description()
        .contains("save the episode in progress"));
    assert!(
        events.iter().any(|m| m.starts_with("saved episode 0 (")),
        "{events:?}"
    );
    lp.close();
    drop(lp);
    let reader = DatasetReader::open(&root).unwrap();
    assert_eq!(reader.num_episodes(), 1);
    assert!(reader.num_frames() > 0 && reader.num_frames() < 60);
}
