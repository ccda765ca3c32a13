//! Reports: the PNG figures (line plots, success-vs-dim with Wilson intervals, saliency
//! heatmaps, contact sheets, side-by-side panels) and the results table (`results.json` cells,
//! `table.md` in the paper's layout, the paper's Table 1 as data).
//!
//! Figures are drawn with `plotters` into an RGB buffer and encoded with `image`. Text needs a
//! TrueType font, loaded at run time from the usual system paths (see [`font`]).

pub mod compose;
pub mod font;
pub mod heatmap;
pub mod line;
pub mod palette;
pub mod paper;
pub mod raster;
pub mod saliency;
pub mod success;
pub mod table;

use std::path::PathBuf;

pub use compose::{contact_sheet, side_by_side, Tile};
pub use heatmap::{heatmap_overlay, overlay_image};
pub use line::{line_plot, Band, Series};
pub use raster::RgbImage;
pub use success::success_vs_dim;
pub use table::{Arch, TableCell};

/// What can go wrong while drawing or writing a report.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error(
        "no TrueType font found for plot text (tried {tried}); install the Debian package \
         `fonts-dejavu-core` (apt-get install fonts-dejavu-core) or set PACT_FONT=/path/to/font.ttf"
    )]
    NoFont { tried: String },
    #[error(
        "font file {path} is not a usable TrueType/OpenType font; point PACT_FONT at a .ttf file"
    )]
    BadFont { path: PathBuf },
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot encode or decode the PNG {path}: {source}")]
    Image {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    #[error("drawing {path} failed: {message}")]
    Draw { path: PathBuf, message: String },
    #[error("bad plot input for {path}: {message}")]
    Input { path: PathBuf, message: String },
}

impl ReportError {
    pub(crate) fn draw(path: &std::path::Path, e: impl std::fmt::Display) -> Self {
        ReportError::Draw {
            path: path.to_path_buf(),
            message: e.to_string(),
        }
    }
    pub(crate) fn input(path: &std::path::Path, message: impl Into<String>) -> Self {
        ReportError::Input {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}

#[cfg(test)]
pub(crate) mod testutil {
    //! Checks shared by the figure tests: the PNG exists, has the expected size, and is not
    //! blank (many distinct colours, a good share of non-background pixels).
    use std::path::Path;

    /// Also copies the PNG into `$PACT_KEEP_PNGS` when set, to look at the figures.
    pub fn assert_png_legible(path: &Path, width: u32, height: u32) {
        if let (Some(dir), Some(name)) = (std::env::var_os("PACT_KEEP_PNGS"), path.file_name()) {
            let _ = std::fs::copy(path, Path::new(&dir).join(name));
        }
        let img = image::open(path).expect("the PNG decodes").to_rgb8();
        assert_eq!(
            (img.width(), img.height()),
            (width, height),
            "{}",
            path.display()
        );
        let bg = img.get_pixel(0, 0).0;
        let mut colours = std::collections::HashSet::new();
        let mut ink = 0usize;
        for p in img.pixels() {
            colours.insert(p.0);
            if p.0 != bg {
                ink += 1;
            }
        }
        let share = ink as f64 / (width as f64 * height as f64);
        assert!(
            colours.len() > 20,
            "{}: only {} colours",
            path.display(),
            colours.len()
        );
        assert!(
            share > 0.02,
            "{}: only {share:.3} of pixels drawn",
            path.display()
        );
    }

    /// Count pixels close to `rgb` (within 40 per channel) — used to check that a given
    /// series colour or heatmap colour is present.
    pub fn count_near(path: &Path, rgb: [u8; 3]) -> usize {
        let img = image::open(path).expect("the PNG decodes").to_rgb8();
        img.pixels()
            .filter(|p| (0..3).all(|i| (p.0[i] as i32 - rgb[i] as i32).abs() <= 40))
            .count()
    }
}
