//! Calibrate: runs LeRobot's calibration procedure on the connected arm through the control
//! loop (`f` follower, `l` leader, Enter when a step is done, `x` cancel): live raw ticks per
//! joint, half-turn homing, the ranges recorded while the operator moves the joints, the
//! direction check, and where the file was saved. Without a procedure it shows each joint's
//! position and the ticks it corresponds to (4096 per turn around 2048, LeRobot's DEGREES
//! mapping); on the simulated bench it says no calibration is needed.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::text::Line;
use ratatui::widgets::{Paragraph, Row, Table, Wrap};
use ratatui::Frame;

use crate::control::snapshot::CalibrationArm;
use crate::robot::calibration::procedure::{ProcedureView, Step};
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
    match &app.snapshot.calibration.procedure {
        Some((arm, p)) => draw_procedure(f, area, app, *arm, p, theme),
        None => draw_positions(f, area, app, theme),
    }
}

fn lines<'a>(text: &[String], role: Role, theme: &Theme) -> Vec<Line<'a>> {
    text.iter()
        .map(|s| Line::styled(s.clone(), theme.style(role)))
        .collect()
}

fn draw_procedure(
    f: &mut Frame,
    area: Rect,
    app: &App,
    arm: CalibrationArm,
    p: &ProcedureView,
    theme: &Theme,
) {
    let [head, table, help] = Layout::vertical([
        Constraint::Length(5),
        Constraint::Length(9),
        Constraint::Min(0),
    ])
    .areas(area);
    let title = format!("Calibrating the {} ({})", arm.label(), p.kind);
    let mut head_lines = vec![Line::styled(
        format!("Step {}/3: {}", p.step.number(), p.step.instruction()),
        theme.style(if p.step == Step::Done {
            Role::Armed
        } else {
            Role::Focus
        }),
    )];
    if let Some(problem) = &p.problem {
        head_lines.push(Line::styled(problem.clone(), theme.style(Role::Warn)));
    }
    f.render_widget(
        Paragraph::new(head_lines)
            .wrap(Wrap { trim: false })
            .block(panel(&title, theme)),
        head,
    );
    let rows: Vec<Row> = (0..NUM_JOINTS)
        .map(|j| {
            let (lo, hi) = p.ranges.map_or(("—".into(), "—".into()), |r| {
                (r[j].0.to_string(), r[j].1.to_string())
            });
            let offset = p.offsets.map_or("—".into(), |o| o[j].to_string());
            let direction = match (p.directions[j], p.step) {
                (Some(d), _) if d.ok => format!("ok {}→{}", d.before, d.after),
                (Some(d), _) => format!("DID NOT GROW {}→{}", d.before, d.after),
                (None, Step::Direction { joint }) if joint == j => "move it up…".into(),
                (None, _) if !p.check_direction => "skipped".into(),
                (None, _) => "—".into(),
            };
            let role = match (p.step, p.directions[j]) {
                (Step::Direction { joint }, _) if joint == j => Role::Focus,
                (_, Some(d)) if !d.ok => Role::Warn,
                _ if j == app.selected_joint => Role::Focus,
                _ => Role::Text,
            };
            Row::new(vec![
                JOINT_NAMES[j].to_string(),
                format!("{:>6}", p.raw[j]),
                format!("{lo:>6}"),
                format!("{hi:>6}"),
                format!("{offset:>7}"),
                direction,
            ])
            .style(theme.style(role))
        })
        .collect();
    f.render_widget(
        Table::new(
            rows,
            [
                Constraint::Length(14),
                Constraint::Length(7),
                Constraint::Length(7),
                Constraint::Length(7),
                Constraint::Length(8),
                Constraint::Min(12),
            ],
        )
        .header(
            Row::new(vec!["joint", "ticks", "min", "max", "offset", "direction"])
                .style(theme.style(Role::Muted)),
        )
        .block(panel("Raw servo ticks (live)", theme)),
        table,
    );
    let mut help_text: Vec<String> = vec![format!("file: {}", p.path.display())];
    help_text.extend::<Vec<String>>(match p.step {
        Step::Done => vec![
            "The calibration is in the motors and in the file; the arm uses it now.".into(),
            "Arm as usual (pre-flight checks the file), or press f / l to calibrate again.".into(),
        ],
        _ => vec![
            "Torque is off: move the arm by hand. Enter when the step is done.".into(),
            "x cancels and writes the previous calibration back. Space is the E-STOP.".into(),
            "1 homing: every joint mid-range → that pose reads 2047 (half-turn homing).".into(),
            "2 ranges: each joint end to end; wrist_roll is full-turn (0..4095).".into(),
            "3 direction: each joint up a little; its ticks must grow.".into(),
        ],
    });
    f.render_widget(
        Paragraph::new(lines(&help_text, Role::Text, theme))
            .wrap(Wrap { trim: false })
            .block(panel("File and keys", theme)),
        help,
    );
}

fn draw_positions(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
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
        .block(panel("Follower positions (4096 ticks/turn)", theme)),
        table,
    );
    let arms = &app.snapshot.calibration.arms;
    let steps: Vec<String> = if arms.is_empty() {
        vec![
            "The simulated bench needs no calibration: its joints are in LeRobot".into(),
            "units by construction. Real arms (backend so100 / so101 / koch) are".into(),
            "calibrated here (f follower, l leader) or with `pact calibrate`.".into(),
        ]
    } else {
        let keys: Vec<&str> = arms
            .iter()
            .map(|a| match a {
                CalibrationArm::Follower => "f: calibrate the follower",
                CalibrationArm::Leader => "l: calibrate the leader",
            })
            .collect();
        vec![
            format!("{} (disarmed arm; torque goes off).", keys.join(" · ")),
            "1. Put every joint in the middle of its range, Enter: half-turn homing".into(),
            "   makes that pose read 2047 ticks.".into(),
            "2. Move each joint through its whole range, Enter: min/max recorded.".into(),
            "3. Move each joint up a little, Enter: its ticks must grow.".into(),
            "Then the calibration is written to the motors and saved as LeRobot's".into(),
            "<id>.json (the session's [robot] / [leader] id and calibration_dir).".into(),
        ]
    };
    f.render_widget(
        Paragraph::new(lines(&steps, Role::Text, theme))
            .wrap(Wrap { trim: false })
            .block(panel("Calibration", theme)),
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
