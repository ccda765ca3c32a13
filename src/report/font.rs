//! The plot font: a TrueType file found at run time (never bundled), registered once with
//! plotters as the `sans-serif` family. Order: `$PACT_FONT`, then the usual system paths
//! (Debian/Ubuntu `fonts-dejavu-core` first).

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::style::{register_font, FontStyle};

use super::ReportError;

/// Family name the figures ask for.
pub const FAMILY: &str = "sans-serif";

/// Regular-weight candidates, most likely first.
const REGULAR: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation-sans/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/freefont/FreeSans.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
    "/Library/Fonts/Arial.ttf",
    "C:\\Windows\\Fonts\\arial.ttf",
];

static LOADED: OnceLock<Result<PathBuf, String>> = OnceLock::new();

/// Make sure the plot font is registered; returns the file used. Cheap after the first call.
pub fn ensure_font() -> Result<PathBuf, ReportError> {
    let r = LOADED.get_or_init(|| {
        let mut candidates: Vec<PathBuf> = Vec::new();
        if let Some(p) = std::env::var_os("PACT_FONT") {
            candidates.push(PathBuf::from(p));
        }
        candidates.extend(REGULAR.iter().map(PathBuf::from));
        load_first(&candidates)
    });
    match r {
        Ok(p) => Ok(p.clone()),
        Err(msg) if msg.starts_with("bad:") => Err(ReportError::BadFont {
            path: PathBuf::from(&msg[4..]),
        }),
        Err(tried) => Err(ReportError::NoFont {
            tried: tried.clone(),
        }),
    }
}

/// Register the first readable candidate (and its bold sibling when there is one).
/// Err("bad:<path>") for a file that is not a font, Err(list) when none exists.
fn load_first(candidates: &[PathBuf]) -> Result<PathBuf, String> {
    for path in candidates {
        let Ok(bytes) = std::fs::read(path) else {
            continue;
        };
        // plotters keeps `&'static` font data: leak it once per process (a few hundred KiB).
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        if register_font(FAMILY, FontStyle::Normal, bytes).is_err() {
            return Err(format!("bad:{}", path.display()));
        }
        if let Some(bold) = bold_sibling(path) {
            if let Ok(b) = std::fs::read(&bold) {
                let b: &'static [u8] = Box::leak(b.into_boxed_slice());
                // A broken bold file just falls back to the regular face.
                let _ = register_font(FAMILY, FontStyle::Bold, b);
            }
        }
        return Ok(path.clone());
    }
    Err(candidates
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", "))
}

fn bold_sibling(path: &Path) -> Option<PathBuf> {
    let name = path.file_name()?.to_str()?;
    let bold = if let Some(stem) = name.strip_suffix("-Regular.ttf") {
        format!("{stem}-Bold.ttf")
    } else {
        format!("{}-Bold.ttf", name.strip_suffix(".ttf")?)
    };
    Some(path.with_file_name(bold))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_fonts_list_every_path_tried() {
        let err = load_first(&[
            PathBuf::from("/nonexistent/a.ttf"),
            PathBuf::from("/nope/b.ttf"),
        ])
        .unwrap_err();
        assert_eq!(err, "/nonexistent/a.ttf, /nope/b.ttf");
        let msg = ReportError::NoFont { tried: err }.to_string();
        assert!(msg.contains("fonts-dejavu-core"), "{msg}");
    }

    #[test]
    fn a_file_that_is_not_a_font_is_reported() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.ttf");
        std::fs::write(&p, b"not a font").unwrap();
        assert_eq!(
            load_first(std::slice::from_ref(&p)).unwrap_err(),
            format!("bad:{}", p.display())
        );
    }

    #[test]
    fn bold_siblings_follow_the_naming_conventions() {
        assert_eq!(
            bold_sibling(Path::new("/f/DejaVuSans.ttf")).unwrap(),
            PathBuf::from("/f/DejaVuSans-Bold.ttf")
        );
        assert_eq!(
            bold_sibling(Path::new("/f/LiberationSans-Regular.ttf")).unwrap(),
            PathBuf::from("/f/LiberationSans-Bold.ttf")
        );
    }
}
