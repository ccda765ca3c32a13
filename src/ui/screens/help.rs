//! Help: every binding of every layer, generated from the keymap (so it is always right),
//! with the action's stable name for keymap files and a description. Up/down scroll.

use ratatui::layout::Rect;
use ratatui::text::{Line, Span};
use ratatui::widgets::Paragraph;
use ratatui::Frame;

use crate::ui::action::Action;
use crate::ui::app::App;
use crate::ui::keymap::{Key, Keymap, Layer};
use crate::ui::theme::{Role, Theme};
use crate::ui::widgets::panel::panel;

/// (layer, key, action) rows in display order; reserved keys first.
pub fn rows(km: &Keymap) -> Vec<(Option<Layer>, Key, Action)> {
    let mut out = vec![
        (None, Key::SPACE, Action::EStop),
        (None, Key::CTRL_C, Action::Interrupt),
    ];
    for layer in Layer::all() {
        for (k, a) in km.bindings(layer) {
            out.push((Some(layer), k, a));
        }
    }
    out
}

/// Number of lines the help text has (for scrolling).
pub fn line_count(km: &Keymap) -> usize {
    help_lines(km, &Theme::default()).len()
}

fn help_lines<'a>(km: &Keymap, theme: &Theme) -> Vec<Line<'a>> {
    let mut lines = Vec::new();
    let mut current: Option<Option<Layer>> = None;
    for (layer, key, action) in rows(km) {
        if current != Some(layer) {
            current = Some(layer);
            let title = match layer {
                None => "reserved (every screen and popup, cannot be rebound)".to_string(),
                Some(Layer::Global) => "[global]".to_string(),
                Some(l) => format!("[{}]", l.name()),
            };
            lines.push(Line::styled(title, theme.style(Role::Title)));
        }
        let key_role = if action == Action::EStop {
            Role::EStop
        } else {
            Role::Focus
        };
        lines.push(Line::from(vec![
            Span::raw("  "),
            Span::styled(format!("{:^11}", key.to_string()), theme.style(key_role)),
            Span::styled(format!(" {:<14} ", action.name()), theme.style(Role::Text)),
            Span::styled(action.description(), theme.style(Role::Muted)),
        ]));
    }
    lines.push(Line::styled(
        "Override keys in a TOML file named by [ui] keymap in the session: `[record]` `N = \"next-episode\"`, \"none\" unbinds.",
        theme.style(Role::Muted),
    ));
    lines
}

pub fn draw(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let lines = help_lines(&app.keymap, theme);
    let scroll = app.help_scroll.min(lines.len().saturating_sub(1)) as u16;
    f.render_widget(
        Paragraph::new(lines)
            .scroll((scroll, 0))
            .block(panel("Keys (up/down scroll)", theme)),
        area,
    );
}
