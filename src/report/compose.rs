//! Composite figures: a contact sheet (a grid of labelled tiles, e.g. saliency overlays of
//! sampled frames) and side-by-side panels (e.g. dim 512 vs dim 32 on the same frame).

use std::path::Path;

use plotters::prelude::*;

use super::raster::{render, RgbImage};
use super::{font::FAMILY, ReportError};

/// One tile of a contact sheet.
#[derive(Debug, Clone, PartialEq)]
pub struct Tile {
    pub image: RgbImage,
    pub label: String,
}

impl Tile {
    pub fn new(image: RgbImage, label: impl Into<String>) -> Self {
        Tile {
            image,
            label: label.into(),
        }
    }
}

const GAP: u32 = 10;
const LABEL_H: u32 = 26;

/// A grid of `cols` columns; every tile is fitted into the first tile's size (scaled to at
/// most 320×240), with its label underneath.
pub fn contact_sheet(path: &Path, tiles: &[Tile], cols: usize) -> Result<(), ReportError> {
    let first = tiles
        .first()
        .ok_or_else(|| ReportError::input(path, "no tiles"))?;
    if cols == 0 {
        return Err(ReportError::input(path, "cols must be at least 1"));
    }
    let cell = first.image.fitted(320, 240);
    let (tw, th) = (cell.width, cell.height);
    let cols = cols.min(tiles.len()) as u32;
    let rows = tiles.len().div_ceil(cols as usize) as u32;
    let cw = GAP + cols * (tw + GAP);
    let ch = GAP + rows * (th + LABEL_H + GAP);
    let slot = |i: usize| {
        let (c, r) = (i as u32 % cols, i as u32 / cols);
        (GAP + c * (tw + GAP), GAP + r * (th + LABEL_H + GAP))
    };
    let mut canvas = render(path, cw, ch, |root| {
        for (i, t) in tiles.iter().enumerate() {
            let (x, y) = slot(i);
            root.draw(&Text::new(
                t.label.clone(),
                (x as i32 + 2, (y + th + 5) as i32),
                (FAMILY, 15).into_font(),
            ))
            .map_err(|e| ReportError::draw(path, e))?;
        }
        Ok(())
    })?;
    for (i, t) in tiles.iter().enumerate() {
        let img = t.image.fitted(tw, th);
        let (x, y) = slot(i);
        canvas.blit(&img, x + (tw - img.width) / 2, y + (th - img.height) / 2);
    }
    canvas.save_png(path)
}

/// Panels in one row, scaled to a common height (the tallest, capped at 480 px), each with
/// its label above. `labels` must have one entry per panel.
pub fn side_by_side(path: &Path, panels: &[RgbImage], labels: &[&str]) -> Result<(), ReportError> {
    if panels.is_empty() {
        return Err(ReportError::input(path, "no panels"));
    }
    if labels.len() != panels.len() {
        return Err(ReportError::input(
            path,
            format!("{} panels but {} labels", panels.len(), labels.len()),
        ));
    }
    let height = panels.iter().map(|p| p.height).max().unwrap_or(1).min(480);
    let scaled: Vec<RgbImage> = panels
        .iter()
        .map(|p| {
            let w =
                ((p.width as f64 * height as f64 / p.height.max(1) as f64).round() as u32).max(1);
            p.resized(w, height)
        })
        .collect();
    let top = GAP + LABEL_H + 4;
    let cw = GAP + scaled.iter().map(|p| p.width + GAP).sum::<u32>();
    let ch = top + height + GAP;
    let xs: Vec<u32> = scaled
        .iter()
        .scan(GAP, |x, p| {
            let here = *x;
            *x += p.width + GAP;
            Some(here)
        })
        .collect();
    let mut canvas = render(path, cw, ch, |root| {
        for (label, x) in labels.iter().zip(&xs) {
            root.draw(&Text::new(
                label.to_string(),
                (*x as i32, GAP as i32 + 2),
                (FAMILY, 20).into_font(),
            ))
            .map_err(|e| ReportError::draw(path, e))?;
        }
        Ok(())
    })?;
    for (p, x) in scaled.iter().zip(&xs) {
        canvas.blit(p, *x, top);
    }
    canvas.save_png(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::testutil::assert_png_legible;

    fn gradient(w: u32, h: u32, tint: u8) -> RgbImage {
        let mut rgb = Vec::new();
        for y in 0..h {
            for x in 0..w {
                rgb.extend_from_slice(&[(x * 255 / w) as u8, (y * 255 / h) as u8, tint]);
            }
        }
        RgbImage::from_raw(w, h, rgb).unwrap()
    }

    #[test]
    fn contact_sheet_lays_tiles_out_in_a_grid() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sheet.png");
        let tiles: Vec<Tile> = (0..5)
            .map(|i| Tile::new(gradient(128, 96, 40 * i as u8), format!("frame {}", i * 30)))
            .collect();
        contact_sheet(&p, &tiles, 3).unwrap();
        // 128x96 tiles scale to 320x240; 3 columns, 2 rows.
        assert_png_legible(&p, 10 + 3 * 330, 10 + 2 * (240 + 26 + 10));
        let img = RgbImage::load_png(&p).unwrap();
        // Tile 4 (row 1, col 1) top-left corner is the gradient's dark corner with tint 160.
        assert_eq!(img.pixel(10 + 330 + 1, 10 + 276 + 1)[2], 160);
        // The sixth slot is empty (white).
        assert_eq!(
            img.pixel(10 + 2 * 330 + 100, 10 + 276 + 100),
            [255, 255, 255]
        );
        assert!(contact_sheet(&p, &[], 3).is_err());
        assert!(contact_sheet(&p, &tiles, 0).is_err());
    }

    #[test]
    fn side_by_side_scales_panels_to_one_height() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("cmp.png");
        side_by_side(
            &p,
            &[gradient(320, 240, 10), gradient(160, 120, 200)],
            &["dim 512", "dim 32"],
        )
        .unwrap();
        assert_png_legible(&p, 10 + 330 + 330, 40 + 240 + 10);
        let img = RgbImage::load_png(&p).unwrap();
        assert_eq!(img.pixel(10 + 330 + 5, 40 + 5)[2], 200);
        let err = side_by_side(&p, &[gradient(4, 4, 0)], &[])
            .unwrap_err()
            .to_string();
        assert!(err.contains("1 panels but 0 labels"), "{err}");
    }
}
