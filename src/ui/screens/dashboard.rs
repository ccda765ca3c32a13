//! The dashboard: joints, phase clock, action traces, episode counters, camera previews and
//! events, all live. Below 120×34: joints, phase, traces and counters, with the events as a
//! panel under them when it fits and a one-line strip of the newest event when it does not.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::Frame;

use crate::ui::app::App;
use crate::ui::theme::Theme;
use crate::ui::widgets::{counters, event_log, joint_table, phase_clock, traces};

pub fn draw(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let snap = &app.snapshot;
    let fps = snap.stats.nominal_hz;
    let live = counters::recording_live(snap);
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
        traces::draw(
            f,
            tr,
            &snap.traces,
            app.selected_joint,
            app.all_joints,
            theme,
        );
        let cam_h = (right.width / 2 * 3 / 8 + 2).clamp(6, right.height.saturating_sub(12));
        let [cams, count, events] = Layout::vertical([
            Constraint::Length(cam_h),
            Constraint::Length(6),
            Constraint::Min(3),
        ])
        .areas(right);
        super::draw_cameras(f, cams, app, theme);
        counters::draw(f, count, &snap.episode, live, theme);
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
        // The newest events stay visible at every size: a panel when there is room under
        // the traces, else a one-row strip.
        let events_h = match rest.height {
            h if h >= 14 => (h - 8).min(10),
            h if h >= 1 => 1,
            _ => 0,
        };
        let [upper, events] =
            Layout::vertical([Constraint::Min(0), Constraint::Length(events_h)]).areas(rest);
        if upper.height >= 4 {
            let [tr, count] =
                Layout::horizontal([Constraint::Percentage(55), Constraint::Percentage(45)])
                    .areas(upper);
            traces::draw(
                f,
                tr,
                &snap.traces,
                app.selected_joint,
                app.all_joints,
                theme,
            );
            counters::draw(f, count, &snap.episode, live, theme);
        }
        if events_h > 1 {
            event_log::draw(f, events, &snap.events, theme);
        } else if events_h == 1 {
            event_log::draw_last(f, events, &snap.events, theme);
        }
    }
}
