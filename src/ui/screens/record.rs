//! Recording: the episode / reset phase with its countdown, the phase clock, session counters,
//! compact joints and the cameras when there is room.

use ratatui::layout::{Alignment, Constraint, Layout, Rect};
use ratatui::text::{Line, Span};
use ratatui::widgets::Paragraph;
use ratatui::Frame;

use crate::control::snapshot::RecordPhase;
use crate::ui::app::App;
use crate::ui::theme::{Role, Theme};
use crate::ui::widgets::{counters, joint_table, panel::panel, phase_clock};

pub fn draw(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let snap = &app.snapshot;
    let e = &snap.episode;
    let [banner, phase, rest] = Layout::vertical([
        Constraint::Length(4),
        Constraint::Length(5),
        Constraint::Min(0),
    ])
    .areas(area);
    let (label, role) = match e.record_phase {
        Some(RecordPhase::Episode) => ("● RECORDING EPISODE", Role::Recording),
        Some(RecordPhase::Reset) => ("◌ RESET THE SCENE", Role::Warn),
        None => ("not recording", Role::Muted),
    };
    let lines = vec![
        Line::from(vec![
            Span::styled(format!(" {label} "), theme.style(role)),
            Span::styled(
                format!("  episode {} / {}", e.index + 1, e.total),
                theme.style(Role::Title),
            ),
        ])
        .alignment(Alignment::Center),
        Line::styled(
            if e.record_phase.is_some() {
                format!("{:.1} s left in this phase", e.remaining_s.max(0.0))
            } else {
                "arm with a to start the episode / reset cycle".to_string()
            },
            theme.style(Role::Text),
        )
        .alignment(Alignment::Center),
    ];
    f.render_widget(Paragraph::new(lines).block(panel("Record", theme)), banner);
    phase_clock::draw(f, phase, &snap.phase, snap.stats.nominal_hz, theme);
    if rest.height < 3 {
        return;
    }
    if super::is_rich(area) || area.width >= 120 {
        let [left, right] =
            Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)])
                .areas(rest);
        let [count, joints] =
            Layout::vertical([Constraint::Length(6), Constraint::Min(0)]).areas(left);
        counters::draw(f, count, e, theme);
        joint_table::draw(f, joints, &snap.joints, app.selected_joint, true, theme);
        super::draw_cameras(f, right, app, theme);
    } else {
        counters::draw(f, rest, e, theme);
    }
}
