//! Snapshot tests of every console screen at 80×24 and 160×48, drawn from the deterministic
//! fixture snapshot through ratatui's TestBackend. The ARMED and E-STOP dashboards are also
//! pinned as buffer debug dumps so their colours cannot regress silently.
//! Accept changes with `INSTA_UPDATE=always cargo test --test ui_snapshots`, then review.

use std::sync::Arc;

use pact::control::snapshot::{PendingTrial, SafetyState, TrialOutcome};
use pact::ui::fixture::{calibrating_snapshot, demo_snapshot, estopped_snapshot};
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
