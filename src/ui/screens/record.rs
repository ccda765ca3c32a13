//! Recording: the episode / reset phase with its countdown (only while a recording is running:
//! armed in record mode), the phase clock, session counters, compact joints, the events and
//! the cameras when there is room.

use ratatui::layout::{Alignment, Constraint, Layout, Rect};
use ratatui::text::{Line, Span};
use ratatui::widgets::Paragraph;
use ratatui::Frame;

use crate::control::snapshot::{ArmedMode, RecordPhase, SafetyState};
use crate::ui::action::Action;
use crate::ui::app::{App, ScreenId};
use crate::ui::keymap::Layer;
use crate::ui::theme::{Role, Theme};
use crate::ui::widgets::{counters, event_log, joint_table, panel::panel, phase_clock};

/// The banner's two lines: what is happening and what to do next.
fn banner_lines<'a>(app: &App, theme: &Theme) -> Vec<Line<'a>> {
    let snap = &app.snapshot;
    let e = &snap.episode;
    let key = |a| {
        app.keymap
            .key_for(Layer::Screen(ScreenId::Record), a)
            .map(|k| k.to_string())
            .unwrap_or_else(|| "?".into())
    };
    let live = counters::recording_live(snap);
    let (label, role) = match e.record_phase.filter(|_| live) {
        Some(RecordPhase::Episode) => ("● RECORDING EPISODE", Role::Recording),
        Some(RecordPhase::Reset) => ("◌ RESET THE SCENE", Role::Warn),
        None => ("not recording", Role::Muted),
    };
    let progress = if live {
        format!("  episode {} / {}", e.index + 1, e.total)
    } else {
        format!("  {} episodes in the dataset", e.dataset_episodes)
    };
    let next = if live {
        format!(
            "{:.1} s left in this phase · {} stops (saves the episode in progress)",
            e.remaining_s.max(0.0),
            key(Action::StopRecording)
        )
    } else {
        match &snap.safety {
            SafetyState::Arming(ArmedMode::Record) => "pre-flight checks…".to_string(),
            SafetyState::Parking => "recording ended: parking the arm".to_string(),
            SafetyState::EStopped { .. } => {
                "recording ended by the e-stop (the episode in progress was dropped)".to_string()
            }
            _ => format!(
                "arm with {} to start the episode / reset cycle",
                key(Action::Arm)
            ),
        }
    };
    vec![
        Line::from(vec![
            Span::styled(format!(" {label} "), theme.style(role)),
            Span::styled(progress, theme.style(Role::Title)),
        ])
        .alignment(Alignment::Center),
        Line::styled(next, theme.style(Role::Text)).alignment(Alignment::Center),
    ]
}

pub fn draw(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let snap = &app.snapshot;
    let e = &snap.episode;
    let live = counters::recording_live(snap);
    let [banner, phase, rest] = Layout::vertical([
        Constraint::Length(4),
        Constraint::Length(5),
        Constraint::Min(0),
    ])
    .areas(area);
    f.render_widget(
        Paragraph::new(banner_lines(app, theme)).block(panel("Record", theme).title_bottom(crate::ui::widgets::paths::recording_line(app, theme))),
        banner,
    );
    phase_clock::draw(f, phase, &snap.phase, snap.stats.nominal_hz, theme);
    if rest.height < 3 {
        return;
    }
    if super::is_rich(area) || area.width >= 120 {
        let [left, right] =
            Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)])
                .areas(rest);
        let [count, joints, events] = Layout::vertical([
            Constraint::Length(6),
            Constraint::Length(9),
            Constraint::Min(0),
        ])
        .areas(left);
        counters::draw(f, count, e, live, theme);
        joint_table::draw(f, joints, &snap.joints, app.selected_joint, true, theme);
        if events.height >= 3 {
            event_log::draw(f, events, &snap.events, theme);
        }
        super::draw_cameras(f, right, app, theme);
    } else if rest.height >= 9 {
        let [count, events] =
            Layout::vertical([Constraint::Length(6), Constraint::Min(0)]).areas(rest);
        counters::draw(f, count, e, live, theme);
        event_log::draw(f, events, &snap.events, theme);
    } else {
        counters::draw(f, rest, e, live, theme);
    }
}
