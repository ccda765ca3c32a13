//! Semantic colours: widgets ask for a [`Role`] (armed, e-stop, warn, …), never a colour.
//! Built-in themes live in `themes/*.toml` (embedded); a user theme names a parent with
//! `inherits` and overrides only the roles and fields it names.

use std::path::Path;
use std::str::FromStr;

use ratatui::style::{Color, Modifier, Style};

/// What a piece of the screen means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Role {
    Text,
    Muted,
    Title,
    Border,
    Focus,
    Armed,
    Disarmed,
    EStop,
    Recording,
    Warn,
    Error,
    JointOk,
    JointNearLimit,
    TraceRaw,
    TraceSmoothed,
    TraceMeasured,
    Seam,
    Gauge,
}

impl Role {
    pub const ALL: [Role; 18] = [
        Role::Text,
        Role::Muted,
        Role::Title,
        Role::Border,
        Role::Focus,
        Role::Armed,
        Role::Disarmed,
        Role::EStop,
        Role::Recording,
        Role::Warn,
        Role::Error,
        Role::JointOk,
        Role::JointNearLimit,
        Role::TraceRaw,
        Role::TraceSmoothed,
        Role::TraceMeasured,
        Role::Seam,
        Role::Gauge,
    ];

    /// Name in theme files.
    pub fn name(&self) -> &'static str {
        match self {
            Role::Text => "text",
            Role::Muted => "muted",
            Role::Title => "title",
            Role::Border => "border",
            Role::Focus => "focus",
            Role::Armed => "armed",
            Role::Disarmed => "disarmed",
            Role::EStop => "estop",
            Role::Recording => "recording",
            Role::Warn => "warn",
            Role::Error => "error",
            Role::JointOk => "joint-ok",
            Role::JointNearLimit => "joint-near-limit",
            Role::TraceRaw => "trace-raw",
            Role::TraceSmoothed => "trace-smoothed",
            Role::TraceMeasured => "trace-measured",
            Role::Seam => "seam",
            Role::Gauge => "gauge",
        }
    }

    fn index(&self) -> usize {
        Role::ALL.iter().position(|r| r == self).unwrap_or(0)
    }
}

/// Built-in theme names and their embedded TOML.
pub const BUILTIN_THEMES: [(&str, &str); 3] = [
    ("default", include_str!("../../themes/default.toml")),
    (
        "high-contrast",
        include_str!("../../themes/high-contrast.toml"),
    ),
    ("light", include_str!("../../themes/light.toml")),
];

/// A theme file could not be used.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ThemeError {
    #[error("{path}: cannot read the theme file: {message}")]
    Read { path: String, message: String },
    #[error("{path}: not valid TOML: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: key `{key}`: {message}")]
    Value {
        path: String,
        key: String,
        message: String,
    },
    #[error("theme `{name}` is neither a built-in theme ({builtins}) nor a readable file")]
    NotFound { name: String, builtins: String },
}

/// Resolved styles per role.
#[derive(Debug, Clone, PartialEq)]
pub struct Theme {
    pub name: String,
    styles: [Style; Role::ALL.len()],
}

impl Default for Theme {
    fn default() -> Self {
        Theme::builtin("default").unwrap_or_else(|_| Theme {
            name: "default".into(),
            styles: [Style::default(); Role::ALL.len()],
        })
    }
}

impl Theme {
    /// Style for a role.
    pub fn style(&self, role: Role) -> Style {
        self.styles[role.index()]
    }

    /// Foreground colour of a role (for chart lines and pixels).
    pub fn fg(&self, role: Role) -> Color {
        self.style(role).fg.unwrap_or(Color::Reset)
    }

    /// One of the embedded themes.
    pub fn builtin(name: &str) -> Result<Theme, ThemeError> {
        let text = BUILTIN_THEMES
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| *t)
            .ok_or_else(|| ThemeError::NotFound {
                name: name.to_string(),
                builtins: builtin_names(),
            })?;
        let base = Theme {
            name: name.to_string(),
            styles: [Style::default(); Role::ALL.len()],
        };
        base.patched(text, &format!("themes/{name}.toml (built-in)"), 0)
    }

    /// A built-in name, or a path to a user theme file.
    pub fn load(spec: &str) -> Result<Theme, ThemeError> {
        if BUILTIN_THEMES.iter().any(|(n, _)| *n == spec) {
            return Theme::builtin(spec);
        }
        let path = Path::new(spec);
        if !path.exists() {
            return Err(ThemeError::NotFound {
                name: spec.to_string(),
                builtins: builtin_names(),
            });
        }
        Theme::load_file(path)
    }

    /// Load a user theme file (a patch over its `inherits` parent, default "default").
    pub fn load_file(path: &Path) -> Result<Theme, ThemeError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ThemeError::Read {
            path: p.clone(),
            message: e.to_string(),
        })?;
        Theme::from_user_toml(&text, &p)
    }

    /// Parse a user theme from text; `path` is used in messages.
    pub fn from_user_toml(text: &str, path: &str) -> Result<Theme, ThemeError> {
        let doc: toml::Table = toml::from_str(text).map_err(|e| ThemeError::Parse {
            path: path.to_string(),
            message: e.message().replace('\n', " "),
        })?;
        let parent = match doc.get("inherits") {
            None => "default",
            Some(toml::Value::String(s)) => s.as_str(),
            Some(_) => {
                return Err(value_err(path, "inherits", "must be a built-in theme name"));
            }
        };
        let base = Theme::builtin(parent).map_err(|_| {
            value_err(
                path,
                "inherits",
                format!(
                    "`{parent}` is not a built-in theme; use one of {}",
                    builtin_names()
                ),
            )
        })?;
        base.patched(text, path, 1)
    }

    /// Apply a theme document's `[roles]` over `self`.
    fn patched(mut self, text: &str, path: &str, _depth: u8) -> Result<Theme, ThemeError> {
        let doc: toml::Table = toml::from_str(text).map_err(|e| ThemeError::Parse {
            path: path.to_string(),
            message: e.message().replace('\n', " "),
        })?;
        for (key, value) in &doc {
            match key.as_str() {
                "name" => {
                    if let Some(n) = value.as_str() {
                        self.name = n.to_string();
                    }
                }
                "inherits" => {}
                "roles" => {
                    let roles = value
                        .as_table()
                        .ok_or_else(|| value_err(path, "roles", "must be a table of roles"))?;
                    for (role_name, patch) in roles {
                        let role = Role::ALL
                            .iter()
                            .find(|r| r.name() == role_name)
                            .copied()
                            .ok_or_else(|| {
                                value_err(
                                    path,
                                    &format!("roles.{role_name}"),
                                    format!(
                                        "unknown role; use one of {}",
                                        Role::ALL.map(|r| r.name()).join(", ")
                                    ),
                                )
                            })?;
                        let i = role.index();
                        self.styles[i] = apply_patch(self.styles[i], patch, path, role_name)?;
                    }
                }
                other => {
                    return Err(value_err(
                        path,
                        other,
                        "unknown key; a theme has `name`, `inherits` and `[roles]`",
                    ))
                }
            }
        }
        Ok(self)
    }
}

fn builtin_names() -> String {
    BUILTIN_THEMES.map(|(n, _)| n).join(", ")
}

fn value_err(path: &str, key: &str, message: impl Into<String>) -> ThemeError {
    ThemeError::Value {
        path: path.to_string(),
        key: key.to_string(),
        message: message.into(),
    }
}

fn apply_patch(
    mut style: Style,
    patch: &toml::Value,
    path: &str,
    role: &str,
) -> Result<Style, ThemeError> {
    let table = patch.as_table().ok_or_else(|| {
        value_err(
            path,
            &format!("roles.{role}"),
            "must be an inline table such as { fg = \"red\", bold = true }",
        )
    })?;
    for (field, v) in table {
        let key = format!("roles.{role}.{field}");
        match field.as_str() {
            "fg" | "bg" => {
                let s = v
                    .as_str()
                    .ok_or_else(|| value_err(path, &key, "must be a string colour"))?;
                let c = Color::from_str(s).map_err(|_| {
                    value_err(
                        path,
                        &key,
                        format!("`{s}` is not a colour; use a name (red, light-blue, dark-gray, …), #rrggbb or an index 0-255"),
                    )
                })?;
                style = if field == "fg" {
                    style.fg(c)
                } else {
                    style.bg(c)
                };
            }
            "bold" | "dim" | "italic" | "reversed" | "underlined" => {
                let on = v
                    .as_bool()
                    .ok_or_else(|| value_err(path, &key, "must be true or false"))?;
                let m = match field.as_str() {
                    "bold" => Modifier::BOLD,
                    "dim" => Modifier::DIM,
                    "italic" => Modifier::ITALIC,
                    "reversed" => Modifier::REVERSED,
                    _ => Modifier::UNDERLINED,
                };
                style = if on {
                    style.add_modifier(m)
                } else {
                    style.remove_modifier(m)
                };
            }
            _ => {
                return Err(value_err(
                    path,
                    &key,
                    "unknown field; use fg, bg, bold, dim, italic, reversed, underlined",
                ))
            }
        }
    }
    Ok(style)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtins_define_every_role() {
        for (name, text) in BUILTIN_THEMES {
            let doc: toml::Table = toml::from_str(text).unwrap();
            let roles = doc["roles"].as_table().unwrap();
            for r in Role::ALL {
                assert!(roles.contains_key(r.name()), "{name} lacks {}", r.name());
            }
            Theme::builtin(name).unwrap();
        }
    }

    /// WCAG contrast ratio of an RGB colour against white.
    fn contrast_on_white(r: u8, g: u8, b: u8) -> f64 {
        let lin = |c: u8| {
            let c = c as f64 / 255.0;
            if c <= 0.04045 {
                c / 12.92
            } else {
                ((c + 0.055) / 1.055).powf(2.4)
            }
        };
        let l = 0.2126 * lin(r) + 0.7152 * lin(g) + 0.0722 * lin(b);
        1.05 / (l + 0.05)
    }

    #[test]
    fn light_theme_text_without_a_background_reads_on_white() {
        // Palette-independent: RGB with WCAG AA contrast, or black and the dark ANSI hues.
        let t = Theme::builtin("light").unwrap();
        for role in Role::ALL {
            let s = t.style(role);
            if s.bg.is_some() {
                continue;
            }
            match s.fg {
                Some(Color::Rgb(r, g, b)) => {
                    let c = contrast_on_white(r, g, b);
                    assert!(c >= 4.5, "{}: contrast {c:.2} on white", role.name());
                }
                Some(Color::Black | Color::Blue | Color::Magenta) => {}
                other => panic!("{}: {other:?} may vanish on a light terminal", role.name()),
            }
        }
    }

    #[test]
    fn user_theme_overrides_only_named_fields() {
        let t = Theme::from_user_toml(
            "inherits = \"default\"\n[roles]\nwarn = { fg = \"#ff8800\" }\n",
            "mine.toml",
        )
        .unwrap();
        let d = Theme::builtin("default").unwrap();
        assert_eq!(t.style(Role::Warn).fg, Some(Color::Rgb(0xff, 0x88, 0)));
        // bold kept from the parent, other roles untouched
        assert!(t.style(Role::Warn).add_modifier.contains(Modifier::BOLD));
        assert_eq!(t.style(Role::EStop), d.style(Role::EStop));
        assert_eq!(d.style(Role::EStop).bg, Some(Color::Red));
    }

    #[test]
    fn bad_theme_names_file_and_key() {
        let e = Theme::from_user_toml("[roles]\nwarn = { fg = \"purpl\" }\n", "mine.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("mine.toml: key `roles.warn.fg`"), "{e}");
        assert!(e.contains("purpl"), "{e}");
        let e = Theme::from_user_toml("[roles]\nsparkle = { fg = \"red\" }\n", "mine.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("roles.sparkle") && e.contains("estop"), "{e}");
        let e = Theme::from_user_toml("inherits = \"neon\"\n", "mine.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`inherits`") && e.contains("high-contrast"),
            "{e}"
        );
        let e = Theme::from_user_toml("[roles]\nwarn = { blink = true }\n", "mine.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("roles.warn.blink"), "{e}");
    }
}
