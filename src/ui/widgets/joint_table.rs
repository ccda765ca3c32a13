//! The joint table: follower / leader / goal per joint, a bar inside the joint's limits that
//! turns to the warning role near a limit, temperature and load.

use ratatui::layout::{Constraint, Rect};
use ratatui::style::Style;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Cell, Row, Table};
use ratatui::Frame;

use crate::control::snapshot::JointsView;
use crate::robot::{JointLimit, ServoErrorBits, JOINT_NAMES, NUM_JOINTS};
use crate::ui::theme::{Role, Theme};

use super::panel::panel;

/// Share of the range at either end that counts as "near the limit".
pub const NEAR_LIMIT_FRACTION: f32 = 0.06;
/// Temperature shown in the warning role, °C.
pub const TEMP_WARN_C: f32 = 55.0;
/// |load| shown in the warning role, % of max torque.
pub const LOAD_WARN_PCT: f32 = 70.0;

/// True when `v` is within [`NEAR_LIMIT_FRACTION`] of either end of `limit`.
pub fn near_limit(limit: &JointLimit, v: f32) -> bool {
    let f = limit.fraction(v);
    !(NEAR_LIMIT_FRACTION..=1.0 - NEAR_LIMIT_FRACTION).contains(&f)
}

/// A bar `width` cells wide with a marker at `v`'s place inside `limit`.
pub fn limit_bar(limit: &JointLimit, v: f32, width: usize) -> String {
    if width == 0 {
        return String::new();
    }
    let f = limit.fraction(v).clamp(0.0, 1.0);
    let pos = ((f * (width.saturating_sub(1)) as f32).round() as usize).min(width - 1);
    let zero = if limit.min < 0.0 && limit.max > 0.0 {
        Some(
            ((limit.fraction(0.0) * (width.saturating_sub(1)) as f32).round() as usize)
                .min(width - 1),
        )
    } else {
        None
    };
    (0..width)
        .map(|i| {
            if i == pos {
                '█'
            } else if Some(i) == zero {
                '┼'
            } else if i == 0 || i == width - 1 {
                '│'
            } else {
                '─'
            }
        })
        .collect()
}

fn unit(joint: usize) -> &'static str {
    if joint == NUM_JOINTS - 1 {
        "%"
    } else {
        "°"
    }
}

fn fmt_opt(v: Option<f32>) -> String {
    v.map(|v| format!("{v:7.1}"))
        .unwrap_or_else(|| "      —".into())
}

/// Draw the table. `selected` is highlighted; `compact` drops the leader and goal columns.
pub fn draw(
    f: &mut Frame,
    area: Rect,
    view: &JointsView,
    selected: usize,
    compact: bool,
    theme: &Theme,
) {
    let block = panel("Joints", theme);
    let inner_w = area.width.saturating_sub(2) as usize;
    let fixed = if compact {
        14 + 8 + 6 + 6 + 4
    } else {
        14 + 8 * 3 + 6 + 6 + 6
    };
    let bar_w = inner_w.saturating_sub(fixed).clamp(4, 40);
    let header_cells: Vec<&str> = if compact {
        vec!["joint", "pos", "range", "°C", "load"]
    } else {
        vec!["joint", "follower", "leader", "goal", "range", "°C", "load"]
    };
    let header = Row::new(header_cells).style(theme.style(Role::Muted));
    let rows = (0..NUM_JOINTS).map(|j| {
        let pos = view.follower[j];
        let limit = &view.limits[j];
        let h = &view.health[j];
        let near = near_limit(limit, pos);
        let bar_role = if near {
            Role::JointNearLimit
        } else {
            Role::JointOk
        };
        let name_style = if h.error_bits != 0 {
            theme.style(Role::Error)
        } else if j == selected {
            theme.style(Role::Focus)
        } else {
            theme.style(Role::Text)
        };
        let mut name = JOINT_NAMES[j].to_string();
        if h.error_bits != 0 {
            name = format!(
                "{name} ⚠{}",
                ServoErrorBits::describe(h.error_bits).join(",")
            );
        }
        let temp_role = if h.temperature_c >= TEMP_WARN_C {
            Role::Warn
        } else {
            Role::Text
        };
        let load_role = if h.load_pct.abs() >= LOAD_WARN_PCT {
            Role::Warn
        } else {
            Role::Text
        };
        let pos_cell = Cell::from(Line::from(vec![
            Span::styled(
                format!("{pos:7.1}"),
                theme.style(if near {
                    Role::JointNearLimit
                } else {
                    Role::Text
                }),
            ),
            Span::styled(unit(j), theme.style(Role::Muted)),
        ]));
        let mut cells = vec![Cell::from(name).style(name_style), pos_cell];
        if !compact {
            cells.push(Cell::from(fmt_opt(view.leader.map(|l| l[j]))));
            cells.push(Cell::from(fmt_opt(view.goal.map(|g| g[j]))));
        }
        cells.push(Cell::from(limit_bar(limit, pos, bar_w)).style(theme.style(bar_role)));
        cells.push(Cell::from(format!("{:4.0}", h.temperature_c)).style(theme.style(temp_role)));
        cells.push(Cell::from(format!("{:4.0}%", h.load_pct)).style(theme.style(load_role)));
        Row::new(cells)
    });
    let widths: Vec<Constraint> = if compact {
        vec![
            Constraint::Length(14),
            Constraint::Length(8),
            Constraint::Length(bar_w as u16),
            Constraint::Length(4),
            Constraint::Length(5),
        ]
    } else {
        vec![
            Constraint::Length(14),
            Constraint::Length(8),
            Constraint::Length(7),
            Constraint::Length(7),
            Constraint::Length(bar_w as u16),
            Constraint::Length(4),
            Constraint::Length(5),
        ]
    };
    let table = Table::new(rows, widths)
        .header(header)
        .column_spacing(1)
        .style(Style::default())
        .block(block);
    f.render_widget(table, area);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bar_places_marker_and_zero() {
        let l = JointLimit {
            min: -100.0,
            max: 100.0,
        };
        assert_eq!(limit_bar(&l, 0.0, 11), "│────█────│");
        assert_eq!(limit_bar(&l, -100.0, 11), "█────┼────│");
        assert_eq!(limit_bar(&l, 250.0, 11), "│────┼────█");
    }

    #[test]
    fn near_limit_at_both_ends_only() {
        let l = JointLimit {
            min: 0.0,
            max: 100.0,
        };
        assert!(near_limit(&l, 2.0));
        assert!(near_limit(&l, 97.0));
        assert!(!near_limit(&l, 50.0));
        assert!(near_limit(&l, 130.0));
    }
}
