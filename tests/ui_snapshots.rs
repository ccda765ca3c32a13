//! Snapshot tests of every console screen at 80×24 and 160×48, drawn from the deterministic
//! fixture snapshot through ratatui's TestBackend. The ARMED and E-STOP dashboards and the
//! light theme are also pinned as buffer debug dumps so their colours cannot regress silently.
//! Also checked by content: the newest events at every size, the Record screen after a stop,
//! the footer's essential keys at 80 columns, and every help description in full.
//! Accept changes with `INSTA_UPDATE=always cargo test --test ui_snapshots`, then review.

mod common;

use std::sync::Arc;

use common::ui_fixture::{
    busy_day_snapshot, calibrating_snapshot, demo_snapshot, estopped_snapshot,
};
use pact::control::snapshot::{PendingTrial, RecordPhase, SafetyState, TrialOutcome};
use pact::ui::{App, Keymap, ScreenId, Theme};
use ratatui::backend::TestBackend;
use ratatui::Terminal;

const SIZES: [(u16, u16); 2] = [(80, 24), (160, 48)];

fn app_on(snapshot: pact::control::Snapshot, screen: ScreenId) -> App {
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

#[test]
fn every_screen_at_both_sizes() {
    let theme = Theme::default();
    for screen in ScreenId::ALL {
        for (w, h) in SIZES {
            let app = app_on(demo_snapshot(7), screen);
            let t = render(&app, &theme, w, h);
            insta::assert_snapshot!(format!("{}_{w}x{h}", screen.name()), t.backend());
        }
    }
}

#[test]
fn calibrate_screen_on_a_real_bench_idle_and_mid_procedure() {
    let theme = Theme::default();
    for (w, h) in SIZES {
        let app = app_on(calibrating_snapshot(7, false), ScreenId::Calibrate);
        let t = render(&app, &theme, w, h);
        insta::assert_snapshot!(format!("calibrate_real_idle_{w}x{h}"), t.backend());
        let app = app_on(calibrating_snapshot(7, true), ScreenId::Calibrate);
        let t = render(&app, &theme, w, h);
        insta::assert_snapshot!(format!("calibrate_procedure_{w}x{h}"), t.backend());
    }
}

#[test]
fn estop_dashboard_at_both_sizes() {
    let theme = Theme::default();
    for (w, h) in SIZES {
        let app = app_on(estopped_snapshot(7), ScreenId::Dashboard);
        let t = render(&app, &theme, w, h);
        insta::assert_snapshot!(format!("estop_dashboard_{w}x{h}"), t.backend());
    }
}

#[test]
fn scoring_popup_on_run_screen() {
    let theme = Theme::default();
    let mut snap = demo_snapshot(7);
    snap.safety = SafetyState::Disarmed;
    snap.pending_trial = Some(PendingTrial {
        trial: 3,
        auto_outcome: Some(TrialOutcome::Success),
        stages_reached: vec!["reach bowl".into(), "scoop".into(), "to mouth".into()],
        stopped: None,
    });
    for (w, h) in SIZES {
        let app = app_on(snap.clone(), ScreenId::Run);
        let t = render(&app, &theme, w, h);
        insta::assert_snapshot!(format!("run_scoring_popup_{w}x{h}"), t.backend());
    }
}

#[test]
fn preflight_refusal_and_disarmed_teleop() {
    let theme = Theme::default();
    let mut snap = demo_snapshot(7);
    snap.safety = SafetyState::Disarmed;
    snap.preflight_failures = vec![
        "camera `wrist`: the model expects it, the bench has top, side".into(),
        "fps: model 50, session 30".into(),
    ];
    let app = app_on(snap, ScreenId::Teleop);
    let t = render(&app, &theme, 80, 24);
    insta::assert_snapshot!("teleop_preflight_refused_80x24", t.backend());
}

#[test]
fn armed_dashboard_colours_are_pinned() {
    let app = app_on(demo_snapshot(7), ScreenId::Dashboard);
    let t = render(&app, &Theme::default(), 80, 24);
    insta::assert_debug_snapshot!("armed_dashboard_buffer_80x24", t.backend().buffer());
}

#[test]
fn estop_dashboard_colours_are_pinned() {
    let app = app_on(estopped_snapshot(7), ScreenId::Dashboard);
    let t = render(&app, &Theme::default(), 80, 24);
    insta::assert_debug_snapshot!("estop_dashboard_buffer_80x24", t.backend().buffer());
}

#[test]
fn estop_badge_is_red_in_every_builtin_theme() {
    // Not a snapshot: the badge cell must carry the theme's estop background in every theme.
    for (name, _) in pact::ui::theme::BUILTIN_THEMES {
        let theme = Theme::builtin(name).expect("builtin theme");
        let app = app_on(estopped_snapshot(7), ScreenId::Record);
        let t = render(&app, &theme, 80, 24);
        let cell = &t.backend().buffer()[(1, 0)];
        assert_eq!(
            cell.bg,
            theme.style(pact::ui::Role::EStop).bg.unwrap(),
            "{name}"
        );
        let row: String = (0..12)
            .map(|x| t.backend().buffer()[(x, 0)].symbol().to_string())
            .collect();
        assert!(row.contains("E-STOP"), "{name}: {row}");
    }
}

/// The rendered rows as plain text.
fn rows_of(t: &Terminal<TestBackend>) -> Vec<String> {
    let buf = t.backend().buffer();
    (0..buf.area.height)
        .map(|y| {
            (0..buf.area.width)
                .map(|x| buf[(x, y)].symbol().to_string())
                .collect()
        })
        .collect()
}

#[test]
fn newest_events_stay_visible_at_every_size() {
    let theme = Theme::default();
    for (w, h) in [(80, 24), (100, 40), (120, 34), (160, 48)] {
        let app = app_on(busy_day_snapshot(7), ScreenId::Dashboard);
        let t = render(&app, &theme, w, h);
        let text = rows_of(&t).join("\n");
        assert!(
            text.contains("124.0s") && text.contains("E-STOP (operator pressed Space)"),
            "{w}x{h}: the newest event is not shown:\n{text}"
        );
        if h >= 34 {
            // A panel: the events before it, the folded overrun flood among them.
            assert!(text.contains("trial 4 ended"), "{w}x{h}:\n{text}");
            assert!(text.contains("×12"), "{w}x{h}:\n{text}");
        }
        insta::assert_snapshot!(format!("busy_day_dashboard_{w}x{h}"), t.backend());
    }
}

#[test]
fn record_screen_shows_recording_only_while_it_runs() {
    let theme = Theme::default();
    // After `x` the loop parks and disarms but keeps the last episode view (phase and all).
    for (state, name) in [
        (SafetyState::Parking, "parking"),
        (SafetyState::Disarmed, "disarmed"),
    ] {
        let mut snap = demo_snapshot(7);
        snap.safety = state;
        assert_eq!(snap.episode.record_phase, Some(RecordPhase::Episode));
        let app = app_on(snap, ScreenId::Record);
        let t = render(&app, &theme, 80, 24);
        let text = rows_of(&t).join("\n");
        for stale in ["RECORDING", " REC ", "s left"] {
            assert!(!text.contains(stale), "{name}: `{stale}` shown:\n{text}");
        }
        assert!(text.contains("not recording"), "{name}:\n{text}");
        insta::assert_snapshot!(format!("record_stopped_{name}_80x24"), t.backend());
    }
    // While it runs: the banner, the badge and how to stop.
    let app = app_on(demo_snapshot(7), ScreenId::Record);
    let text = rows_of(&render(&app, &theme, 80, 24)).join("\n");
    assert!(
        text.contains("● RECORDING EPISODE") && text.contains(" REC "),
        "{text}"
    );
    assert!(text.contains("x stop recording"), "{text}");
}

#[test]
fn footer_keeps_estop_quit_and_the_primary_action_at_80_columns() {
    let theme = Theme::default();
    let disarmed = {
        let mut s = demo_snapshot(7);
        s.safety = SafetyState::Disarmed;
        s
    };
    let cases: Vec<(pact::control::Snapshot, ScreenId, &[&str])> = vec![
        (
            demo_snapshot(7),
            ScreenId::Record,
            &["x stop recording", "n next episode"],
        ),
        (disarmed.clone(), ScreenId::Record, &["a arm"]),
        (disarmed.clone(), ScreenId::Teleop, &["a arm"]),
        (
            disarmed.clone(),
            ScreenId::Replay,
            &["a arm", "enter select"],
        ),
        (disarmed.clone(), ScreenId::Models, &["enter select"]),
        (disarmed.clone(), ScreenId::Run, &["a arm", "o score trial"]),
        (disarmed.clone(), ScreenId::Help, &[]),
        (demo_snapshot(7), ScreenId::Dashboard, &["p park"]),
        (estopped_snapshot(7), ScreenId::Record, &["e ack e-stop"]),
    ];
    for (snap, screen, primary) in cases {
        let app = app_on(snap, screen);
        let rows = rows_of(&render(&app, &theme, 80, 24));
        let footer = rows.last().unwrap();
        for want in ["space E-STOP", "q quit"].iter().chain(primary) {
            assert!(
                footer.contains(want),
                "{screen:?}: `{want}` missing in {footer:?}"
            );
        }
    }
}

#[test]
fn light_theme_at_80x24_is_pinned() {
    let theme = Theme::builtin("light").expect("light theme");
    let app = app_on(demo_snapshot(7), ScreenId::Record);
    let t = render(&app, &theme, 80, 24);
    insta::assert_debug_snapshot!("light_record_buffer_80x24", t.backend().buffer());
    let app = app_on(busy_day_snapshot(7), ScreenId::Dashboard);
    let t = render(&app, &theme, 80, 24);
    insta::assert_debug_snapshot!("light_busy_dashboard_buffer_80x24", t.backend().buffer());
}

#[test]
fn help_shows_every_description_whole_at_80_columns() {
    let theme = Theme::default();
    let squash = |s: &str| s.split_whitespace().collect::<Vec<_>>().join(" ");
    let mut app = app_on(demo_snapshot(7), ScreenId::Help);
    let entries = pact::ui::screens::help::line_count(&app.keymap);
    // Every entry is at the top of some page; its rows are read without the borders.
    let pages: Vec<String> = (0..entries)
        .map(|k| {
            app.help_scroll = k;
            let rows = rows_of(&render(&app, &theme, 80, 24));
            squash(
                &rows[2..rows.len() - 2]
                    .iter()
                    .map(|r| r.trim_matches(|c| c == '│' || c == ' '))
                    .collect::<Vec<_>>()
                    .join(" "),
            )
        })
        .collect();
    for (_, key, action) in pact::ui::screens::help::rows(&app.keymap) {
        let want = squash(&format!("{} {}", action.name(), action.description()));
        assert!(
            pages.iter().any(|p| p.contains(&want)),
            "{key} {}: `{want}` is not shown whole",
            action.name()
        );
    }
    // The last entry can be scrolled to.
    assert!(pages.last().unwrap().contains("unbinds."));
}

#[test]
fn scoring_note_says_whether_it_takes_text() {
    let theme = Theme::default();
    let pending = |safety: SafetyState| {
        let mut snap = demo_snapshot(7);
        snap.safety = safety;
        snap.pending_trial = Some(PendingTrial {
            trial: 3,
            auto_outcome: Some(TrialOutcome::Fail),
            stages_reached: vec!["reach bowl".into(), "scoop".into()],
            stopped: None,
        });
        snap
    };
    for (safety, name, says) in [
        (SafetyState::Disarmed, "parked", "arm parked — type freely"),
        (SafetyState::Parking, "parking", "read-only"),
        (
            SafetyState::Armed(pact::control::snapshot::ArmedMode::Policy),
            "armed",
            "read-only while the arm can move",
        ),
    ] {
        let mut app = app_on(pending(safety), ScreenId::Run);
        for c in "nspoon missed".chars() {
            app.handle_key(pact::ui::Key::ch(c));
        }
        let t = render(&app, &theme, 80, 24);
        let text = rows_of(&t).join("\n");
        assert!(text.contains(says), "{name}:\n{text}");
        insta::assert_snapshot!(format!("scoring_note_{name}_80x24"), t.backend());
    }
}
