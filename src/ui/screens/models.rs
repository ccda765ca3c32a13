//! Models: the checkpoints found in the search directories (the session's `[policy] search`
//! and `--models`, named under the list) with arch, dim, parameter count, dataset, val loss and
//! trial score; Enter loads the one under the cursor, t toggles TE.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::widgets::{Paragraph, Row, Table};
use ratatui::Frame;

use crate::ui::app::App;
use crate::ui::theme::{Role, Theme};
use crate::ui::widgets::{panel::panel, paths};

/// 1 234 567 → "1.23M".
pub fn human_count(n: usize) -> String {
    match n {
        n if n >= 1_000_000 => format!("{:.2}M", n as f64 / 1e6),
        n if n >= 1_000 => format!("{:.1}k", n as f64 / 1e3),
        n => n.to_string(),
    }
}

pub fn draw(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let snap = &app.snapshot;
    let wide = area.width >= 110;
    let [list, policy] = Layout::vertical([Constraint::Min(5), Constraint::Length(6)]).areas(area);
    let rows: Vec<Row> = snap
        .models
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let loaded = snap.selected_model == Some(i);
            let style = if i == app.model_cursor {
                theme.style(Role::Focus)
            } else if loaded {
                theme.style(Role::JointOk)
            } else {
                theme.style(Role::Text)
            };
            let score = m
                .trial_score
                .map(|(s, n)| format!("{s}/{n}"))
                .unwrap_or_else(|| "—".into());
            let loss = m
                .val_loss
                .map(|l| format!("{l:.4}"))
                .unwrap_or_else(|| "—".into());
            let mut cells = vec![
                if loaded {
                    "●".to_string()
                } else {
                    " ".to_string()
                },
                m.name.clone(),
                m.arch.to_uppercase(),
                m.dim.to_string(),
                human_count(m.num_parameters),
            ];
            if wide {
                cells.push(m.dataset.clone());
                cells.push(m.task.clone());
            }
            cells.push(loss);
            cells.push(score);
            Row::new(cells).style(style)
        })
        .collect();
    let mut header = vec!["", "checkpoint", "arch", "dim", "params"];
    let mut widths = vec![
        Constraint::Length(1),
        Constraint::Min(18),
        Constraint::Length(5),
        Constraint::Length(4),
        Constraint::Length(7),
    ];
    if wide {
        header.extend(["dataset", "task"]);
        widths.extend([Constraint::Length(22), Constraint::Length(9)]);
    }
    header.extend(["val loss", "trials"]);
    widths.extend([Constraint::Length(8), Constraint::Length(7)]);
    let title = format!(
        "Checkpoints ({} found · enter: load · t: TE · r: rescan)",
        snap.models.len()
    );
    let block = panel(&title, theme).title_bottom(paths::search_line(app, theme));
    if snap.models.is_empty() {
        f.render_widget(
            Paragraph::new(format!(
                "No checkpoints found in {} (the session's [policy] search and --models DIR). Train one with `pact train --out DIR`, then press r to rescan.",
                paths::search_text(app)
            ))
                .style(theme.style(Role::Muted))
                .wrap(ratatui::widgets::Wrap { trim: true })
                .block(block),
            list,
        );
    } else {
        f.render_widget(
            Table::new(rows, widths)
                .header(ratatui::widgets::Row::new(header).style(theme.style(Role::Muted)))
                .block(block),
            list,
        );
    }
    f.render_widget(
        Paragraph::new(super::run::policy_lines(snap, theme)).block(panel("Loaded", theme)),
        policy,
    );
}
