//! Screens: the frame layout every screen shares (status line, tab bar, e-stop banner, body,
//! footer), the body of each screen, and the popups drawn over them. Drawing only reads `App`.

pub mod calibrate;
pub mod dashboard;
pub mod help;
pub mod models;
pub mod record;
pub mod replay;
pub mod results;
pub mod run;
pub mod scoring_popup;
pub mod teleop;

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Clear, Paragraph, Wrap};
use ratatui::Frame;

use crate::control::snapshot::SafetyState;

use super::app::{App, Popup, ScreenId};
use super::theme::{Role, Theme};
use super::widgets::{camera_view, footer, panel::panel, status_line};

/// Terminals at least this wide and tall get the rich layouts.
pub const RICH_WIDTH: u16 = 120;
pub const RICH_HEIGHT: u16 = 34;

/// Whether `area` is big enough for the rich layouts.
pub fn is_rich(area: Rect) -> bool {
    area.width >= RICH_WIDTH && area.height >= RICH_HEIGHT
}

/// Draw the whole console.
pub fn draw(f: &mut Frame, app: &App, theme: &Theme) {
    let area = f.area();
    let snap = &app.snapshot;
    let show_tabs = area.height >= 30;
    let estop_rows = if snap.safety.is_estopped() { 4 } else { 0 };
    let preflight_rows = if snap.preflight_failures.is_empty() {
        0
    } else {
        (snap.preflight_failures.len() as u16 + 2).min(area.height / 3)
    };
    let [status, tabs, banner, preflight, body, foot] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(u16::from(show_tabs)),
        Constraint::Length(estop_rows),
        Constraint::Length(preflight_rows),
        Constraint::Min(0),
        Constraint::Length(1),
    ])
    .areas(area);
    status_line::draw(f, status, snap, app.screen.title(), theme);
    if show_tabs {
        draw_tabs(f, tabs, app, theme);
    }
    if estop_rows > 0 {
        draw_estop_banner(f, banner, &snap.safety, app, theme);
    }
    if preflight_rows > 0 {
        let lines: Vec<Line> = snap
            .preflight_failures
            .iter()
            .map(|l| Line::styled(l.clone(), theme.style(Role::Error)))
            .collect();
        f.render_widget(
            Paragraph::new(lines)
                .wrap(Wrap { trim: false })
                .block(panel("Pre-flight refused to arm", theme)),
            preflight,
        );
    }
    match app.screen {
        ScreenId::Dashboard => dashboard::draw(f, body, app, theme),
        ScreenId::Teleop => teleop::draw(f, body, app, theme),
        ScreenId::Record => record::draw(f, body, app, theme),
        ScreenId::Replay => replay::draw(f, body, app, theme),
        ScreenId::Models => models::draw(f, body, app, theme),
        ScreenId::Run => run::draw(f, body, app, theme),
        ScreenId::Results => results::draw(f, body, app, theme),
        ScreenId::Calibrate => calibrate::draw(f, body, app, theme),
        ScreenId::Help => help::draw(f, body, app, theme),
    }
    footer::draw(f, foot, app, theme);
    if let Some(Popup::Scoring(p)) = &app.popup {
        scoring_popup::draw(f, area, p, app, theme);
    }
}

fn draw_tabs(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let mut spans = Vec::new();
    for s in ScreenId::ALL {
        let key = app
            .keymap
            .key_for(super::keymap::Layer::Global, show_action(s))
            .map(|k| k.to_string())
            .unwrap_or_default();
        let role = if s == app.screen {
            Role::Focus
        } else {
            Role::Muted
        };
        spans.push(Span::styled(
            format!(" {key} {} ", s.title()),
            theme.style(role),
        ));
    }
    f.render_widget(Paragraph::new(Line::from(spans)), area);
}

fn show_action(s: ScreenId) -> super::action::Action {
    use super::action::Action as A;
    match s {
        ScreenId::Dashboard => A::ShowDashboard,
        ScreenId::Teleop => A::ShowTeleop,
        ScreenId::Record => A::ShowRecord,
        ScreenId::Replay => A::ShowReplay,
        ScreenId::Models => A::ShowModels,
        ScreenId::Run => A::ShowRun,
        ScreenId::Results => A::ShowResults,
        ScreenId::Calibrate => A::ShowCalibrate,
        ScreenId::Help => A::ShowHelp,
    }
}

fn draw_estop_banner(f: &mut Frame, area: Rect, state: &SafetyState, app: &App, theme: &Theme) {
    let SafetyState::EStopped {
        reason,
        acknowledged,
    } = state
    else {
        return;
    };
    let key = |a| {
        app.keymap
            .key_for(super::keymap::Layer::Global, a)
            .map(|k| k.to_string())
            .unwrap_or_else(|| "?".into())
    };
    let next = if *acknowledged {
        format!(
            "acknowledged: press {} to reset to DISARMED (no motion)",
            key(super::action::Action::ResetEStop)
        )
    } else {
        format!(
            "torque OFF, latched: press {} to acknowledge, then {} to reset",
            key(super::action::Action::AcknowledgeEStop),
            key(super::action::Action::ResetEStop)
        )
    };
    let style = theme.style(Role::EStop);
    let latency = app
        .snapshot
        .stats
        .estop_latency_ms
        .map(|ms| format!(" · torque off {ms:.1} ms after the command"))
        .unwrap_or_default();
    let lines = vec![
        Line::styled(format!("■■ E-STOP ■■  {reason}{latency}"), style),
        Line::styled(next, style),
    ];
    f.render_widget(Clear, area);
    f.render_widget(
        Paragraph::new(lines)
            .style(style)
            .block(ratatui::widgets::Block::bordered().border_style(style)),
        area,
    );
}

/// Camera previews side by side (or stacked when the area is tall and narrow).
pub fn draw_cameras(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let snap = &app.snapshot;
    let n = snap.cameras.len().max(app.camera_names.len());
    if n == 0 || area.height < 4 {
        return;
    }
    // stack them when that gives the larger picture (cells are twice as tall as wide)
    let (fw, fh) = snap
        .cameras
        .first()
        .map(|c| (c.width.max(1) as f64, c.height.max(1) as f64))
        .unwrap_or((4.0, 3.0));
    let scale = |cw: f64, ch: f64| (cw / fw).min(2.0 * ch / fh);
    let (w, h) = (area.width as f64 - 2.0, area.height as f64 - 2.0);
    let side = scale(w / n as f64, h);
    let stack = scale(w, h / n as f64 - 2.0);
    let stacked = stack > side;
    let parts = if stacked {
        Layout::vertical(vec![Constraint::Ratio(1, n as u32); n]).split(area)
    } else {
        Layout::horizontal(vec![Constraint::Ratio(1, n as u32); n]).split(area)
    };
    for (i, r) in parts.iter().enumerate() {
        camera_view::draw(
            f,
            *r,
            &app.camera_name(i),
            snap.cameras.get(i),
            snap.t,
            theme,
        );
    }
}

/// A centred rectangle of at most `w`×`h` inside `area`.
pub fn centred(area: Rect, w: u16, h: u16) -> Rect {
    let w = w.min(area.width);
    let h = h.min(area.height);
    Rect::new(
        area.x + (area.width - w) / 2,
        area.y + (area.height - h) / 2,
        w,
        h,
    )
}
