//! Saliency heatmaps: a per-pixel saliency map blended over its camera frame in the inferno
//! colour map, with a title and a colour bar.

use std::path::Path;

use plotters::prelude::*;

use super::raster::{render, RgbImage};
use super::{font::FAMILY, palette, ReportError};

/// Saliency values above this quantile are shown at full colour, so one hot pixel does not
/// wash out the rest of the map.
pub const CLIP_QUANTILE: f32 = 0.995;

/// Normalise saliency to [0, 1]: min → 0, the [`CLIP_QUANTILE`] value → 1 (clamped above).
/// Non-finite values count as the minimum. A constant map is all zeros.
pub fn normalise(saliency: &[f32]) -> Vec<f32> {
    let mut finite: Vec<f32> = saliency.iter().copied().filter(|v| v.is_finite()).collect();
    if finite.is_empty() {
        return vec![0.0; saliency.len()];
    }
    finite.sort_by(|a, b| a.total_cmp(b));
    let lo = finite[0];
    let q = ((finite.len() - 1) as f32 * CLIP_QUANTILE).round() as usize;
    let hi = finite[q.min(finite.len() - 1)];
    let hi = if hi > lo {
        hi
    } else {
        finite[finite.len() - 1]
    };
    if hi <= lo {
        return vec![0.0; saliency.len()];
    }
    saliency
        .iter()
        .map(|v| {
            if v.is_finite() {
                ((v - lo) / (hi - lo)).clamp(0.0, 1.0)
            } else {
                0.0
            }
        })
        .collect()
}

/// The frame with the heatmap blended in (alpha grows with saliency, so quiet regions keep
/// the picture visible). `frame_rgb` is `w*h*3` bytes, `saliency` is `w*h` values.
pub fn overlay_image(frame_rgb: &[u8], w: u32, h: u32, saliency: &[f32]) -> Option<RgbImage> {
    let n = w as usize * h as usize;
    if frame_rgb.len() != n * 3 || saliency.len() != n || n == 0 {
        return None;
    }
    let t = normalise(saliency);
    let mut out = Vec::with_capacity(n * 3);
    for (i, s) in t.iter().enumerate() {
        let c = palette::heat(*s);
        let a = 0.25 + 0.6 * s;
        for k in 0..3 {
            let f = frame_rgb[i * 3 + k] as f32;
            out.push((f * (1.0 - a) + c[k] as f32 * a).round() as u8);
        }
    }
    RgbImage::from_raw(w, h, out)
}

/// Write a PNG: `title` on top, the frame with its saliency heatmap (scaled up to about
/// 640 px wide for small sim frames), and a colour bar labelled 0 (low) to 1 (high).
pub fn heatmap_overlay(
    path: &Path,
    frame_rgb: &[u8],
    w: u32,
    h: u32,
    saliency: &[f32],
    title: &str,
) -> Result<(), ReportError> {
    let overlay = overlay_image(frame_rgb, w, h, saliency).ok_or_else(|| {
        ReportError::input(
            path,
            format!(
                "a {w}x{h} frame needs {} RGB bytes and {} saliency values, got {} and {}",
                w as usize * h as usize * 3,
                w as usize * h as usize,
                frame_rgb.len(),
                saliency.len()
            ),
        )
    })?;
    let shown = overlay.fitted(640, 480);
    let (top, left, bar_w) = (56u32, 16u32, 110u32);
    let cw = left + shown.width + bar_w;
    let ch = top + shown.height + 16;
    let mut canvas = render(path, cw, ch, |root| {
        let err = |e: &dyn std::fmt::Display| ReportError::draw(path, e);
        root.draw(&Text::new(
            title.to_string(),
            (left as i32, 14),
            (FAMILY, 22).into_font(),
        ))
        .map_err(|e| err(&e))?;
        // The bar: 28 px of colour, then its tick labels.
        let bar_left = left + shown.width + 18;
        let bar_area = root.margin(top, 16, bar_left, cw.saturating_sub(bar_left + 28 + 44));
        let mut bar = ChartBuilder::on(&bar_area)
            .y_label_area_size(0)
            .right_y_label_area_size(40)
            .build_cartesian_2d(0.0..1.0, 0.0..1.0)
            .map_err(|e| err(&e))?;
        bar.configure_mesh()
            .disable_x_mesh()
            .disable_y_mesh()
            .disable_x_axis()
            .y_labels(6)
            .label_style((FAMILY, 14))
            .draw()
            .map_err(|e| err(&e))?;
        let steps = 128;
        bar.draw_series((0..steps).map(|i| {
            let (a, b) = (i as f64 / steps as f64, (i + 1) as f64 / steps as f64);
            let c = palette::heat(((a + b) / 2.0) as f32);
            Rectangle::new([(0.0, a), (1.0, b)], RGBColor(c[0], c[1], c[2]).filled())
        }))
        .map_err(|e| err(&e))?;
        bar.draw_series(std::iter::once(Rectangle::new(
            [(0.0, 0.0), (1.0, 1.0)],
            BLACK.stroke_width(1),
        )))
        .map_err(|e| err(&e))?;
        root.draw(&Text::new(
            "saliency",
            (bar_left as i32 - 6, top as i32 - 22),
            (FAMILY, 14).into_font(),
        ))
        .map_err(|e| err(&e))?;
        Ok(())
    })?;
    canvas.blit(&shown, left, top);
    canvas.save_png(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::testutil::{assert_png_legible, count_near};

    fn scene(w: u32, h: u32) -> (Vec<u8>, Vec<f32>) {
        let mut rgb = Vec::new();
        let mut sal = Vec::new();
        for y in 0..h {
            for x in 0..w {
                rgb.extend_from_slice(&[(x * 2) as u8, (y * 2) as u8, 120]);
                // A hot blob at (30, 20).
                let d2 = (x as f32 - 30.0).powi(2) + (y as f32 - 20.0).powi(2);
                sal.push((-d2 / 40.0).exp());
            }
        }
        (rgb, sal)
    }

    #[test]
    fn heatmap_png_has_the_overlay_and_the_colour_bar() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sal.png");
        let (rgb, sal) = scene(128, 96);
        heatmap_overlay(&p, &rgb, 128, 96, &sal, "frame 120, camera top").unwrap();
        // 128x96 is shown at 640x480.
        assert_png_legible(&p, 16 + 640 + 110, 56 + 480 + 16);
        // The brightest colour of the map is on the picture (blob centre and colour bar top).
        assert!(count_near(&p, [252, 255, 164]) > 50);
        let img = RgbImage::load_png(&p).unwrap();
        // Blob at (30, 20) in frame pixels → ×5 on the canvas; far corner keeps the frame's tint.
        let hot = img.pixel(16 + 30 * 5, 56 + 20 * 5);
        let cold = img.pixel(16 + 120 * 5, 56 + 90 * 5);
        assert!(hot[0] > 200 && hot[1] > 200, "{hot:?}");
        assert!(cold[0] < 200, "{cold:?}");
    }

    #[test]
    fn mismatched_sizes_are_rejected_with_the_counts() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.png");
        let err = heatmap_overlay(&p, &[0; 12], 2, 2, &[0.0; 3], "t")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("12 RGB bytes and 4 saliency values, got 12 and 3"),
            "{err}"
        );
    }

    #[test]
    fn normalisation_clips_outliers_and_handles_flat_maps() {
        let mut v: Vec<f32> = (0..1000).map(|i| i as f32 / 1000.0).collect();
        v[999] = 1e6;
        let n = normalise(&v);
        assert_eq!(n[0], 0.0);
        assert_eq!(n[999], 1.0);
        assert!((n[500] - 0.5).abs() < 0.01, "{}", n[500]);
        assert_eq!(normalise(&[2.0, 2.0, f32::NAN]), vec![0.0; 3]);
    }
}
