//! Replay: pick a recorded episode (cursor + Enter), then arm replay. Beside the list: the
//! replay's progress through the episode, joints, the phase clock and the cameras.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Gauge, Paragraph, Row, Table};
use ratatui::Frame;

use crate::control::snapshot::{ArmedMode, ReplayProgress, SafetyState};
use crate::ui::action::Action;
use crate::ui::app::{App, ScreenId};
use crate::ui::keymap::Layer;
use crate::ui::theme::{Role, Theme};
use crate::ui::widgets::{joint_table, panel::panel, phase_clock};

/// The progress label: episode, frame k / n and the seconds, and whether it is still playing.
pub fn progress_label(p: &ReplayProgress, playing: bool) -> String {
    let fps = p.fps.max(1) as f64;
    let shown = if p.frames == 0 { 0 } else { p.frame + 1 };
    let state = if playing {
        "playing"
    } else if shown >= p.frames {
        "played"
    } else {
        "stopped"
    };
    format!(
        "episode {} {state}: frame {shown} / {}  ({:.1} / {:.1} s)",
        p.episode,
        p.frames,
        shown as f64 / fps,
        p.frames as f64 / fps
    )
}

/// The label, without the seconds where it does not fit.
fn fit_label(label: String, p: &ReplayProgress, width: u16) -> String {
    if label.chars().count() <= width as usize {
        return label;
    }
    label
        .split("  (")
        .next()
        .map(str::to_string)
        .unwrap_or_else(|| format!("episode {} {}/{}", p.episode, p.frame + 1, p.frames))
}

fn draw_progress(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let snap = &app.snapshot;
    let block = panel("Replay", theme);
    let inner = block.inner(area);
    f.render_widget(block, area);
    let playing = snap.safety == SafetyState::Armed(ArmedMode::Replay);
    match &snap.replay {
        Some(p) => {
            let ratio = if p.frames == 0 {
                0.0
            } else {
                ((p.frame + 1) as f64 / p.frames as f64).clamp(0.0, 1.0)
            };
            let gauge = Gauge::default()
                .gauge_style(theme.style(if playing { Role::Gauge } else { Role::Muted }))
                .ratio(ratio)
                .label(Span::styled(
                    fit_label(progress_label(p, playing), p, inner.width),
                    theme.style(Role::Text),
                ))
                .use_unicode(true);
            f.render_widget(gauge, inner);
        }
        None => {
            let key = |l, a| {
                app.keymap
                    .key_for(l, a)
                    .map(|k| k.to_string())
                    .unwrap_or_else(|| "?".into())
            };
            let line = Line::from(vec![Span::styled(
                format!(
                    "nothing replayed yet: pick an episode ({}), then {} to arm",
                    key(Layer::Screen(ScreenId::Replay), Action::Select),
                    key(Layer::Screen(ScreenId::Replay), Action::Arm)
                ),
                theme.style(Role::Muted),
            )]);
            f.render_widget(Paragraph::new(line), inner);
        }
    }
}

pub fn draw(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let snap = &app.snapshot;
    let fps = snap.stats.nominal_hz.max(1.0);
    let [list, right] =
        Layout::horizontal([Constraint::Length(34), Constraint::Min(0)]).areas(area);
    let rows: Vec<Row> = snap
        .replay_episodes
        .iter()
        .enumerate()
        .map(|(i, (ep, frames))| {
            let style = if i == app.replay_cursor {
                theme.style(Role::Focus)
            } else {
                theme.style(Role::Text)
            };
            Row::new(vec![
                format!("{}{ep:>4}", if i == app.replay_cursor { "›" } else { " " }),
                format!("{frames:>7}"),
                format!("{:>7.1}", *frames as f64 / fps),
            ])
            .style(style)
        })
        .collect();
    let empty = rows.is_empty();
    let table = Table::new(
        rows,
        [
            Constraint::Length(6),
            Constraint::Length(8),
            Constraint::Length(8),
        ],
    )
    .header(Row::new(vec!["  ep", " frames", "  secs"]).style(theme.style(Role::Muted)))
    .block(panel(
        if empty {
            "Episodes (none recorded)"
        } else {
            "Episodes (enter: select)"
        },
        theme,
    ));
    f.render_widget(table, list);
    let [progress, joints, phase, cams] = Layout::vertical([
        Constraint::Length(3),
        Constraint::Length(9),
        Constraint::Length(5),
        Constraint::Min(0),
    ])
    .areas(right);
    draw_progress(f, progress, app, theme);
    joint_table::draw(
        f,
        joints,
        &snap.joints,
        app.selected_joint,
        right.width < 90,
        theme,
    );
    phase_clock::draw(f, phase, &snap.phase, snap.stats.nominal_hz, theme);
    if cams.height >= 4 {
        super::draw_cameras(f, cams, app, theme);
    }
}
