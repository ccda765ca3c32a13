//! Teleoperation: the follower mirrors the leader. Shows leader vs follower per joint with
//! the largest gap (what pre-flight checks before arming), what to do next in the arm's
//! state, and the cameras when there is room.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::text::{Line, Span};
use ratatui::widgets::Paragraph;
use ratatui::Frame;

use crate::control::snapshot::{ArmedMode, SafetyState};
use crate::robot::JOINT_NAMES;
use crate::ui::action::Action;
use crate::ui::app::{App, ScreenId};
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

fn key(app: &App, layer: Layer, a: Action) -> String {
    app.keymap
        .key_for(layer, a)
        .map(|k| k.to_string())
        .unwrap_or_else(|| "?".into())
}

/// What the operator does next in this state (and how urgent it reads).
pub fn instruction(app: &App) -> (String, Role) {
    let snap = &app.snapshot;
    let arm = key(app, Layer::Screen(ScreenId::Teleop), Action::Arm);
    let sim = snap.backend == "sim";
    match &snap.safety {
        SafetyState::Armed(ArmedMode::Teleop) => (
            if sim {
                format!(
                    "Teleop armed at {:.0} fps: the follower copies the sim's operator, who starts a new scene after each demonstration.",
                    snap.stats.nominal_hz
                )
            } else {
                format!(
                    "Teleop armed at {:.0} fps: the follower copies the leader.",
                    snap.stats.nominal_hz
                )
            },
            Role::JointOk,
        ),
        SafetyState::Armed(mode) | SafetyState::Arming(mode) if *mode != ArmedMode::Teleop => (
            format!("Armed in {mode:?} mode: park it before arming teleop."),
            Role::Warn,
        ),
        SafetyState::Arming(_) => ("Arming teleop: pre-flight checks…".into(), Role::Text),
        SafetyState::Parking => (
            "Parking: the arm ramps to rest, then torque goes off.".into(),
            Role::Warn,
        ),
        SafetyState::EStopped { .. } => (
            format!(
                "E-stopped: acknowledge ({}) and reset ({}) before arming again.",
                key(app, Layer::Global, Action::AcknowledgeEStop),
                key(app, Layer::Global, Action::ResetEStop)
            ),
            Role::Error,
        ),
        SafetyState::Disarmed if sim => (
            format!("Press {arm} to arm teleop: the sim's operator starts a demonstration and the follower copies it."),
            Role::Text,
        ),
        SafetyState::Disarmed | SafetyState::Armed(_) => (
            format!("Move the leader close to the follower, then press {arm} to arm teleop."),
            Role::Text,
        ),
    }
}

pub fn draw(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let snap = &app.snapshot;
    let rich = super::is_rich(area);
    let [joints, info, cams] = Layout::vertical([
        Constraint::Length(9),
        Constraint::Length(6),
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
    let (what, role) = instruction(app);
    lines.push(Line::styled(what, theme.style(role)));
    lines.push(Line::styled(
        format!(
            "Space stops at once; {} parks the arm at rest.",
            key(app, Layer::Global, Action::Park)
        ),
        theme.style(Role::Muted),
    ));
    f.render_widget(
        Paragraph::new(lines)
            .wrap(ratatui::widgets::Wrap { trim: true })
            .block(panel("Teleop", theme)),
        info,
    );
    if cams.height >= 6 {
        super::draw_cameras(f, cams, app, theme);
    }
}
