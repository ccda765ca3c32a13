//! Calibrate: per joint the position, the raw servo ticks it corresponds to (4096 ticks per
//! turn around the centre 2048, as LeRobot's DEGREES mode maps them), the limits in ticks,
//! and the calibration steps.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::text::Line;
use ratatui::widgets::{Paragraph, Row, Table, Wrap};
use ratatui::Frame;

use crate::robot::{JOINT_NAMES, NUM_JOINTS};
use crate::ui::app::App;
use crate::ui::theme::{Role, Theme};
use crate::ui::widgets::panel::panel;

/// Ticks per full turn of an STS3215 / XL330.
pub const TICKS_PER_TURN: f32 = 4096.0;
/// Raw tick at 0°.
pub const CENTRE_TICK: f32 = 2048.0;

/// Raw ticks of a joint angle in degrees.
pub fn degrees_to_ticks(deg: f32) -> i32 {
    (CENTRE_TICK + deg * TICKS_PER_TURN / 360.0).round() as i32
}

pub fn draw(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let j = &app.snapshot.joints;
    let [table, help] = Layout::vertical([Constraint::Length(9), Constraint::Min(0)]).areas(area);
    let rows: Vec<Row> = (0..NUM_JOINTS)
        .map(|i| {
            let is_gripper = i == NUM_JOINTS - 1;
            let (ticks, lim) = if is_gripper {
                ("—".to_string(), "0–100 % range".to_string())
            } else {
                (
                    degrees_to_ticks(j.follower[i]).to_string(),
                    format!(
                        "{}..{}",
                        degrees_to_ticks(j.limits[i].min),
                        degrees_to_ticks(j.limits[i].max)
                    ),
                )
            };
            let style = if i == app.selected_joint {
                theme.style(Role::Focus)
            } else {
                theme.style(Role::Text)
            };
            Row::new(vec![
                JOINT_NAMES[i].to_string(),
                format!("{:8.2}", j.follower[i]),
                format!("{ticks:>6}"),
                lim,
                format!("{} err", app.snapshot.stats.per_motor_errors[i]),
            ])
            .style(style)
        })
        .collect();
    f.render_widget(
        Table::new(
            rows,
            [
                Constraint::Length(14),
                Constraint::Length(9),
                Constraint::Length(7),
                Constraint::Length(14),
                Constraint::Length(8),
            ],
        )
        .header(
            Row::new(vec!["joint", "position", "ticks", "limits (ticks)", "bus"])
                .style(theme.style(Role::Muted)),
        )
        .block(panel("Raw servo positions (4096 ticks/turn)", theme)),
        table,
    );
    let steps = [
        "Calibrate a disarmed arm (writes LeRobot-compatible files):",
        "  pact calibrate --port /dev/serial/by-id/<arm> --id <name>",
        "1. Torque goes off. Put every joint in the middle of its range and",
        "   confirm: the homing offset makes that pose read 2048 ticks.",
        "2. Move each joint through its whole range: the min and max ticks",
        "   are recorded and written to the servo's position limits.",
        "3. <id>.json is saved next to LeRobot's calibration files.",
        "Up/down select a joint; its ticks must change smoothly by hand.",
    ];
    f.render_widget(
        Paragraph::new(
            steps
                .iter()
                .map(|s| Line::styled(*s, theme.style(Role::Text)))
                .collect::<Vec<_>>(),
        )
        .wrap(Wrap { trim: false })
        .block(panel("How to calibrate", theme)),
        help,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_follow_4096_per_turn() {
        assert_eq!(degrees_to_ticks(0.0), 2048);
        assert_eq!(degrees_to_ticks(90.0), 3072);
        assert_eq!(degrees_to_ticks(-180.0), 0);
    }
}
