//! The event log panel: watchdog trips, saves and errors, newest last.

use std::collections::VecDeque;

use ratatui::layout::Rect;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Paragraph, Wrap};
use ratatui::Frame;

use crate::control::snapshot::{Level, LogEvent};
use crate::ui::theme::{Role, Theme};

use super::panel::panel;

pub fn draw(f: &mut Frame, area: Rect, events: &VecDeque<LogEvent>, theme: &Theme) {
    let rows = area.height.saturating_sub(2) as usize;
    let skip = events.len().saturating_sub(rows);
    let lines: Vec<Line> = events
        .iter()
        .skip(skip)
        .map(|e| {
            let role = match e.level {
                Level::Info => Role::Text,
                Level::Warn => Role::Warn,
                Level::Error => Role::Error,
            };
            Line::from(vec![
                Span::styled(format!("{:7.1}s ", e.t), theme.style(Role::Muted)),
                Span::styled(e.message.clone(), theme.style(role)),
            ])
        })
        .collect();
    f.render_widget(
        Paragraph::new(lines)
            .wrap(Wrap { trim: true })
            .block(panel("Events", theme)),
        area,
    );
}
