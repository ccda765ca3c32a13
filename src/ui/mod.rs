//! The operator console (ratatui + crossterm). Keys go through the [`keymap`] to one
//! [`action::Action`] enum and one reducer (`App::update`, the only place state changes); the
//! [`screens`] draw the immutable [`app::App`] (which holds the newest control `Snapshot`) with
//! a semantic [`theme`]; [`run`] owns the terminal loop and sends control `Command`s.
//! Nothing here is visible to the layers below.

pub mod action;
pub mod app;
pub mod keymap;
mod reducer;
pub mod run;
pub mod screens;
pub mod terminal;
pub mod theme;
pub mod widgets;

pub use action::Action;
pub use app::{App, ScreenId};
pub use keymap::{Key, Keymap};
pub use theme::{Role, Theme};

/// Draw the whole console for `app` into a ratatui frame.
pub fn draw(f: &mut ratatui::Frame, app: &App, theme: &Theme) {
    screens::draw(f, app, theme)
}
