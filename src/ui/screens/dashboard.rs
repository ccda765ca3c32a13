//! The dashboard: joints, phase clock, action traces, session counters, camera previews and
//! events, all live. Collapses to joints + phase + traces + counters below 120×34.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::Frame;

use crate::ui::app::App;
use crate::ui::theme::Theme;
use crate::ui::widgets::{counters, event_log, joint_table, phase_clock, traces};

pub fn draw(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let snap = &app.snapshot;
    let fps = snap.stats.nominal_hz;
    if super::is_rich(area) {
        let [left, right] =
            Layout::horizontal([Constraint::Percentage(58), Constraint::Percentage(42)])
                .areas(area);
        let [joints, phase, tr] = Layout::vertical([
            Constraint::Length(9),
            Constraint::Length(5),
            Constraint::Min(6),
        ])
        .areas(left);
        joint_table::draw(f, joints, &snap.joints, app.selected_joint, false, theme);
        phase_clock::draw(f, phase, &snap.phase, fps, theme);
        traces::draw(f, tr, &snap.traces, app.selected_joint, theme);
        let cam_h = (right.width / 2 * 3 / 8 + 2).clamp(6, right.height.saturating_sub(12));
        let [cams, count, events] = Layout::vertical([
            Constraint::Length(cam_h),
            Constraint::Length(6),
            Constraint::Min(3),
        ])
        .areas(right);
        super::draw_cameras(f, cams, app, theme);
        counters::draw(f, count, &snap.episode, theme);
        event_log::draw(f, events, &snap.events, theme);
    } else {
        let [joints, phase, rest] = Layout::vertical([
            Constraint::Length(9),
            Constraint::Length(4),
            Constraint::Min(0),
        ])
        .areas(area);
        joint_table::draw(f, joints, &snap.joints, app.selected_joint, true, theme);
        phase_clock::draw(f, phase, &snap.phase, fps, theme);
        if rest.height >= 4 {
            let [tr, count] =
                Layout::horizontal([Constraint::Percentage(55), Constraint::Percentage(45)])
                    .areas(rest);
            traces::draw(f, tr, &snap.traces, app.selected_joint, theme);
            counters::draw(f, count, &snap.episode, theme);
        }
    }
}
