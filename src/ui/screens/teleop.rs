//! Teleoperation: the follower mirrors the leader. Shows leader vs follower per joint with
//! the largest gap (what pre-flight checks before arming), and the cameras when there is room.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::text::{Line, Span};
use ratatui::widgets::Paragraph;
use ratatui::Frame;

use crate::robot::JOINT_NAMES;
use crate::ui::action::Action;
use crate::ui::app::App;
use crate::ui::keymap::Layer;
use crate::ui::theme::{Role, Theme};
use crate::ui::widgets::{joint_table, panel::panel};

/// The joint with the largest |leader − follower| and the gap.
pub fn largest_gap(app: &App) -> Option<(usize, f32)> {
    let j = &app.snapshot.joints;
    let leader = j.leader?;
    (0..leader.len())
        .map(|i| (i, (leader[i] - j.follower[i]).abs()))
        .max_by(|a, b| a.1.total_cmp(&b.1))
}

pub fn draw(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let snap = &app.snapshot;
    let rich = super::is_rich(area);
    let [joints, info, cams] = Layout::vertical([
        Constraint::Length(9),
        Constraint::Length(5),
        Constraint::Min(0),
    ])
    .areas(area);
    joint_table::draw(
        f,
        joints,
        &snap.joints,
        app.selected_joint,
        !rich && area.width < 100,
        theme,
    );
    let arm_key = app
        .keymap
        .key_for(Layer::Screen(crate::ui::app::ScreenId::Teleop), Action::Arm)
        .map(|k| k.to_string())
        .unwrap_or_else(|| "?".into());
    let mut lines = vec![match largest_gap(app) {
        Some((i, gap)) => Line::from(vec![
            Span::styled("largest leader–follower gap: ", theme.style(Role::Muted)),
            Span::styled(
                format!("{gap:.1} on {}", JOINT_NAMES[i]),
                theme.style(if gap > 8.0 { Role::Warn } else { Role::JointOk }),
            ),
        ]),
        None => Line::styled("no leader arm connected", theme.style(Role::Warn)),
    }];
    lines.push(Line::styled(
        format!("Move the leader close to the follower, then press {arm_key} to arm teleop."),
        theme.style(Role::Text),
    ));
    lines.push(Line::styled(
        "Space stops at once; p parks the arm at rest.",
        theme.style(Role::Muted),
    ));
    f.render_widget(Paragraph::new(lines).block(panel("Teleop", theme)), info);
    if cams.height >= 6 {
        super::draw_cameras(f, cams, app, theme);
    }
}
