//! The footer: key hints generated from the keymap for the current screen or popup, so they
//! are always accurate; E-STOP first. Each hint has a rank; when the row is too narrow the
//! lesser hints go first, so E-STOP, quit and the screen's primary actions stay at 80 columns.
//! For a few seconds after a key that asked for something, the row answers it (a refusal,
//! "armed", a save) on the screen where the key was pressed: E-STOP first, the answer, then
//! the essential keys where the whole answer fits beside them; never over a popup.

use ratatui::layout::Rect;
use ratatui::text::{Line, Span};
use ratatui::widgets::Paragraph;
use ratatui::Frame;

use crate::control::snapshot::{ArmedMode, Level, SafetyState};
use crate::ui::action::Action;
use crate::ui::app::{App, ScreenId, FEEDBACK_S};
use crate::ui::keymap::{Key, Layer};
use crate::ui::theme::{Role, Theme};
use crate::ui::widgets::counters::recording_live;

/// Always shown (the e-stop, or what Space does in a note).
pub const RANK_ALWAYS: u8 = 0;
/// Kept at 80 columns: quit, leaving an e-stop, parking, the screen's primary actions.
pub const RANK_ESSENTIAL: u8 = 1;
/// The screen's other keys.
pub const RANK_SCREEN: u8 = 2;
/// Navigation, dropped first.
pub const RANK_NAV: u8 = 3;

/// One key hint.
#[derive(Debug, Clone, PartialEq)]
pub struct Hint {
    pub key: String,
    pub label: &'static str,
    pub rank: u8,
    /// Drawn in the e-stop style.
    pub estop: bool,
}

impl Hint {
    fn new(key: impl ToString, label: &'static str, rank: u8) -> Hint {
        Hint {
            key: key.to_string(),
            label,
            rank,
            estop: false,
        }
    }

    /// Columns the hint takes: " key label ".
    pub fn width(&self) -> usize {
        self.key.chars().count() + self.label.chars().count() + 3
    }
}

/// The actions that are the point of `screen` in the current state.
fn primary(app: &App) -> Vec<Action> {
    let snap = &app.snapshot;
    let armed = matches!(snap.safety, SafetyState::Armed(_) | SafetyState::Arming(_));
    match app.screen {
        ScreenId::Teleop if !armed => vec![Action::Arm],
        ScreenId::Record if recording_live(snap) => {
            vec![Action::StopRecording, Action::NextEpisode]
        }
        ScreenId::Record if !armed => vec![Action::Arm],
        ScreenId::Replay => vec![Action::Arm, Action::Select],
        ScreenId::Models => vec![Action::Select, Action::ToggleTemporalEnsemble],
        ScreenId::Run => vec![Action::Arm, Action::OpenScoring],
        ScreenId::Calibrate if snap.calibration.in_progress() => {
            vec![Action::ConfirmCalibrationStep, Action::CancelCalibration]
        }
        ScreenId::Calibrate => vec![Action::CalibrateFollower, Action::CalibrateLeader],
        _ => Vec::new(),
    }
}

/// Keys that do nothing in this state: arming an armed arm, recording controls with no
/// recording running.
fn pointless(app: &App, a: Action) -> bool {
    let snap = &app.snapshot;
    match a {
        Action::Arm => matches!(snap.safety, SafetyState::Armed(_) | SafetyState::Arming(_)),
        Action::AbortTrial => snap.safety != SafetyState::Armed(ArmedMode::Policy),
        // a stopped trial's outcome is fixed: only the note is left to add
        Action::ScoreSuccess | Action::ScorePartial | Action::ScoreFail => {
            app.scoring().is_some_and(|p| p.stopped.is_some())
        }
        Action::NextEpisode | Action::ReRecord | Action::StopRecording | Action::MarkFailed => {
            !recording_live(snap)
        }
        Action::DeleteEpisode | Action::RedoEpisode => {
            snap.safety != SafetyState::Disarmed || snap.recorded_episodes.is_empty()
        }
        Action::CursorUp | Action::CursorDown if app.screen == ScreenId::Record => {
            snap.recorded_episodes.len() < 2
        }
        _ => false,
    }
}

/// Hints in display order, each with its rank.
pub fn hints(app: &App) -> Vec<Hint> {
    let mut estop = Hint::new(Key::SPACE, Action::EStop.label(), RANK_ALWAYS);
    estop.estop = true;
    if let Some(p) = app.scoring() {
        if p.editing_note {
            if app.note_typeable() {
                return vec![
                    Hint::new(Key::SPACE, "types a space (arm parked)", RANK_ALWAYS),
                    Hint::new("enter", "end note", RANK_ESSENTIAL),
                    Hint::new("backspace", "delete", RANK_ESSENTIAL),
                ];
            }
            return vec![estop, Hint::new("enter", "leave note", RANK_ESSENTIAL)];
        }
    }
    let mut out = vec![estop];
    let (layer, primary) = if app.scoring().is_some() {
        let popup = vec![Action::Select, Action::EditNote];
        (Layer::Scoring, popup)
    } else {
        (Layer::Screen(app.screen), primary(app))
    };
    let mut seen = Vec::new();
    for (k, a) in app.keymap.bindings(layer) {
        if seen.contains(&a) || pointless(app, a) {
            continue;
        }
        seen.push(a);
        let rank = if primary.contains(&a) {
            RANK_ESSENTIAL
        } else {
            RANK_SCREEN
        };
        out.push(Hint::new(k, a.label(), rank));
    }
    let safety = &app.snapshot.safety;
    let global = [
        (Action::AcknowledgeEStop, RANK_ESSENTIAL),
        (Action::ResetEStop, RANK_ESSENTIAL),
        (Action::Park, RANK_ESSENTIAL),
        (Action::NextScreen, RANK_NAV),
        (Action::NextJoint, RANK_NAV),
        (Action::ShowHelp, RANK_NAV),
        (Action::ToggleAllJoints, RANK_NAV),
        (Action::Quit, RANK_ESSENTIAL),
    ];
    for (a, rank) in global {
        let relevant = match a {
            Action::AcknowledgeEStop => matches!(
                safety,
                SafetyState::EStopped {
                    acknowledged: false,
                    ..
                }
            ),
            Action::ResetEStop => matches!(
                safety,
                SafetyState::EStopped {
                    acknowledged: true,
                    ..
                }
            ),
            Action::Park => matches!(safety, SafetyState::Armed(_) | SafetyState::Arming(_)),
            // the screens with action traces
            Action::ToggleAllJoints => matches!(app.screen, ScreenId::Run | ScreenId::Dashboard),
            _ => true,
        };
        if !relevant || seen.contains(&a) {
            continue;
        }
        if let Some(k) = app.keymap.key_for(Layer::Global, a) {
            out.push(Hint::new(k, a.label(), rank));
        }
    }
    out
}

/// The hints that fit `width` columns: by rank (lesser ones dropped first), shown in order.
pub fn fitting(hints: Vec<Hint>, width: usize) -> Vec<Hint> {
    let mut order: Vec<usize> = (0..hints.len()).collect();
    order.sort_by_key(|&i| hints[i].rank);
    let mut keep = vec![false; hints.len()];
    let mut used = 0;
    for i in order {
        let w = hints[i].width();
        if used + w <= width {
            used += w;
            keep[i] = true;
        }
    }
    hints
        .into_iter()
        .zip(keep)
        .filter_map(|(h, k)| k.then_some(h))
        .collect()
}

/// The answer to the last command key while it is fresh and this is the screen it was
/// pressed on: the console's own note, or the loop's newest event since the key.
pub fn feedback(app: &App) -> Option<(String, Level)> {
    if app.popup.is_some() {
        return None;
    }
    let fb = app.feedback.as_ref()?;
    let now = app.snapshot.t;
    if fb.screen != app.screen || now - fb.since_t > FEEDBACK_S {
        return None;
    }
    if let Some(note) = &fb.note {
        return Some((note.clone(), Level::Warn));
    }
    app.snapshot
        .events
        .iter()
        .rev()
        .find(|e| e.t >= fb.since_t)
        .map(|e| (e.message.clone(), e.level))
}

/// Draw the hints into a one-row area (or the E-STOP hint and the key's feedback).
pub fn draw(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let mut spans = Vec::new();
    if let Some((text, level)) = feedback(app) {
        let role = match level {
            Level::Info => Role::Text,
            Level::Warn => Role::Warn,
            Level::Error => Role::Error,
        };
        // E-STOP, the answer, then the essential keys.
        let width = area.width as usize;
        let (estop, mut rest): (Vec<Hint>, Vec<Hint>) = hints(app)
            .into_iter()
            .filter(|h| h.rank <= RANK_ESSENTIAL)
            .partition(|h| h.rank == RANK_ALWAYS);
        let fixed = |hs: &[Hint]| hs.iter().map(Hint::width).sum::<usize>();
        // the essential keys only where the whole answer fits beside them
        if width.saturating_sub(fixed(&estop) + fixed(&rest) + 4) < text.chars().count() {
            rest.clear();
        }
        let room = width.saturating_sub(fixed(&estop) + fixed(&rest) + 4);
        push_hints(&mut spans, &estop, theme);
        spans.push(Span::styled("│ ", theme.style(Role::Muted)));
        let msg = super::text::ellipsize(&text, room);
        let pad = room.saturating_sub(msg.chars().count());
        spans.push(Span::styled(msg, theme.style(role)));
        if !rest.is_empty() {
            spans.push(Span::raw(" ".repeat(pad)));
            spans.push(Span::styled(" │", theme.style(Role::Muted)));
            push_hints(&mut spans, &rest, theme);
        }
        f.render_widget(Paragraph::new(Line::from(spans)), area);
        return;
    }
    push_hints(&mut spans, &fitting(hints(app), area.width as usize), theme);
    f.render_widget(Paragraph::new(Line::from(spans)), area);
}

fn push_hints(spans: &mut Vec<Span<'static>>, hints: &[Hint], theme: &Theme) {
    for h in hints {
        let key_role = if h.estop { Role::EStop } else { Role::Focus };
        spans.push(Span::styled(format!(" {} ", h.key), theme.style(key_role)));
        spans.push(Span::styled(
            format!("{} ", h.label),
            theme.style(Role::Muted),
        ));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lesser_hints_are_dropped_first_and_order_is_kept() {
        let h = |k: &str, l: &'static str, r| Hint::new(k, l, r);
        let all = vec![
            h("space", "E-STOP", RANK_ALWAYS),
            h("a", "arm", RANK_SCREEN),
            h("tab", "next screen", RANK_NAV),
            h("x", "stop recording", RANK_ESSENTIAL),
            h("q", "quit", RANK_ESSENTIAL),
        ];
        let kept: Vec<&str> = fitting(all.clone(), 48).iter().map(|h| h.label).collect();
        assert_eq!(kept, ["E-STOP", "arm", "stop recording", "quit"]);
        let kept: Vec<&str> = fitting(all, 40).iter().map(|h| h.label).collect();
        assert_eq!(kept, ["E-STOP", "stop recording", "quit"]);
    }
}
