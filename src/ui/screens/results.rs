//! Results: the trials log's scored trials as the paper's accuracy table (dims × {ACT, ACT+TE,
//! PACT, PACT+TE} per task, success rate in %), with Wilson 95 % intervals when there is room.
//! Interventions (e-stopped trials) and aborted trials count as trials that did not succeed
//! and are tallied apart.

use std::collections::BTreeSet;

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Paragraph, Row, Table};
use ratatui::Frame;

use crate::control::snapshot::ResultCell;
use crate::stats::wilson_95;
use crate::ui::app::App;
use crate::ui::theme::{Role, Theme};
use crate::ui::widgets::panel::panel;

/// The column variants of the paper's table.
pub const VARIANTS: [(&str, bool, &str); 4] = [
    ("act", false, "ACT"),
    ("act", true, "ACT+TE"),
    ("pact", false, "PACT"),
    ("pact", true, "PACT+TE"),
];

/// Tasks in the paper's order, then any others found.
pub fn tasks(cells: &[ResultCell]) -> Vec<String> {
    let mut out: Vec<String> = ["feeding", "wiping", "fetching"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    for c in cells {
        if !out.contains(&c.task) {
            out.push(c.task.clone());
        }
    }
    out
}

fn find<'a>(
    cells: &'a [ResultCell],
    task: &str,
    arch: &str,
    te: bool,
    dim: usize,
) -> Option<&'a ResultCell> {
    cells
        .iter()
        .find(|c| c.task == task && c.arch.eq_ignore_ascii_case(arch) && c.te == te && c.dim == dim)
}

pub fn draw(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let cells = app.snapshot.results.as_slice();
    let tasks = tasks(cells);
    let dims: BTreeSet<usize> = cells.iter().map(|c| c.dim).collect();
    let rich = area.width >= 140;
    let cell_w: u16 = if rich { 10 } else { 5 };
    let [table_area, detail] = Layout::vertical([
        Constraint::Length(dims.len() as u16 + 5),
        Constraint::Min(0),
    ])
    .areas(area);
    // the task names centred over their four columns (dim column 4 + spacing 1)
    let mut top = vec![Span::styled("dim  ", theme.style(Role::Muted))];
    for t in &tasks {
        let w = (cell_w as usize + 1) * 4;
        top.push(Span::styled(format!("{t:^w$}"), theme.style(Role::Title)));
    }
    let mut header = vec![String::new()];
    for _ in &tasks {
        header.extend(VARIANTS.iter().map(|v| {
            if rich {
                v.2.to_string()
            } else {
                // ACT, A+TE, PACT, P+TE fit five cells
                match v.2 {
                    "ACT+TE" => "A+TE".to_string(),
                    "PACT+TE" => "P+TE".to_string(),
                    other => other.to_string(),
                }
            }
        }));
    }
    let rows: Vec<Row> = dims
        .iter()
        .map(|&d| {
            let mut r = vec![ratatui::widgets::Cell::from(d.to_string())];
            for t in &tasks {
                for (arch, te, _) in VARIANTS {
                    let c = find(cells, t, arch, te, d);
                    let text = match c {
                        Some(c) if c.trials > 0 => {
                            let rate = 100.0 * c.successes as f64 / c.trials as f64;
                            if rich {
                                format!("{rate:.1} ({})", c.trials)
                            } else {
                                format!("{rate:.1}")
                            }
                        }
                        _ => "_".to_string(),
                    };
                    r.push(ratatui::widgets::Cell::from(text).style(theme.style(Role::Text)));
                }
            }
            Row::new(r)
        })
        .collect();
    let mut widths = vec![Constraint::Length(4)];
    widths.extend(std::iter::repeat_n(
        Constraint::Length(cell_w),
        tasks.len() * 4,
    ));
    let stops: usize = cells.iter().map(|c| c.interventions).sum();
    let title = match stops {
        0 => "Accuracy (% success; _ = no trials)".to_string(),
        n => format!("Accuracy (% success of all trials, {n} e-stopped; _ = no trials)"),
    };
    let block =
        panel(&title, theme).title_bottom(crate::ui::widgets::paths::trials_line(app, theme));
    let inner = block.inner(table_area);
    f.render_widget(block, table_area);
    let [head, body] = Layout::vertical([Constraint::Length(1), Constraint::Min(0)]).areas(inner);
    f.render_widget(Paragraph::new(Line::from(top)), head);
    if dims.is_empty() {
        f.render_widget(
            Paragraph::new("No trials scored yet: run a policy (6) and score each trial.")
                .style(theme.style(Role::Muted)),
            body,
        );
    } else {
        f.render_widget(
            Table::new(rows, widths)
                .header(Row::new(header).style(theme.style(Role::Muted)))
                .column_spacing(1),
            body,
        );
    }
    if detail.height < 3 {
        return;
    }
    let lines: Vec<Line> = cells
        .iter()
        .map(|c| {
            let ci = if c.trials == 0 {
                String::new()
            } else {
                let (lo, hi) = wilson_95(c.successes, c.trials);
                format!("95% CI {:.1}–{:.1}", lo * 100.0, hi * 100.0)
            };
            Line::from(vec![
                Span::styled(
                    format!(
                        "{:<9} {:<4} d={:<4} {:<6}",
                        c.task,
                        c.arch.to_uppercase(),
                        c.dim,
                        if c.te { "TE" } else { "no TE" }
                    ),
                    theme.style(Role::Text),
                ),
                Span::styled(
                    format!(
                        " {}/{} success, {} partial{}{}  ",
                        c.successes,
                        c.trials,
                        c.partials,
                        match c.interventions {
                            0 => String::new(),
                            n => format!(", {n} intervention"),
                        },
                        match c.aborted {
                            0 => String::new(),
                            n => format!(", {n} aborted"),
                        }
                    ),
                    theme.style(Role::Title),
                ),
                Span::styled(ci, theme.style(Role::Muted)),
            ])
        })
        .collect();
    f.render_widget(Paragraph::new(lines).block(panel("Tallies", theme)), detail);
}
