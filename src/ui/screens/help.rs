//! Help: every binding of every layer, generated from the keymap (so it is always right),
//! with the action's stable name for keymap files and a description. Columns are sized to
//! their content and descriptions wrap to the width. Up/down scroll by entry.

use ratatui::layout::Rect;
use ratatui::text::{Line, Span};
use ratatui::widgets::Paragraph;
use ratatui::Frame;

use crate::ui::action::Action;
use crate::ui::app::App;
use crate::ui::keymap::{Key, Keymap, Layer};
use crate::ui::theme::{Role, Theme};
use crate::ui::widgets::panel::panel;
use crate::ui::widgets::text::wrap;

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

/// Number of entries (section titles, bindings, the closing note) the help has: the scroll
/// position counts entries, so the last one can always be reached however they wrap.
pub fn line_count(km: &Keymap) -> usize {
    help_entries(km, &Theme::default(), 80).len()
}

/// Columns of the key and action-name columns: as wide as their longest content.
fn column_widths(rows: &[(Option<Layer>, Key, Action)]) -> (usize, usize) {
    let key_w = rows
        .iter()
        .map(|(_, k, _)| k.to_string().chars().count())
        .max()
        .unwrap_or(0);
    let name_w = rows
        .iter()
        .map(|(_, _, a)| a.name().chars().count())
        .max()
        .unwrap_or(0);
    (key_w, name_w)
}

/// The help as entries of one or more rows each, wrapped to `width` columns: key and name
/// columns sized to content, the description wrapped under itself (or under the name when
/// the row is too narrow for a description column).
fn help_entries<'a>(km: &Keymap, theme: &Theme, width: usize) -> Vec<Vec<Line<'a>>> {
    let rows = rows(km);
    let (key_w, name_w) = column_widths(&rows);
    let lead = 2 + key_w + 1 + name_w + 1;
    let (desc_col, desc_w) = if width >= lead + 24 {
        (lead, width - lead)
    } else {
        (4, width.saturating_sub(4))
    };
    let muted = theme.style(Role::Muted);
    let mut entries = Vec::new();
    let mut current: Option<Option<Layer>> = None;
    for (layer, key, action) in rows {
        if current != Some(layer) {
            current = Some(layer);
            let title = match layer {
                None => "reserved (every screen and popup, cannot be rebound)".to_string(),
                Some(Layer::Global) => "[global]".to_string(),
                Some(l) => format!("[{}]", l.name()),
            };
            entries.push(vec![Line::styled(title, theme.style(Role::Title))]);
        }
        let key_role = if action == Action::EStop {
            Role::EStop
        } else {
            Role::Focus
        };
        let mut head = vec![
            Span::raw("  "),
            Span::styled(
                format!("{:^key_w$}", key.to_string()),
                theme.style(key_role),
            ),
            Span::styled(
                format!(" {:<name_w$} ", action.name()),
                theme.style(Role::Text),
            ),
        ];
        let desc = wrap(action.description(), desc_w);
        let mut lines = Vec::new();
        let mut rest = desc.into_iter();
        if desc_col == lead {
            head.push(Span::styled(rest.next().unwrap_or_default(), muted));
        }
        lines.push(Line::from(head));
        for piece in rest {
            lines.push(Line::from(vec![
                Span::raw(" ".repeat(desc_col)),
                Span::styled(piece, muted),
            ]));
        }
        entries.push(lines);
    }
    let note = "Override keys in a TOML file named by [ui] keymap in the session: `[record]` `N = \"next-episode\"`, \"none\" unbinds.";
    entries.push(
        wrap(note, width)
            .into_iter()
            .map(|l| Line::styled(l, muted))
            .collect(),
    );
    entries
}

pub fn draw(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let width = area.width.saturating_sub(2) as usize;
    let entries = help_entries(&app.keymap, theme, width);
    let scroll = app.help_scroll.min(entries.len().saturating_sub(1));
    let lines: Vec<Line> = entries.into_iter().skip(scroll).flatten().collect();
    f.render_widget(
        Paragraph::new(lines).block(panel("Keys (up/down scroll)", theme)),
        area,
    );
}
