//! The trial-scoring popup, opened when a trial ends: the sim detector's verdict, the stages
//! reached, s / p / f to choose, n to type a note (`_` types a space: Space is always the
//! e-stop), Enter to submit, Esc to score later.

use ratatui::layout::Rect;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Clear, Paragraph, Wrap};
use ratatui::Frame;

use crate::control::snapshot::TrialOutcome;
use crate::ui::app::{App, ScoringPopup};
use crate::ui::theme::{Role, Theme};
use crate::ui::widgets::panel::panel;

fn outcome_text(o: TrialOutcome) -> (&'static str, Role) {
    match o {
        TrialOutcome::Success => ("SUCCESS", Role::Armed),
        TrialOutcome::Partial => ("PARTIAL", Role::Warn),
        TrialOutcome::Fail => ("FAIL", Role::EStop),
    }
}

pub fn draw(f: &mut Frame, area: Rect, p: &ScoringPopup, app: &App, theme: &Theme) {
    let r = super::centred(area, 66, 11);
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
    let note_style = if p.editing_note {
        theme.style(Role::Focus)
    } else {
        t
    };
    let note = if p.note.is_empty() && !p.editing_note {
        "(none, n to write one)".to_string()
    } else if p.editing_note {
        format!("{}▏", p.note)
    } else {
        p.note.clone()
    };
    let lines = vec![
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
        Line::styled(
            if p.editing_note {
                "typing a note · _ types a space · enter ends it · Space is E-STOP"
            } else {
                "s success · p partial · f fail · n note · enter ok · esc later"
            },
            m,
        ),
    ];
    f.render_widget(
        Paragraph::new(lines)
            .wrap(Wrap { trim: true })
            .block(panel(&format!("Score trial {}", p.trial + 1), theme)),
        r,
    );
}
