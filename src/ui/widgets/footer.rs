//! The footer: key hints generated from the keymap for the current screen or popup, so they
//! are always accurate; E-STOP first.

use ratatui::layout::Rect;
use ratatui::text::{Line, Span};
use ratatui::widgets::Paragraph;
use ratatui::Frame;

use crate::ui::action::Action;
use crate::ui::app::App;
use crate::ui::keymap::{Key, Layer};
use crate::ui::theme::{Role, Theme};

/// (key, label) hints in display order.
pub fn hints(app: &App) -> Vec<(String, &'static str)> {
    let mut out = vec![(Key::SPACE.to_string(), Action::EStop.label())];
    let layer = if app.scoring().is_some() {
        Layer::Scoring
    } else {
        Layer::Screen(app.screen)
    };
    if let Some(p) = app.scoring() {
        if p.editing_note {
            out.push(("enter".into(), "end note"));
            out.push(("backspace".into(), "delete"));
            return out;
        }
    }
    let mut seen = Vec::new();
    for (k, a) in app.keymap.bindings(layer) {
        if matches!(a, Action::CursorUp | Action::CursorDown) && seen.contains(&a) {
            continue;
        }
        if seen.contains(&a) {
            continue;
        }
        seen.push(a);
        out.push((k.to_string(), a.label()));
    }
    let global = [
        Action::AcknowledgeEStop,
        Action::ResetEStop,
        Action::Park,
        Action::NextScreen,
        Action::NextJoint,
        Action::ShowHelp,
        Action::Quit,
    ];
    let estopped = app.snapshot.safety.is_estopped();
    for a in global {
        if matches!(a, Action::AcknowledgeEStop | Action::ResetEStop) && !estopped {
            continue;
        }
        if a == Action::Park && !(app.snapshot.safety.is_armed()) {
            continue;
        }
        if seen.contains(&a) {
            continue;
        }
        if let Some(k) = app.keymap.key_for(Layer::Global, a) {
            out.push((k.to_string(), a.label()));
        }
    }
    out
}

/// Draw the hints into a one-row area, dropping those that do not fit.
pub fn draw(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let mut spans = Vec::new();
    let mut used = 0usize;
    for (i, (k, label)) in hints(app).into_iter().enumerate() {
        let w = k.chars().count() + label.chars().count() + 3;
        if used + w > area.width as usize {
            break;
        }
        used += w;
        let key_role = if i == 0 { Role::EStop } else { Role::Focus };
        spans.push(Span::styled(format!(" {k} "), theme.style(key_role)));
        spans.push(Span::styled(format!("{label} "), theme.style(Role::Muted)));
    }
    f.render_widget(Paragraph::new(Line::from(spans)), area);
}
