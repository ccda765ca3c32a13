//! Episode counters: episode k / N, frame, elapsed, record phase and countdown, the trial
//! tallies since the console started and the dataset totals.

use ratatui::layout::Rect;
use ratatui::text::{Line, Span};
use ratatui::widgets::Paragraph;
use ratatui::Frame;

use crate::control::snapshot::{ArmedMode, EpisodeView, RecordPhase, SafetyState, Snapshot};
use crate::ui::theme::{Role, Theme};

use super::panel::panel;

/// A recording is running: armed in record mode. The loop keeps the last episode view after
/// a recording ends (stopped, parked, e-stopped), so its record phase alone is stale.
pub fn recording_live(snap: &Snapshot) -> bool {
    snap.safety == SafetyState::Armed(ArmedMode::Record) && snap.episode.record_phase.is_some()
}

/// The counter lines; the REC / RESET countdown only while the recording is `live`.
pub fn lines<'a>(e: &EpisodeView, live: bool, theme: &Theme) -> Vec<Line<'a>> {
    let m = theme.style(Role::Muted);
    let t = theme.style(Role::Text);
    let mut out = vec![Line::from(vec![
        Span::styled("episode ", m),
        Span::styled(
            format!("{} / {}", e.index + 1, e.total),
            theme.style(Role::Title),
        ),
        Span::styled(" · frame ", m),
        Span::styled(e.frame.to_string(), t),
        Span::styled(" · ", m),
        Span::styled(format!("{:.1} s", e.elapsed_s), t),
    ])];
    if let Some(phase) = e.record_phase.filter(|_| live) {
        let (name, role) = match phase {
            RecordPhase::Episode => (" REC ", Role::Recording),
            RecordPhase::Reset => (" RESET ", Role::Warn),
        };
        out.push(Line::from(vec![
            Span::styled(name, theme.style(role)),
            Span::styled(format!(" {:.1} s left", e.remaining_s.max(0.0)), t),
        ]));
    }
    out.push(Line::from(vec![
        Span::styled("success ", m),
        Span::styled(e.successes.to_string(), theme.style(Role::JointOk)),
        Span::styled("  partial ", m),
        Span::styled(e.partials.to_string(), theme.style(Role::Warn)),
        Span::styled("  fail ", m),
        Span::styled(e.failures.to_string(), theme.style(Role::Error)),
    ]));
    out.push(Line::from(vec![
        Span::styled("dataset ", m),
        Span::styled(
            format!(
                "{} episodes, {} frames",
                e.dataset_episodes, e.dataset_frames
            ),
            t,
        ),
    ]));
    out
}

pub fn draw(f: &mut Frame, area: Rect, e: &EpisodeView, live: bool, theme: &Theme) {
    draw_captioned(f, area, e, live, Line::default(), theme);
}

/// The counters with a caption on the bottom border (where the session's output goes).
pub fn draw_captioned(
    f: &mut Frame,
    area: Rect,
    e: &EpisodeView,
    live: bool,
    caption: Line<'_>,
    theme: &Theme,
) {
    f.render_widget(
        Paragraph::new(lines(e, live, theme)).block(panel("Episodes", theme).title_bottom(caption)),
        area,
    );
}
