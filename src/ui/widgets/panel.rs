//! The bordered panel every screen section sits in, styled from the theme.

use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, BorderType, Borders};

use crate::ui::theme::{Role, Theme};

/// A bordered block titled `title`.
pub fn panel<'a>(title: &'a str, theme: &Theme) -> Block<'a> {
    Block::default()
        .borders(Borders::ALL)
        .border_type(BorderType::Rounded)
        .border_style(theme.style(Role::Border))
        .title(Line::from(Span::styled(
            format!(" {title} "),
            theme.style(Role::Title),
        )))
}
