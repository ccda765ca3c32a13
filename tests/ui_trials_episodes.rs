//! The console's side of trials cut short and of the saved-episode list, over the TestBackend
//! and by key sequences: an e-stopped trial opens the scoring popup with its outcome fixed
//! (intervention, with the cause) and only takes a note; Results counts interventions apart;
//! `x` on the Run screen aborts a running trial and nothing else; the Record screen lists the
//! saved episodes with failed demonstrations tagged, and `D` / `R` delete or redo the one
//! under the cursor only while disarmed.
//! Accept snapshot changes with `INSTA_UPDATE=always cargo test --test ui_trials_episodes`.

mod common;

use std::sync::Arc;

use common::ui_fixture::{demo_snapshot, estopped_snapshot};
use pact::control::snapshot::{
    ArmedMode, Command, PendingTrial, ResultCell, SafetyState, TrialOutcome,
};
use pact::control::Snapshot;
use pact::dataset::EpisodeSummary;
use pact::ui::{App, Key, Keymap, ScreenId, Theme};
use ratatui::backend::TestBackend;
use ratatui::Terminal;

fn app_on(snapshot: Snapshot, screen: ScreenId) -> App {
    let mut app = App::new(Arc::new(snapshot), Keymap::defaults());
    app.camera_names = vec!["top".into(), "side".into()];
    app.screen = screen;
    app
}

fn press(app: &mut App, keys: &str) -> Vec<Command> {
    let mut out = Vec::new();
    for name in keys.split_whitespace() {
        out.extend(app.handle_key(Key::parse(name).expect("key name")));
    }
    out
}

fn render(app: &App, w: u16, h: u16) -> Terminal<TestBackend> {
    let mut t = Terminal::new(TestBackend::new(w, h)).expect("test backend");
    t.draw(|f| pact::ui::draw(f, app, &Theme::default()))
        .expect("draw");
    t
}

fn text(t: &Terminal<TestBackend>) -> String {
    let b = t.backend().buffer();
    let w = b.area.width as usize;
    b.content
        .chunks(w)
        .map(|row| row.iter().map(|c| c.symbol()).collect::<String>())
        .collect::<Vec<_>>()
        .join("\n")
}

fn intervened() -> Snapshot {
    let mut s = estopped_snapshot(7);
    s.pending_trial = Some(PendingTrial {
        trial: 2,
        auto_outcome: Some(TrialOutcome::Partial),
        stages_reached: vec!["reach bowl".into()],
        stopped: Some((TrialOutcome::Intervention, "operator e-stop".into())),
    });
    s
}

#[test]
fn an_estopped_trial_is_scored_as_an_intervention_with_a_note() {
    let mut a = app_on(intervened(), ScreenId::Run);
    let t = render(&a, 80, 24);
    insta::assert_snapshot!("intervention_popup_80x24", t.backend());
    let screen = text(&t);
    assert!(
        screen.contains("INTERVENTION") && screen.contains("operator e-stop"),
        "{screen}"
    );
    // the outcome is fixed: s / p / f change nothing
    assert!(press(&mut a, "s p f").is_empty());
    assert_eq!(
        a.scoring().unwrap().outcome,
        Some(TrialOutcome::Intervention)
    );
    // e-stopped: torque is off, so the note takes text
    let mut cmds = press(&mut a, "n");
    for c in "hand in the way".chars() {
        cmds.extend(a.handle_key(Key::ch(c)));
    }
    cmds.extend(press(&mut a, "enter enter"));
    assert_eq!(
        cmds,
        vec![Command::ScoreTrial {
            outcome: TrialOutcome::Intervention,
            note: "hand in the way".into()
        }]
    );
    // dismissed with Esc, `o` brings it back
    let mut a = app_on(intervened(), ScreenId::Run);
    press(&mut a, "esc");
    assert!(a.scoring().is_none());
    press(&mut a, "o");
    assert_eq!(
        a.scoring().unwrap().stopped.as_deref(),
        Some("operator e-stop")
    );
}

#[test]
fn results_count_interventions_and_aborts_apart() {
    let mut s = demo_snapshot(7);
    s.results = Arc::new(vec![ResultCell {
        task: "feeding".into(),
        arch: "pact".into(),
        dim: 64,
        te: true,
        trials: 10,
        successes: 6,
        partials: 1,
        interventions: 2,
        aborted: 1,
    }]);
    let a = app_on(s, ScreenId::Results);
    let t = render(&a, 160, 48);
    insta::assert_snapshot!("results_interventions_160x48", t.backend());
    let screen = text(&t);
    assert!(
        screen.contains("6/10 success, 1 partial, 2 intervention, 1 aborted"),
        "{screen}"
    );
    assert!(
        screen.contains("60.0"),
        "interventions are trials that did not succeed: {screen}"
    );
}

#[test]
fn x_aborts_only_a_running_trial() {
    let mut s = demo_snapshot(7);
    s.safety = SafetyState::Armed(ArmedMode::Policy);
    s.pending_trial = None;
    let mut a = app_on(s, ScreenId::Run);
    assert_eq!(press(&mut a, "x"), vec![Command::AbortTrial]);
    let mut s = demo_snapshot(7);
    s.pending_trial = None;
    for safety in [
        SafetyState::Disarmed,
        SafetyState::Parking,
        SafetyState::Armed(ArmedMode::Teleop),
    ] {
        s.safety = safety.clone();
        let mut a = app_on(s.clone(), ScreenId::Run);
        assert!(press(&mut a, "x").is_empty(), "{safety:?}");
    }
}

fn with_episodes(safety: SafetyState) -> Snapshot {
    let mut s = demo_snapshot(7);
    s.safety = safety;
    s.episode.record_phase = None;
    s.recorded_episodes = vec![
        EpisodeSummary {
            index: 0,
            frames: 1200,
            failed: false,
        },
        EpisodeSummary {
            index: 1,
            frames: 840,
            failed: true,
        },
        EpisodeSummary {
            index: 2,
            frames: 1187,
            failed: false,
        },
    ];
    s
}

#[test]
fn record_screen_lists_saved_episodes_and_deletes_or_redoes_the_selected_one() {
    let mut a = app_on(with_episodes(SafetyState::Disarmed), ScreenId::Record);
    assert!(press(&mut a, "j").is_empty());
    let t = render(&a, 80, 24);
    insta::assert_snapshot!("record_episode_list_80x24", t.backend());
    let screen = text(&t);
    assert!(
        screen.contains("1 failed") && screen.contains("FAILED"),
        "{screen}"
    );
    assert!(
        screen.contains("delete episode"),
        "the footer names the key: {screen}"
    );
    assert_eq!(press(&mut a, "D"), vec![Command::DeleteEpisode(1)]);
    assert_eq!(press(&mut a, "j j k"), vec![]);
    assert_eq!(press(&mut a, "R"), vec![Command::RedoEpisode(1)]);
    // lower-case d and r are not deletions (r re-records the episode in progress)
    let mut a = app_on(with_episodes(SafetyState::Disarmed), ScreenId::Record);
    assert!(!press(&mut a, "d r")
        .iter()
        .any(|c| matches!(c, Command::DeleteEpisode(_) | Command::RedoEpisode(_))));
    // never while anything can move
    for safety in [
        SafetyState::Armed(ArmedMode::Record),
        SafetyState::Parking,
        SafetyState::EStopped {
            reason: "operator e-stop".into(),
            acknowledged: false,
        },
    ] {
        let mut a = app_on(with_episodes(safety.clone()), ScreenId::Record);
        assert!(press(&mut a, "D R").is_empty(), "{safety:?}");
    }
}
