//! Key-sequence tests in helix style: (state, keys, expected state + commands), no rendering.
//! Cover mode changes, model selection, the TE toggle, trial scoring, the two-step e-stop
//! reset, Space → E-STOP from every screen and popup whenever anything can move, and the
//! trial note, which takes text (Space included) only while the arm is parked.

mod common;

use std::path::PathBuf;
use std::sync::Arc;

use common::ui_fixture::{demo_snapshot, estopped_snapshot};
use pact::control::snapshot::{ArmedMode, Command, PendingTrial, SafetyState, TrialOutcome};
use pact::control::Snapshot;
use pact::ui::app::Popup;
use pact::ui::app::ARM_ANSWER_SNAPSHOTS;
use pact::ui::{Action, App, Key, Keymap, ScreenId};

fn app(snapshot: Snapshot) -> App {
    App::new(Arc::new(snapshot), Keymap::defaults())
}

fn disarmed() -> Snapshot {
    let mut s = demo_snapshot(1);
    s.safety = SafetyState::Disarmed;
    s
}

/// Press space-separated key names (`space` is Space).
fn press(app: &mut App, keys: &str) -> Vec<Command> {
    let mut out = Vec::new();
    for name in keys.split_whitespace() {
        let key = Key::parse(name).unwrap_or_else(|| panic!("bad key name {name}"));
        out.extend(app.handle_key(key));
    }
    out
}

fn type_text(app: &mut App, text: &str) -> Vec<Command> {
    let mut out = Vec::new();
    for c in text.chars() {
        out.extend(app.handle_key(Key::ch(c)));
    }
    out
}

#[test]
fn mode_changes_by_number_tab_and_esc() {
    let mut a = app(disarmed());
    let cases: &[(&str, ScreenId)] = &[
        ("2", ScreenId::Teleop),
        ("tab", ScreenId::Record),
        ("tab tab tab", ScreenId::Run),
        ("backtab", ScreenId::Models),
        ("7", ScreenId::Results),
        ("?", ScreenId::Help),
        ("tab", ScreenId::Dashboard),
        ("backtab", ScreenId::Help),
        ("8", ScreenId::Calibrate),
        ("esc", ScreenId::Dashboard),
    ];
    for (keys, screen) in cases {
        assert!(press(&mut a, keys).is_empty(), "{keys}");
        assert_eq!(a.screen, *screen, "after {keys}");
    }
}

#[test]
fn arm_uses_the_screen_mode_and_never_from_estop() {
    for (keys, mode) in [
        ("2 a", ArmedMode::Teleop),
        ("3 a", ArmedMode::Record),
        ("4 a", ArmedMode::Replay),
        ("6 a", ArmedMode::Policy),
    ] {
        let mut a = app(disarmed());
        assert_eq!(press(&mut a, keys), vec![Command::Arm(mode)], "{keys}");
    }
    let mut a = app(disarmed());
    assert!(press(&mut a, "1 a").is_empty(), "dashboard has no arm key");
    let mut a = app(estopped_snapshot(1));
    assert!(
        press(&mut a, "2 a").is_empty(),
        "latched e-stop must not arm"
    );
}

#[test]
fn recording_keys_send_their_commands() {
    let mut a = app(demo_snapshot(1));
    assert_eq!(
        press(&mut a, "3 n r f x"),
        vec![
            Command::NextEpisode,
            Command::ReRecord,
            Command::MarkFailed,
            Command::StopRecording
        ]
    );
    assert_eq!(press(&mut a, "p"), vec![Command::Park]);
    let mut a = app(disarmed());
    assert!(
        press(&mut a, "p").is_empty(),
        "nothing to park when disarmed"
    );
}

#[test]
fn model_selection_loads_the_checkpoint_under_the_cursor() {
    let mut a = app(disarmed());
    // the cursor starts on the loaded model (index 1)
    assert_eq!(a.model_cursor, 1);
    let cmds = press(&mut a, "5 down enter");
    assert_eq!(
        cmds,
        vec![Command::LoadPolicy(PathBuf::from(
            "models/act-d128-feeding"
        ))]
    );
    let cmds = press(&mut a, "up up up enter");
    assert_eq!(
        cmds,
        vec![Command::LoadPolicy(PathBuf::from("models/act-d64-feeding"))]
    );
    assert_eq!(press(&mut a, "down down down down down"), vec![]);
    assert_eq!(a.model_cursor, 3, "cursor stops at the last model");
    assert_eq!(press(&mut a, "r"), vec![Command::RefreshModels]);
}

#[test]
fn replay_picker_selects_episodes() {
    let mut a = app(disarmed());
    assert_eq!(
        press(&mut a, "4 j j enter"),
        vec![Command::SelectReplayEpisode(2)]
    );
    assert_eq!(a.replay_cursor, 2);
}

#[test]
fn te_toggle_flips_the_loaded_policy_setting() {
    let mut a = app(disarmed());
    assert_eq!(
        press(&mut a, "5 t"),
        vec![Command::SetTemporalEnsemble(false)]
    );
    let mut s = disarmed();
    if let Some(p) = s.policy.as_mut() {
        p.temporal_ensemble = false;
    }
    a.set_snapshot(Arc::new(s));
    assert_eq!(
        press(&mut a, "6 t"),
        vec![Command::SetTemporalEnsemble(true)]
    );
    let mut s = disarmed();
    s.policy = None;
    a.set_snapshot(Arc::new(s));
    assert!(
        press(&mut a, "t").is_empty(),
        "no policy, nothing to toggle"
    );
}

fn with_pending(auto: Option<TrialOutcome>) -> Snapshot {
    let mut s = disarmed();
    s.pending_trial = Some(PendingTrial {
        trial: 4,
        auto_outcome: auto,
        stages_reached: vec!["reach bowl".into()],
        stopped: None,
    });
    s
}

/// A trial waiting for its score while the safety state is `state`.
fn armed_with_pending(state: SafetyState) -> Snapshot {
    let mut s = with_pending(Some(TrialOutcome::Success));
    s.safety = state;
    s
}

fn note(a: &App) -> String {
    match &a.popup {
        Some(Popup::Scoring(p)) => p.note.clone(),
        other => panic!("no scoring popup: {other:?}"),
    }
}

const ESTOP: Command = Command::EStop { at: None };

#[test]
fn a_parked_arm_lets_the_note_take_spaces() {
    // Disarmed (torque off) and e-stopped: nothing can move, so Space types.
    let estopped = {
        let mut s = estopped_snapshot(1);
        s.pending_trial = with_pending(None).pending_trial;
        s
    };
    for snap in [with_pending(Some(TrialOutcome::Fail)), estopped] {
        let mut a = app(snap);
        assert!(a.note_typeable());
        assert!(press(&mut a, "6 n").is_empty());
        assert!(
            type_text(&mut a, "spoon missed bowl").is_empty(),
            "no e-stops"
        );
        assert_eq!(note(&a), "spoon missed bowl");
        // Letters that score outside the note are text here.
        assert!(type_text(&mut a, " psf").is_empty());
        assert_eq!(note(&a), "spoon missed bowl psf");
        assert!(press(&mut a, "backspace backspace backspace backspace").is_empty());
        let cmds = press(&mut a, "enter s enter");
        assert_eq!(
            cmds,
            vec![Command::ScoreTrial {
                outcome: TrialOutcome::Success,
                note: "spoon missed bowl".into()
            }]
        );
    }
}

#[test]
fn while_the_arm_can_move_space_estops_and_the_note_is_read_only() {
    for state in [
        SafetyState::Armed(ArmedMode::Policy),
        SafetyState::Arming(ArmedMode::Policy),
        SafetyState::Parking,
    ] {
        let mut a = app(armed_with_pending(state.clone()));
        assert!(!a.note_typeable(), "{state:?}");
        press(&mut a, "6 n");
        let cmds = type_text(&mut a, "spoon missed bowl");
        assert_eq!(cmds, vec![ESTOP, ESTOP], "{state:?}");
        assert_eq!(note(&a), "", "{state:?}: read-only");
        // Nothing typed scored the trial either; enter leaves the note, then submits.
        assert_eq!(
            press(&mut a, "enter enter"),
            vec![Command::ScoreTrial {
                outcome: TrialOutcome::Success,
                note: String::new()
            }],
            "{state:?}"
        );
    }
    // Parked while the note is open: from then on it takes text.
    let mut a = app(armed_with_pending(SafetyState::Parking));
    press(&mut a, "n");
    assert_eq!(press(&mut a, "space"), vec![ESTOP]);
    let mut parked = with_pending(Some(TrialOutcome::Success));
    parked.seq += 1;
    a.set_snapshot(Arc::new(parked));
    assert!(type_text(&mut a, "ok then").is_empty());
    assert_eq!(note(&a), "ok then");
    // Typed text arriving as actions is refused while moving, however it is sent.
    a.set_snapshot(Arc::new(armed_with_pending(SafetyState::Armed(
        ArmedMode::Policy,
    ))));
    assert!(a.update(Action::NoteChar('x')).is_empty());
    assert!(a.update(Action::NoteBackspace).is_empty());
    assert_eq!(note(&a), "ok then");
}

#[test]
fn an_unanswered_arm_request_keeps_space_the_estop() {
    let mut a = app(disarmed());
    assert_eq!(press(&mut a, "6 a"), vec![Command::Arm(ArmedMode::Policy)]);
    // The popup opens from a snapshot published before the loop saw the request.
    a.set_snapshot(Arc::new(with_pending(Some(TrialOutcome::Success))));
    assert!(a.motion_possible(), "the arm may be starting to move");
    assert_eq!(press(&mut a, "n space"), vec![ESTOP]);
    assert_eq!(note(&a), "");
    // The loop's answer: still disarmed (pre-flight refused) a few snapshots later.
    let mut answered = with_pending(Some(TrialOutcome::Success));
    answered.seq += ARM_ANSWER_SNAPSHOTS;
    a.set_snapshot(Arc::new(answered));
    assert!(a.note_typeable());
    assert!(press(&mut a, "space").is_empty());
    assert_eq!(note(&a), " ");
}

#[test]
fn scoring_popup_opens_for_a_finished_trial_and_sends_the_score() {
    let mut a = app(disarmed());
    press(&mut a, "6");
    a.set_snapshot(Arc::new(with_pending(Some(TrialOutcome::Success))));
    assert!(a.scoring().is_some(), "popup opens when a trial ends");
    // override the detector, write a note with a backspace, submit
    let mut cmds = press(&mut a, "f n");
    cmds.extend(type_text(&mut a, "spilled a_bitx"));
    match &a.popup {
        Some(Popup::Scoring(p)) => assert_eq!(p.note, "spilled a_bitx", "disarmed: Space types"),
        other => panic!("{other:?}"),
    }
    cmds.extend(press(&mut a, "backspace enter enter"));
    assert_eq!(
        cmds,
        vec![Command::ScoreTrial {
            outcome: TrialOutcome::Fail,
            note: "spilled a_bit".into()
        }]
    );
    assert!(a.popup.is_none());
    // the same pending trial does not reopen the popup on the next snapshot
    a.set_snapshot(Arc::new(with_pending(Some(TrialOutcome::Success))));
    assert!(a.popup.is_none());
}

#[test]
fn scoring_defaults_to_the_detector_and_can_be_postponed() {
    let mut a = app(with_pending(Some(TrialOutcome::Partial)));
    assert!(press(&mut a, "esc").is_empty());
    assert!(a.popup.is_none(), "esc scores later");
    assert_eq!(
        a.screen,
        ScreenId::Dashboard,
        "esc closed the popup, not the screen"
    );
    press(&mut a, "6 o");
    assert!(a.scoring().is_some(), "o reopens it");
    assert_eq!(
        press(&mut a, "enter"),
        vec![Command::ScoreTrial {
            outcome: TrialOutcome::Partial,
            note: String::new()
        }]
    );
    // on hardware there is no detector: enter alone does nothing until s/p/f
    let mut a = app(with_pending(None));
    assert!(press(&mut a, "enter").is_empty());
    assert!(a.scoring().is_some());
    assert_eq!(
        press(&mut a, "s enter"),
        vec![Command::ScoreTrial {
            outcome: TrialOutcome::Success,
            note: String::new()
        }]
    );
    // the popup closes by itself once the loop reports the trial scored
    let mut a = app(with_pending(None));
    a.set_snapshot(Arc::new(disarmed()));
    assert!(a.popup.is_none());
}

#[test]
fn space_estops_from_every_screen_and_popup() {
    for screen in ScreenId::ALL {
        for snap in [demo_snapshot(1), disarmed(), estopped_snapshot(1)] {
            let mut a = app(snap);
            a.screen = screen;
            assert_eq!(
                press(&mut a, "space"),
                vec![Command::EStop { at: None }],
                "{screen:?}"
            );
            assert_eq!(a.screen, screen, "e-stop does not change the screen");
            assert!(!a.should_quit);
        }
        // with the scoring popup open
        let mut a = app(with_pending(Some(TrialOutcome::Success)));
        a.screen = screen;
        assert_eq!(
            press(&mut a, "space"),
            vec![Command::EStop { at: None }],
            "{screen:?} popup"
        );
        // and in the note editor while the arm can move: Space is never text
        let mut a = app(armed_with_pending(SafetyState::Armed(ArmedMode::Policy)));
        a.screen = screen;
        press(&mut a, "n");
        assert_eq!(press(&mut a, "space"), vec![ESTOP], "{screen:?} note");
        match &a.popup {
            Some(Popup::Scoring(p)) => assert_eq!(p.note, ""),
            None => panic!("popup closed by e-stop"),
        }
    }
}

#[test]
fn estop_reset_takes_two_deliberate_steps() {
    let mut a = app(estopped_snapshot(1));
    assert!(
        press(&mut a, "E").is_empty(),
        "reset before acknowledge is ignored"
    );
    assert_eq!(press(&mut a, "e"), vec![Command::AcknowledgeEStop]);
    let mut s = estopped_snapshot(1);
    s.safety = SafetyState::EStopped {
        reason: "operator".into(),
        acknowledged: true,
    };
    a.set_snapshot(Arc::new(s));
    assert!(press(&mut a, "e").is_empty(), "already acknowledged");
    assert_eq!(press(&mut a, "E"), vec![Command::ResetEStop]);
    let mut a = app(disarmed());
    assert!(press(&mut a, "e E").is_empty(), "nothing to reset");
}

#[test]
fn ctrl_c_estops_then_exits_and_q_parks_then_exits() {
    let mut a = app(demo_snapshot(1));
    assert_eq!(
        press(&mut a, "ctrl-c"),
        vec![Command::EStop { at: None }, Command::Shutdown]
    );
    assert!(a.should_quit);
    let mut a = app(demo_snapshot(1));
    assert_eq!(press(&mut a, "q"), vec![Command::Shutdown]);
    assert!(a.should_quit);
}

#[test]
fn joint_selection_cycles() {
    let mut a = app(disarmed());
    press(&mut a, "[");
    assert_eq!(a.selected_joint, 5);
    press(&mut a, "] ] ]");
    assert_eq!(a.selected_joint, 2);
}

#[test]
fn user_keymap_rebinding_is_used_by_the_reducer() {
    let mut km = Keymap::defaults();
    km.apply_overrides("[models]\nL = \"select\"\n", "keys.toml")
        .expect("valid override");
    let mut a = App::new(Arc::new(disarmed()), km);
    assert_eq!(
        press(&mut a, "5 L"),
        vec![Command::LoadPolicy(PathBuf::from(
            "models/pact-d64-feeding"
        ))]
    );
}
