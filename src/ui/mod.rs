//! The operator console (ratatui + crossterm): app state, actions, keymap, theme, widgets and
//! screens. Reads control snapshots, sends control commands.
