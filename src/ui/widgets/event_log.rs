//! The event log: watchdog trips, saves, e-stops and errors, newest last. The panel is filled
//! from the newest event backwards with each event's wrapped height counted, so the newest
//! events are always on screen however long the older ones are; where no panel fits, a
//! one-line strip shows the newest event. Repeats folded by the log show as "×N".

use std::collections::VecDeque;

use ratatui::layout::Rect;
use ratatui::text::{Line, Span};
use ratatui::widgets::Paragraph;
use ratatui::Frame;

use crate::control::snapshot::{Level, LogEvent};
use crate::ui::theme::{Role, Theme};

use super::panel::panel;
use super::text::wrap;

/// Width of the time column ("124.0s "), from the newest (largest) time so times align.
fn time_cols(events: &VecDeque<LogEvent>) -> usize {
    let newest = events.back().map(|e| e.t).unwrap_or(0.0);
    format!("{newest:.1}").chars().count() + 2
}

fn role(level: Level) -> Role {
    match level {
        Level::Info => Role::Text,
        Level::Warn => Role::Warn,
        Level::Error => Role::Error,
    }
}

/// The message with its repeat count.
fn text(e: &LogEvent) -> String {
    if e.count > 1 {
        format!("{} ×{}", e.message, e.count)
    } else {
        e.message.clone()
    }
}

/// One event as rows of `width` columns: the time, then the message with a hanging indent.
fn event_rows<'a>(e: &LogEvent, width: usize, cols: usize, theme: &Theme) -> Vec<Line<'a>> {
    let style = theme.style(role(e.level));
    let pieces = wrap(&text(e), width.saturating_sub(cols));
    pieces
        .into_iter()
        .enumerate()
        .map(|(i, piece)| {
            let lead = if i == 0 {
                let t = format!("{:.1}s", e.t);
                Span::styled(format!("{t:>w$} ", w = cols - 1), theme.style(Role::Muted))
            } else {
                Span::raw(" ".repeat(cols))
            };
            Line::from(vec![lead, Span::styled(piece, style)])
        })
        .collect()
}

/// The rows that fit `rows` × `width`: the newest events, oldest of them first. An event
/// taller than the space left shows its first rows only if it is the newest one.
pub fn fitting_lines<'a>(
    events: &VecDeque<LogEvent>,
    width: usize,
    rows: usize,
    theme: &Theme,
) -> Vec<Line<'a>> {
    let cols = time_cols(events);
    let mut picked: Vec<Vec<Line>> = Vec::new();
    let mut used = 0;
    for e in events.iter().rev() {
        let mut lines = event_rows(e, width, cols, theme);
        if used + lines.len() > rows {
            if picked.is_empty() {
                lines.truncate(rows);
                picked.push(lines);
            }
            break;
        }
        used += lines.len();
        picked.push(lines);
    }
    picked.into_iter().rev().flatten().collect()
}

/// The Events panel.
pub fn draw(f: &mut Frame, area: Rect, events: &VecDeque<LogEvent>, theme: &Theme) {
    let width = area.width.saturating_sub(2) as usize;
    let rows = area.height.saturating_sub(2) as usize;
    let lines = fitting_lines(events, width, rows, theme);
    f.render_widget(Paragraph::new(lines).block(panel("Events", theme)), area);
}

/// A one-row strip with the newest event, cut with "…" to the width.
pub fn draw_last(f: &mut Frame, area: Rect, events: &VecDeque<LogEvent>, theme: &Theme) {
    let m = theme.style(Role::Muted);
    let Some(e) = events.back() else {
        f.render_widget(Paragraph::new(Line::styled(" last event: none", m)), area);
        return;
    };
    let head = format!(" last event {:.1}s ", e.t);
    let room = (area.width as usize).saturating_sub(head.chars().count());
    let mut msg = text(e);
    if msg.chars().count() > room {
        msg = msg.chars().take(room.saturating_sub(1)).collect::<String>() + "…";
    }
    f.render_widget(
        Paragraph::new(Line::from(vec![
            Span::styled(head, m),
            Span::styled(msg, theme.style(role(e.level))),
        ])),
        area,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_newest_event_is_kept_when_older_ones_wrap() {
        let ev = |t: f64, m: &str| LogEvent {
            t,
            level: Level::Info,
            message: m.to_string(),
            count: 1,
        };
        let long = "a long message that needs several rows at this width to be read";
        let events: VecDeque<LogEvent> = [ev(1.0, long), ev(2.0, long), ev(3.0, "newest")].into();
        let lines = fitting_lines(&events, 30, 4, &Theme::default());
        assert!(lines.len() <= 4);
        let last: String = lines
            .last()
            .unwrap()
            .spans
            .iter()
            .map(|s| s.content.to_string())
            .collect();
        assert!(last.contains("newest"), "{last}");
    }
}
