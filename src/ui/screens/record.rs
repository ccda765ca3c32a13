//! Recording: the episode / reset phase with its countdown (only while a recording is running:
//! armed in record mode), the phase clock, episode counters, the saved episodes (failed
//! demonstrations tagged; the cursor picks one to delete or redo), compact joints, the events
//! and the cameras when there is room.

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

/// The saved episodes, a window around the cursor; failed demonstrations are tagged.
fn draw_episodes(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let eps = &app.snapshot.recorded_episodes;
    let failed = eps.iter().filter(|e| e.failed).count();
    // the delete / redo keys are in the footer while they can be used (disarmed)
    let title = format!("Saved episodes: {} ({failed} failed)", eps.len());
    let rows = area.height.saturating_sub(2) as usize;
    let lines: Vec<Line> = if eps.is_empty() {
        vec![Line::styled(
            "no episodes saved yet",
            theme.style(Role::Muted),
        )]
    } else {
        let cur = app.record_cursor.min(eps.len() - 1);
        let first = cur.saturating_sub(rows.saturating_sub(1));
        eps.iter()
            .skip(first)
            .take(rows.max(1))
            .map(|e| {
                let here = e.index == eps[cur].index;
                let style = if here {
                    theme.style(Role::Focus)
                } else {
                    theme.style(Role::Text)
                };
                let mut spans = vec![Span::styled(
                    format!(
                        "{} {:>4} {:>6} frames",
                        if here { "▶" } else { " " },
                        e.index,
                        e.frames
                    ),
                    style,
                )];
                if e.failed {
                    spans.push(Span::styled(" FAILED", theme.style(Role::Warn)));
                }
                Line::from(spans)
            })
            .collect()
    };
    f.render_widget(Paragraph::new(lines).block(panel(&title, theme)), area);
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
        Paragraph::new(banner_lines(app, theme)).block(
            panel("Record", theme)
                .title_bottom(crate::ui::widgets::paths::recording_line(app, theme)),
        ),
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
        let [count, list, joints, events] = Layout::vertical([
            Constraint::Length(6),
            Constraint::Length(8),
            Constraint::Length(9),
            Constraint::Min(0),
        ])
        .areas(left);
        counters::draw(f, count, e, live, theme);
        draw_episodes(f, list, app, theme);
        joint_table::draw(f, joints, &snap.joints, app.selected_joint, true, theme);
        if events.height >= 3 {
            event_log::draw(f, events, &snap.events, theme);
        }
        super::draw_cameras(f, right, app, theme);
    } else if rest.height >= 9 {
        let [count, events] =
            Layout::vertical([Constraint::Length(6), Constraint::Min(0)]).areas(rest);
        let [count, list] =
            Layout::horizontal([Constraint::Min(0), Constraint::Length(40)]).areas(count);
        counters::draw(f, count, e, live, theme);
        draw_episodes(f, list, app, theme);
        event_log::draw(f, events, &snap.events, theme);
    } else {
        counters::draw(f, rest, e, live, theme);
    }
}
