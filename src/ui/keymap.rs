//! Keys → [`Action`]s: the default keymap in code, layered (scoring popup, then the current
//! screen, then global), with a user TOML file that overrides only the keys it names.
//! Space (e-stop) and Ctrl-C (e-stop + exit) are reserved and resolved before any layer.

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyModifiers};

use super::action::Action;
use super::app::ScreenId;

/// A key press, normalised (Shift folded into upper-case characters).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Key {
    pub code: KeyCodeOrd,
    pub ctrl: bool,
    pub alt: bool,
}

/// The key codes the keymap understands (an ordered mirror of crossterm's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum KeyCodeOrd {
    Char(char),
    Enter,
    Esc,
    Tab,
    BackTab,
    Backspace,
    Up,
    Down,
    Left,
    Right,
    PageUp,
    PageDown,
    Home,
    End,
    F(u8),
}

impl Key {
    pub const SPACE: Key = Key::plain(KeyCodeOrd::Char(' '));
    pub const CTRL_C: Key = Key {
        code: KeyCodeOrd::Char('c'),
        ctrl: true,
        alt: false,
    };

    pub const fn plain(code: KeyCodeOrd) -> Key {
        Key {
            code,
            ctrl: false,
            alt: false,
        }
    }

    pub const fn ch(c: char) -> Key {
        Key::plain(KeyCodeOrd::Char(c))
    }

    /// Convert a terminal key event; releases and unsupported keys give None.
    pub fn from_event(ev: &KeyEvent) -> Option<Key> {
        if ev.kind == KeyEventKind::Release {
            return None;
        }
        let code = match ev.code {
            KeyCode::Char(c) => {
                let c = if ev.modifiers.contains(KeyModifiers::CONTROL) {
                    c.to_ascii_lowercase()
                } else {
                    c
                };
                KeyCodeOrd::Char(c)
            }
            KeyCode::Enter => KeyCodeOrd::Enter,
            KeyCode::Esc => KeyCodeOrd::Esc,
            KeyCode::Tab => KeyCodeOrd::Tab,
            KeyCode::BackTab => KeyCodeOrd::BackTab,
            KeyCode::Backspace => KeyCodeOrd::Backspace,
            KeyCode::Up => KeyCodeOrd::Up,
            KeyCode::Down => KeyCodeOrd::Down,
            KeyCode::Left => KeyCodeOrd::Left,
            KeyCode::Right => KeyCodeOrd::Right,
            KeyCode::PageUp => KeyCodeOrd::PageUp,
            KeyCode::PageDown => KeyCodeOrd::PageDown,
            KeyCode::Home => KeyCodeOrd::Home,
            KeyCode::End => KeyCodeOrd::End,
            KeyCode::F(n) => KeyCodeOrd::F(n),
            _ => return None,
        };
        Some(Key {
            code,
            ctrl: ev.modifiers.contains(KeyModifiers::CONTROL),
            alt: ev.modifiers.contains(KeyModifiers::ALT),
        })
    }

    /// Parse a key name: `a`, `A`, `?`, `ctrl-r`, `alt-x`, `enter`, `esc`, `tab`, `backtab`,
    /// `backspace`, `up`, `down`, `left`, `right`, `pageup`, `pagedown`, `home`, `end`,
    /// `f1`..`f12`, `space`.
    pub fn parse(s: &str) -> Option<Key> {
        let mut ctrl = false;
        let mut alt = false;
        let mut rest = s;
        loop {
            if let Some(r) = rest.strip_prefix("ctrl-") {
                ctrl = true;
                rest = r;
            } else if let Some(r) = rest.strip_prefix("alt-") {
                alt = true;
                rest = r;
            } else {
                break;
            }
        }
        let mut chars = rest.chars();
        let code = match (chars.next(), chars.next()) {
            (Some(c), None) => KeyCodeOrd::Char(if ctrl { c.to_ascii_lowercase() } else { c }),
            _ => match rest {
                "space" => KeyCodeOrd::Char(' '),
                "enter" => KeyCodeOrd::Enter,
                "esc" => KeyCodeOrd::Esc,
                "tab" => KeyCodeOrd::Tab,
                "backtab" => KeyCodeOrd::BackTab,
                "backspace" => KeyCodeOrd::Backspace,
                "up" => KeyCodeOrd::Up,
                "down" => KeyCodeOrd::Down,
                "left" => KeyCodeOrd::Left,
                "right" => KeyCodeOrd::Right,
                "pageup" => KeyCodeOrd::PageUp,
                "pagedown" => KeyCodeOrd::PageDown,
                "home" => KeyCodeOrd::Home,
                "end" => KeyCodeOrd::End,
                f if f.starts_with('f') => match f[1..].parse::<u8>() {
                    Ok(n) if (1..=12).contains(&n) => KeyCodeOrd::F(n),
                    _ => return None,
                },
                _ => return None,
            },
        };
        Some(Key { code, ctrl, alt })
    }
}

impl fmt::Display for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.ctrl {
            write!(f, "ctrl-")?;
        }
        if self.alt {
            write!(f, "alt-")?;
        }
        match self.code {
            KeyCodeOrd::Char(' ') => write!(f, "space"),
            KeyCodeOrd::Char(c) => write!(f, "{c}"),
            KeyCodeOrd::Enter => write!(f, "enter"),
            KeyCodeOrd::Esc => write!(f, "esc"),
            KeyCodeOrd::Tab => write!(f, "tab"),
            KeyCodeOrd::BackTab => write!(f, "backtab"),
            KeyCodeOrd::Backspace => write!(f, "backspace"),
            KeyCodeOrd::Up => write!(f, "up"),
            KeyCodeOrd::Down => write!(f, "down"),
            KeyCodeOrd::Left => write!(f, "left"),
            KeyCodeOrd::Right => write!(f, "right"),
            KeyCodeOrd::PageUp => write!(f, "pageup"),
            KeyCodeOrd::PageDown => write!(f, "pagedown"),
            KeyCodeOrd::Home => write!(f, "home"),
            KeyCodeOrd::End => write!(f, "end"),
            KeyCodeOrd::F(n) => write!(f, "f{n}"),
        }
    }
}

/// Where a binding applies. Lookup order: popup, then screen, then global.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Layer {
    Global,
    Screen(ScreenId),
    /// The trial-scoring popup.
    Scoring,
}

impl Layer {
    /// Section name in keymap files.
    pub fn name(&self) -> &'static str {
        match self {
            Layer::Global => "global",
            Layer::Scoring => "scoring",
            Layer::Screen(s) => s.name(),
        }
    }

    pub fn from_name(name: &str) -> Option<Layer> {
        match name {
            "global" => Some(Layer::Global),
            "scoring" => Some(Layer::Scoring),
            other => ScreenId::ALL
                .iter()
                .find(|s| s.name() == other)
                .map(|s| Layer::Screen(*s)),
        }
    }

    /// Every layer, in help-screen order.
    pub fn all() -> Vec<Layer> {
        let mut v = vec![Layer::Global];
        v.extend(ScreenId::ALL.iter().map(|s| Layer::Screen(*s)));
        v.push(Layer::Scoring);
        v
    }
}

/// A keymap file could not be used.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum KeymapError {
    #[error("{path}: cannot read the keymap file: {message}")]
    Read { path: String, message: String },
    #[error("{path}: not valid TOML: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: unknown section `[{section}]`; use one of: {allowed}")]
    UnknownSection {
        path: String,
        section: String,
        allowed: String,
    },
    #[error("{path}: `[{section}]` must be a table of `\"key\" = \"action\"` lines")]
    NotATable { path: String, section: String },
    #[error("{path}: key `{section}.{key}`: `{key}` is not a key name; use e.g. `a`, `A`, `ctrl-r`, `enter`, `esc`, `tab`, `up`, `f5`")]
    UnknownKey {
        path: String,
        section: String,
        key: String,
    },
    #[error(
        "{path}: key `{section}.{key}`: `{key}` is reserved ({reserved}) and cannot be rebound"
    )]
    ReservedKey {
        path: String,
        section: String,
        key: String,
        reserved: &'static str,
    },
    #[error("{path}: key `{section}.{key}`: unknown action `{action}`; see the help screen (?) for action names, or use \"none\" to unbind")]
    UnknownAction {
        path: String,
        section: String,
        key: String,
        action: String,
    },
}

/// Bindings per layer.
#[derive(Debug, Clone, PartialEq)]
pub struct Keymap {
    layers: BTreeMap<Layer, BTreeMap<Key, Action>>,
}

impl Default for Keymap {
    fn default() -> Self {
        Self::defaults()
    }
}

impl Keymap {
    /// The built-in bindings.
    pub fn defaults() -> Keymap {
        use Action as A;
        let mut km = Keymap {
            layers: BTreeMap::new(),
        };
        let global: &[(&str, Action)] = &[
            ("q", A::Quit),
            ("?", A::ShowHelp),
            ("esc", A::Back),
            ("tab", A::NextScreen),
            ("backtab", A::PrevScreen),
            ("1", A::ShowDashboard),
            ("2", A::ShowTeleop),
            ("3", A::ShowRecord),
            ("4", A::ShowReplay),
            ("5", A::ShowModels),
            ("6", A::ShowRun),
            ("7", A::ShowResults),
            ("8", A::ShowCalibrate),
            ("9", A::ShowHelp),
            ("]", A::NextJoint),
            ("[", A::PrevJoint),
            ("J", A::ToggleAllJoints),
            ("e", A::AcknowledgeEStop),
            ("E", A::ResetEStop),
            ("p", A::Park),
        ];
        km.bind_all(Layer::Global, global);
        let lists: &[(&str, Action)] = &[
            ("up", A::CursorUp),
            ("down", A::CursorDown),
            ("k", A::CursorUp),
            ("j", A::CursorDown),
            ("enter", A::Select),
        ];
        km.bind_all(Layer::Screen(ScreenId::Teleop), &[("a", A::Arm)]);
        km.bind_all(
            Layer::Screen(ScreenId::Record),
            &[
                ("a", A::Arm),
                // LeRobot's recording keys (→ next, ← re-record, Esc stop) plus letters.
                ("n", A::NextEpisode),
                ("right", A::NextEpisode),
                ("r", A::ReRecord),
                ("left", A::ReRecord),
                ("x", A::StopRecording),
                ("esc", A::StopRecording),
                ("f", A::MarkFailed),
                // the saved episodes' list (capitals: they change what is on disk)
                ("up", A::CursorUp),
                ("down", A::CursorDown),
                ("k", A::CursorUp),
                ("j", A::CursorDown),
                ("D", A::DeleteEpisode),
                ("R", A::RedoEpisode),
            ],
        );
        km.bind_all(Layer::Screen(ScreenId::Replay), lists);
        km.bind_all(Layer::Screen(ScreenId::Replay), &[("a", A::Arm)]);
        km.bind_all(Layer::Screen(ScreenId::Models), lists);
        km.bind_all(
            Layer::Screen(ScreenId::Models),
            &[("t", A::ToggleTemporalEnsemble), ("r", A::RefreshModels)],
        );
        km.bind_all(
            Layer::Screen(ScreenId::Run),
            &[
                ("a", A::Arm),
                ("t", A::ToggleTemporalEnsemble),
                ("o", A::OpenScoring),
                ("x", A::AbortTrial),
            ],
        );
        km.bind_all(Layer::Screen(ScreenId::Help), lists);
        km.bind_all(
            Layer::Screen(ScreenId::Calibrate),
            &[
                ("down", A::NextJoint),
                ("up", A::PrevJoint),
                ("f", A::CalibrateFollower),
                ("l", A::CalibrateLeader),
                ("enter", A::ConfirmCalibrationStep),
                ("x", A::CancelCalibration),
            ],
        );
        km.bind_all(
            Layer::Scoring,
            &[
                ("s", A::ScoreSuccess),
                ("p", A::ScorePartial),
                ("f", A::ScoreFail),
                ("n", A::EditNote),
                ("enter", A::Select),
                ("esc", A::Back),
            ],
        );
        km
    }

    fn bind_all(&mut self, layer: Layer, pairs: &[(&str, Action)]) {
        let table = self.layers.entry(layer).or_default();
        for (k, a) in pairs {
            if let Some(key) = Key::parse(k) {
                table.insert(key, *a);
            }
        }
    }

    /// Bind `key` to `action` in `layer` (replacing what was there).
    pub fn bind(&mut self, layer: Layer, key: Key, action: Action) {
        self.layers.entry(layer).or_default().insert(key, action);
    }

    /// The action of `key` in `layer` only.
    pub fn get(&self, layer: Layer, key: Key) -> Option<Action> {
        self.layers.get(&layer).and_then(|t| t.get(&key)).copied()
    }

    /// Resolve a key for the given screen and popup state. Reserved keys first.
    pub fn resolve(&self, screen: ScreenId, scoring_open: bool, key: Key) -> Option<Action> {
        if key == Key::SPACE {
            return Some(Action::EStop);
        }
        if key == Key::CTRL_C {
            return Some(Action::Interrupt);
        }
        if scoring_open {
            if let Some(a) = self.get(Layer::Scoring, key) {
                return Some(a);
            }
        } else if let Some(a) = self.get(Layer::Screen(screen), key) {
            return Some(a);
        }
        self.get(Layer::Global, key)
    }

    /// Bindings of one layer, sorted by key.
    pub fn bindings(&self, layer: Layer) -> Vec<(Key, Action)> {
        self.layers
            .get(&layer)
            .map(|t| t.iter().map(|(k, a)| (*k, *a)).collect())
            .unwrap_or_default()
    }

    /// The first key bound to `action` in `layer` (for hints).
    pub fn key_for(&self, layer: Layer, action: Action) -> Option<Key> {
        self.layers
            .get(&layer)?
            .iter()
            .find(|(_, a)| **a == action)
            .map(|(k, _)| *k)
    }

    /// Load the defaults with a user file applied on top.
    pub fn load_with_overrides(path: &Path) -> Result<Keymap, KeymapError> {
        let text = std::fs::read_to_string(path).map_err(|e| KeymapError::Read {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        let mut km = Keymap::defaults();
        km.apply_overrides(&text, &path.display().to_string())?;
        Ok(km)
    }

    /// Apply a user keymap TOML: `[layer]` tables of `"key" = "action"`; `"none"` unbinds.
    pub fn apply_overrides(&mut self, text: &str, path: &str) -> Result<(), KeymapError> {
        let doc: toml::Table = toml::from_str(text).map_err(|e| KeymapError::Parse {
            path: path.to_string(),
            message: e.message().replace('\n', " "),
        })?;
        for (section, value) in doc {
            let layer = Layer::from_name(&section).ok_or_else(|| KeymapError::UnknownSection {
                path: path.to_string(),
                section: section.clone(),
                allowed: Layer::all()
                    .iter()
                    .map(|l| l.name())
                    .collect::<Vec<_>>()
                    .join(", "),
            })?;
            let table = value.as_table().ok_or_else(|| KeymapError::NotATable {
                path: path.to_string(),
                section: section.clone(),
            })?;
            for (key_name, action_value) in table {
                let key = Key::parse(key_name).ok_or_else(|| KeymapError::UnknownKey {
                    path: path.to_string(),
                    section: section.clone(),
                    key: key_name.clone(),
                })?;
                if key == Key::SPACE || key == Key::CTRL_C {
                    return Err(KeymapError::ReservedKey {
                        path: path.to_string(),
                        section: section.clone(),
                        key: key_name.clone(),
                        reserved: if key == Key::SPACE {
                            "e-stop"
                        } else {
                            "e-stop and exit"
                        },
                    });
                }
                let action_name = action_value.as_str().unwrap_or("");
                if action_name == "none" {
                    if let Some(t) = self.layers.get_mut(&layer) {
                        t.remove(&key);
                    }
                    continue;
                }
                let action = Action::from_name(action_name)
                    .filter(|a| !matches!(a, Action::EStop | Action::Interrupt))
                    .ok_or_else(|| KeymapError::UnknownAction {
                        path: path.to_string(),
                        section: section.clone(),
                        key: key_name.clone(),
                        action: action_value
                            .as_str()
                            .map(str::to_string)
                            .unwrap_or_else(|| action_value.to_string()),
                    })?;
                self.bind(layer, key, action);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_names_round_trip() {
        for name in [
            "a", "A", "?", "ctrl-r", "alt-x", "enter", "backtab", "f5", "space", "[",
        ] {
            let k = Key::parse(name).unwrap();
            assert_eq!(k.to_string(), name);
        }
        assert_eq!(Key::parse("f13"), None);
        assert_eq!(Key::parse("hyper"), None);
    }

    #[test]
    fn space_is_estop_everywhere_even_in_the_popup() {
        let km = Keymap::defaults();
        for s in ScreenId::ALL {
            assert_eq!(km.resolve(s, false, Key::SPACE), Some(Action::EStop));
            assert_eq!(km.resolve(s, true, Key::SPACE), Some(Action::EStop));
        }
    }

    #[test]
    fn popup_layer_shadows_screen_and_falls_back_to_global() {
        let km = Keymap::defaults();
        assert_eq!(
            km.resolve(ScreenId::Run, true, Key::ch('p')),
            Some(Action::ScorePartial)
        );
        assert_eq!(
            km.resolve(ScreenId::Run, false, Key::ch('p')),
            Some(Action::Park)
        );
        assert_eq!(
            km.resolve(ScreenId::Run, true, Key::ch('q')),
            Some(Action::Quit)
        );
    }

    #[test]
    fn user_file_overrides_only_what_it_names() {
        let mut km = Keymap::defaults();
        km.apply_overrides("[record]\nN = \"next-episode\"\nn = \"none\"\n", "k.toml")
            .unwrap();
        let rec = ScreenId::Record;
        assert_eq!(
            km.resolve(rec, false, Key::ch('N')),
            Some(Action::NextEpisode)
        );
        assert_eq!(km.resolve(rec, false, Key::ch('n')), None);
        assert_eq!(km.resolve(rec, false, Key::ch('r')), Some(Action::ReRecord));
    }

    #[test]
    fn bad_files_name_file_and_key() {
        let mut km = Keymap::defaults();
        let e = km
            .apply_overrides("[models]\nt = \"toggle-tee\"\n", "my.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("my.toml: key `models.t`") && e.contains("toggle-tee"),
            "{e}"
        );
        let e = km
            .apply_overrides("[models]\nsuperkey = \"quit\"\n", "my.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("models.superkey") && e.contains("not a key name"),
            "{e}"
        );
        let e = km
            .apply_overrides("[global]\nspace = \"quit\"\n", "my.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("reserved"), "{e}");
        let e = km
            .apply_overrides("[garage]\nx = \"quit\"\n", "my.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("[garage]") && e.contains("global"), "{e}");
    }
}
