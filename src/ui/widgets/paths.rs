//! Where the session writes and reads, as one-line panel captions: the recording's dataset,
//! the scored-trials log and the checkpoint search directories (set by the console from the
//! session and `--models`; empty in a bare `App`).

use std::path::PathBuf;

use ratatui::text::{Line, Span};

use crate::ui::app::App;
use crate::ui::theme::{Role, Theme};

fn caption<'a>(label: &str, value: String, theme: &Theme) -> Line<'a> {
    Line::from(vec![
        Span::styled(format!(" {label} "), theme.style(Role::Muted)),
        Span::styled(format!("{value} "), theme.style(Role::Text)),
    ])
}

fn show(p: &Option<PathBuf>) -> Option<String> {
    p.as_ref().map(|p| p.display().to_string())
}

/// " saving to data/sim-feeding " (nothing when the session records nowhere: pre-flight
/// refuses to arm Record then, and says why).
pub fn recording_line<'a>(app: &App, theme: &Theme) -> Line<'a> {
    match show(&app.dataset_root) {
        Some(p) => caption("saving to", p, theme),
        None => Line::default(),
    }
}

/// " scores to data/sim-feeding.trials.jsonl ".
pub fn trials_line<'a>(app: &App, theme: &Theme) -> Line<'a> {
    match show(&app.trials_path) {
        Some(p) => caption("scores to", p, theme),
        None => Line::default(),
    }
}

/// The checkpoint search directories, comma-separated ("—" when none).
pub fn search_text(app: &App) -> String {
    if app.model_search.is_empty() {
        return "—".into();
    }
    app.model_search
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// " searched models, zoo ".
pub fn search_line<'a>(app: &App, theme: &Theme) -> Line<'a> {
    caption("searched", search_text(app), theme)
}
