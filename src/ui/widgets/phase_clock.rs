//! The phase clock: frame / max episode length as a gauge, the PACT phase value fed to the
//! model and the simulator's current sub-task stage.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Gauge, Paragraph};
use ratatui::Frame;

use crate::control::snapshot::PhaseView;
use crate::ui::theme::{Role, Theme};

use super::panel::panel;

/// Gauge ratio for the phase view (0 when the maximum is unknown).
pub fn ratio(p: &PhaseView) -> f64 {
    if p.max_frames == 0 {
        0.0
    } else {
        (p.frame as f64 / p.max_frames as f64).clamp(0.0, 1.0)
    }
}

/// Draw the clock; with 3+ inner rows it lists every stage.
pub fn draw(f: &mut Frame, area: Rect, p: &PhaseView, fps: f64, theme: &Theme) {
    let block = panel("Phase clock", theme);
    let inner = block.inner(area);
    f.render_widget(block, area);
    if inner.height == 0 {
        return;
    }
    let rows = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(1),
        Constraint::Min(0),
    ])
    .split(inner);
    let secs = |frames: usize| if fps > 0.0 { frames as f64 / fps } else { 0.0 };
    let label = format!(
        "frame {} / {}  ({:.1} / {:.1} s)",
        p.frame,
        p.max_frames,
        secs(p.frame),
        secs(p.max_frames)
    );
    let gauge = Gauge::default()
        .gauge_style(theme.style(Role::Gauge))
        .ratio(ratio(p))
        .label(Span::styled(label, theme.style(Role::Text)))
        .use_unicode(true);
    f.render_widget(gauge, rows[0]);
    if inner.height < 2 {
        return;
    }
    let stage = p
        .stage_index
        .and_then(|i| p.stages.get(i).map(|s| (i, s.as_str())));
    let mut spans = vec![
        Span::styled("PACT phase ", theme.style(Role::Muted)),
        Span::styled(format!("{:.3}", p.phase), theme.style(Role::Title)),
        Span::styled("  stage ", theme.style(Role::Muted)),
    ];
    match stage {
        Some((i, name)) => {
            spans.push(Span::styled(
                format!("{}/{} ", i + 1, p.stages.len()),
                theme.style(Role::Text),
            ));
            spans.push(Span::styled(name.to_string(), theme.style(Role::Focus)));
        }
        None => spans.push(Span::styled("—", theme.style(Role::Muted))),
    }
    f.render_widget(Paragraph::new(Line::from(spans)), rows[1]);
    if rows[2].height == 0 || p.stages.is_empty() {
        return;
    }
    let mut spans = Vec::new();
    for (i, s) in p.stages.iter().enumerate() {
        let role = match p.stage_index {
            Some(c) if c == i => Role::Focus,
            Some(c) if i < c => Role::JointOk,
            _ => Role::Muted,
        };
        if i > 0 {
            spans.push(Span::styled(" › ", theme.style(Role::Muted)));
        }
        spans.push(Span::styled(s.clone(), theme.style(role)));
    }
    f.render_widget(Paragraph::new(Line::from(spans)), rows[2]);
}
