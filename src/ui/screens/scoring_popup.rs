//! The trial-scoring popup, opened when a trial ends: the sim detector's verdict, the stages
//! reached, s / p / f to choose, n to type a note, Enter to submit, Esc to score later. A
//! trial stopped by an e-stop (intervention) or aborted (failure) shows why; its outcome is
//! fixed and only the note is added. The
//! note says whether it takes text: only with the arm parked (torque off), when Space types a
//! space; while anything can move it is read-only and Space is the e-stop.

use ratatui::layout::Rect;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Clear, Paragraph, Wrap};
use ratatui::Frame;

use crate::control::snapshot::{SafetyState, TrialOutcome};
use crate::ui::app::{App, ScoringPopup};
use crate::ui::theme::{Role, Theme};
use crate::ui::widgets::panel::panel;

fn outcome_text(o: TrialOutcome) -> (&'static str, Role) {
    match o {
        TrialOutcome::Success => ("SUCCESS", Role::Armed),
        TrialOutcome::Partial => ("PARTIAL", Role::Warn),
        TrialOutcome::Fail => ("FAIL", Role::EStop),
        TrialOutcome::Intervention => ("INTERVENTION", Role::EStop),
    }
}

pub fn draw(f: &mut Frame, area: Rect, p: &ScoringPopup, app: &App, theme: &Theme) {
    let r = super::centred(area, 66, if p.stopped.is_some() { 12 } else { 11 });
    f.render_widget(Clear, r);
    let m = theme.style(Role::Muted);
    let t = theme.style(Role::Text);
    let stages = app
        .snapshot
        .pending_trial
        .as_ref()
        .map(|pt| pt.stages_reached.join(" › "))
        .unwrap_or_default();
    let auto = match p.auto_outcome {
        Some(o) => {
            let (s, role) = outcome_text(o);
            Span::styled(format!(" {s} "), theme.style(role))
        }
        None => Span::styled("none (hardware)", m),
    };
    let chosen = match p.outcome {
        Some(o) => {
            let (s, role) = outcome_text(o);
            Span::styled(format!(" {s} "), theme.style(role))
        }
        None => Span::styled("choose s / p / f", theme.style(Role::Warn)),
    };
    let typeable = app.note_typeable();
    let note_style = match (p.editing_note, typeable) {
        (true, true) => theme.style(Role::Focus),
        _ => t,
    };
    let note = if p.editing_note && typeable {
        format!("{}▏", p.note)
    } else if p.editing_note && p.note.is_empty() {
        "(read-only)".to_string()
    } else if p.note.is_empty() {
        "(none, n to write one)".to_string()
    } else {
        p.note.clone()
    };
    let (hint, hint_role) = match (p.editing_note, typeable) {
        (true, true) => (
            "arm parked — type freely (space types a space) · enter ends the note".to_string(),
            Role::Muted,
        ),
        (true, false) => (read_only_reason(&app.snapshot.safety), Role::Warn),
        (false, _) if p.stopped.is_some() => (
            "outcome fixed · n note · enter ok · esc later".to_string(),
            Role::Muted,
        ),
        (false, _) => (
            "s success · p partial · f fail · n note · enter ok · esc later".to_string(),
            Role::Muted,
        ),
    };
    let mut lines = vec![
        Line::from(vec![Span::styled("sim detector: ", m), auto]),
        Line::from(vec![
            Span::styled("stages reached: ", m),
            Span::styled(
                if stages.is_empty() {
                    "—".into()
                } else {
                    stages
                },
                t,
            ),
        ]),
        Line::from(vec![Span::styled("score: ", m), chosen]),
        Line::from(vec![
            Span::styled("note: ", m),
            Span::styled(note, note_style),
        ]),
        Line::raw(""),
        Line::styled(hint, theme.style(hint_role)),
    ];
    if let Some(why) = &p.stopped {
        lines.insert(
            0,
            Line::from(vec![
                Span::styled("stopped: ", m),
                Span::styled(why.clone(), theme.style(Role::Warn)),
            ]),
        );
    }
    f.render_widget(
        Paragraph::new(lines)
            .wrap(Wrap { trim: true })
            .block(panel(&format!("Score trial {}", p.trial + 1), theme)),
        r,
    );
}

/// Why the note is read-only now (the arm can move) and what lets the operator type.
fn read_only_reason(state: &SafetyState) -> String {
    let why = match state {
        SafetyState::Parking => "read-only: the arm is parking; type once torque is off",
        _ => "read-only while the arm can move: park it (esc, p) to type",
    };
    format!("{why} · Space is E-STOP · enter leaves the note")
}
