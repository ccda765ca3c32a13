//! Replay: pick a recorded episode (cursor + Enter), then arm replay; joints alongside.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::widgets::{Row, Table};
use ratatui::Frame;

use crate::ui::app::App;
use crate::ui::theme::{Role, Theme};
use crate::ui::widgets::{joint_table, panel::panel, phase_clock};

pub fn draw(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let snap = &app.snapshot;
    let fps = snap.stats.nominal_hz.max(1.0);
    let [list, right] =
        Layout::horizontal([Constraint::Length(34), Constraint::Min(0)]).areas(area);
    let rows: Vec<Row> = snap
        .replay_episodes
        .iter()
        .enumerate()
        .map(|(i, (ep, frames))| {
            let style = if i == app.replay_cursor {
                theme.style(Role::Focus)
            } else {
                theme.style(Role::Text)
            };
            Row::new(vec![
                format!("{}{ep:>4}", if i == app.replay_cursor { "›" } else { " " }),
                format!("{frames:>7}"),
                format!("{:>7.1}", *frames as f64 / fps),
            ])
            .style(style)
        })
        .collect();
    let empty = rows.is_empty();
    let table = Table::new(
        rows,
        [
            Constraint::Length(6),
            Constraint::Length(8),
            Constraint::Length(8),
        ],
    )
    .header(Row::new(vec!["  ep", " frames", "  secs"]).style(theme.style(Role::Muted)))
    .block(panel(
        if empty {
            "Episodes (none recorded)"
        } else {
            "Episodes (enter: select)"
        },
        theme,
    ));
    f.render_widget(table, list);
    let [joints, phase] =
        Layout::vertical([Constraint::Length(9), Constraint::Length(5)]).areas(right);
    joint_table::draw(
        f,
        joints,
        &snap.joints,
        app.selected_joint,
        right.width < 90,
        theme,
    );
    phase_clock::draw(f, phase, &snap.phase, snap.stats.nominal_hz, theme);
}
