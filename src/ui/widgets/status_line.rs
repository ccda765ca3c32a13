//! The status line: an unmistakable E-STOP / ARMED / DISARMED badge, mode, backend, loop rate,
//! inference p50/p99 against the control period, bus errors and the e-stop latency.

use ratatui::layout::Rect;
use ratatui::text::{Line, Span};
use ratatui::widgets::Paragraph;
use ratatui::Frame;

use crate::control::snapshot::{ArmedMode, SafetyState, Snapshot};
use crate::ui::theme::{Role, Theme};

/// Label of an armed mode.
pub fn mode_name(m: ArmedMode) -> &'static str {
    match m {
        ArmedMode::Teleop => "TELEOP",
        ArmedMode::Record => "RECORD",
        ArmedMode::Replay => "REPLAY",
        ArmedMode::Policy => "POLICY",
    }
}

/// The safety badge text and role.
pub fn badge(state: &SafetyState) -> (String, Role) {
    match state {
        SafetyState::EStopped { acknowledged, .. } => (
            if *acknowledged {
                " ■ E-STOP (ack) ".to_string()
            } else {
                " ■ E-STOP ".to_string()
            },
            Role::EStop,
        ),
        SafetyState::Armed(m) => (format!(" ● ARMED {} ", mode_name(*m)), Role::Armed),
        SafetyState::Arming(m) => (format!(" ◌ ARMING {} ", mode_name(*m)), Role::Warn),
        SafetyState::Parking => (" ◐ PARKING ".to_string(), Role::Warn),
        SafetyState::Disarmed => (" ○ DISARMED ".to_string(), Role::Disarmed),
    }
}

/// Draw the status line into a one-row area. Segments are added in priority order (badge,
/// screen, rate, inference, bus errors, …) and those that do not fit are dropped.
pub fn draw(f: &mut Frame, area: Rect, snap: &Snapshot, screen_title: &str, theme: &Theme) {
    let (text, role) = badge(&snap.safety);
    let narrow = area.width < 120;
    let period_ms = if snap.stats.nominal_hz > 0.0 {
        1000.0 / snap.stats.nominal_hz
    } else {
        0.0
    };
    let mut segments: Vec<(String, Role)> = vec![(screen_title.to_string(), Role::Title)];
    if !narrow {
        segments.push((snap.backend.clone(), Role::Text));
    }
    let hz_role = if snap.stats.nominal_hz > 0.0
        && snap.stats.achieved_hz < 0.9 * snap.stats.nominal_hz
        && snap.safety.is_armed()
    {
        Role::Warn
    } else {
        Role::Text
    };
    segments.push((
        format!(
            "{:.1}/{:.0} Hz",
            snap.stats.achieved_hz, snap.stats.nominal_hz
        ),
        hz_role,
    ));
    if let (Some(p50), Some(p99)) = (snap.stats.inference_p50_ms, snap.stats.inference_p99_ms) {
        let role = if period_ms > 0.0 && p99 > period_ms {
            Role::Warn
        } else {
            Role::Text
        };
        let text = if narrow {
            format!("inf {p50:.0}/{p99:.0}/{period_ms:.0}ms")
        } else {
            format!("inference p50 {p50:.1} p99 {p99:.1} of {period_ms:.1} ms")
        };
        segments.push((text, role));
    }
    segments.push((
        format!("bus err {}", snap.stats.bus_errors),
        if snap.stats.bus_errors > 0 {
            Role::Warn
        } else {
            Role::Text
        },
    ));
    if let Some(ms) = snap.stats.estop_latency_ms {
        segments.push((format!("stop {ms:.1} ms"), Role::Error));
    }
    if snap.stats.missed_deadlines > 0 || snap.stats.inference_overruns > 0 {
        segments.push((
            format!(
                "missed {} overrun {}",
                snap.stats.missed_deadlines, snap.stats.inference_overruns
            ),
            Role::Warn,
        ));
    }
    if narrow {
        segments.push((snap.backend.clone(), Role::Text));
    }
    segments.push((
        format!("{} t={:.1}s", snap.session_name, snap.t),
        Role::Muted,
    ));
    let mut used = text.chars().count() + 1;
    let mut spans = vec![Span::styled(text, theme.style(role)), Span::raw(" ")];
    for (i, (seg, role)) in segments.into_iter().enumerate() {
        let sep = if i == 0 { 0 } else { 3 };
        let w = seg.chars().count() + sep;
        if used + w > area.width as usize {
            continue;
        }
        used += w;
        if sep > 0 {
            spans.push(Span::styled(" │ ", theme.style(Role::Muted)));
        }
        spans.push(Span::styled(seg, theme.style(role)));
    }
    f.render_widget(Paragraph::new(Line::from(spans)), area);
}
