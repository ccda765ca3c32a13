//! Line plots with a legend and shaded x-intervals: phase-saliency curves over an episode
//! (sim stages shaded) and temporal-ensembling vs raw action traces.

use std::path::Path;

use plotters::prelude::*;

use super::raster::render;
use super::{font::FAMILY, palette, ReportError};

/// Figure size in pixels.
pub const LINE_SIZE: (u32, u32) = (1000, 560);

/// One named curve.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

impl Series {
    pub fn new(label: impl Into<String>, points: Vec<(f64, f64)>) -> Self {
        Series {
            label: label.into(),
            points,
        }
    }

    /// A curve sampled at x = 0, 1, 2, … (frame indices).
    pub fn from_values(label: impl Into<String>, ys: &[f32]) -> Self {
        Series::new(
            label,
            ys.iter()
                .enumerate()
                .map(|(i, y)| (i as f64, *y as f64))
                .collect(),
        )
    }
}

/// A shaded x-interval `[start, end]` with a label drawn at its top (a sim stage, an
/// operator's mark).
#[derive(Debug, Clone, PartialEq)]
pub struct Band {
    pub start: f64,
    pub end: f64,
    pub label: String,
}

impl Band {
    pub fn new(start: f64, end: f64, label: impl Into<String>) -> Self {
        Band {
            start,
            end,
            label: label.into(),
        }
    }
}

/// Draw `series` as lines over the shaded `bands` and write a PNG of [`LINE_SIZE`].
/// Non-finite points are skipped; at least one finite point is required.
pub fn line_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    shaded: &[Band],
) -> Result<(), ReportError> {
    let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let pts: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().filter(finite).copied())
        .collect();
    if pts.is_empty() {
        return Err(ReportError::input(path, "no finite points to plot"));
    }
    let (mut x0, mut x1) = min_max(
        pts.iter()
            .map(|p| p.0)
            .chain(shaded.iter().flat_map(|b| [b.start, b.end])),
    );
    let (mut y0, mut y1) = min_max(pts.iter().map(|p| p.1));
    pad(&mut x0, &mut x1, 0.0);
    pad(&mut y0, &mut y1, 0.06);
    let (w, h) = LINE_SIZE;
    let img = render(path, w, h, |root| {
        let err = |e: &dyn std::fmt::Display| ReportError::draw(path, e);
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FAMILY, 26).into_font())
            .margin(14)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(&e))?;
        // Bands first, so grid lines and curves sit on top of them.
        for (i, b) in shaded.iter().enumerate() {
            let (a, z) = (b.start.min(b.end).max(x0), b.start.max(b.end).min(x1));
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(a, y0), (z, y1)],
                    palette::shade(i).filled(),
                )))
                .map_err(|e| err(&e))?;
            let label_y = y1 - (y1 - y0) * 0.035;
            chart
                .draw_series(std::iter::once(Text::new(
                    b.label.clone(),
                    (a + (z - a) * 0.02, label_y),
                    (FAMILY, 15).into_font().color(&RGBColor(90, 90, 90)),
                )))
                .map_err(|e| err(&e))?;
        }
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .axis_desc_style((FAMILY, 18))
            .label_style((FAMILY, 15))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(210, 210, 210))
            .draw()
            .map_err(|e| err(&e))?;
        for (i, s) in series.iter().enumerate() {
            let colour = palette::series(i);
            let style = ShapeStyle::from(&colour).stroke_width(2);
            chart
                .draw_series(LineSeries::new(
                    s.points.iter().filter(finite).copied(),
                    style,
                ))
                .map_err(|e| err(&e))?
                .label(s.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 22, y)], colour.stroke_width(3))
                });
        }
        if series.iter().any(|s| !s.label.is_empty()) {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(160, 160, 160))
                .label_font((FAMILY, 16))
                .draw()
                .map_err(|e| err(&e))?;
        }
        Ok(())
    })?;
    img.save_png(path)
}

/// (min, max) of an iterator of finite values; (0, 1) when empty.
pub(crate) fn min_max(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        (0.0, 1.0)
    } else {
        (lo, hi)
    }
}

/// Widen [lo, hi] by `frac` of its span on each side; a zero span becomes ±0.5 (or ±|v|/2).
pub(crate) fn pad(lo: &mut f64, hi: &mut f64, frac: f64) {
    let span = *hi - *lo;
    if span <= f64::EPSILON * lo.abs().max(1.0) {
        let d = (lo.abs() * 0.5).max(0.5);
        *lo -= d;
        *hi += d;
    } else {
        *lo -= span * frac;
        *hi += span * frac;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::testutil::{assert_png_legible, count_near};

    #[test]
    fn line_plot_draws_series_bands_and_legend() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("phase.png");
        let curve: Vec<f32> = (0..300)
            .map(|i| ((i as f32) / 30.0).sin().abs() * (i as f32 / 300.0))
            .collect();
        let raw = Series::from_values("raw", &curve);
        let te = Series::new(
            "TE",
            (0..300)
                .map(|i| (i as f64, 0.3 + 0.1 * (i as f64 / 40.0).cos()))
                .collect(),
        );
        let bands = [
            Band::new(0.0, 80.0, "reach"),
            Band::new(80.0, 200.0, "scoop"),
            Band::new(200.0, 299.0, "serve"),
        ];
        line_plot(
            &p,
            "Phase saliency, episode 3",
            "frame",
            "|d chunk / d phase|",
            &[raw, te],
            &bands,
        )
        .unwrap();
        assert_png_legible(&p, LINE_SIZE.0, LINE_SIZE.1);
        // The first series colour and the first band shade are both on the picture.
        let c = palette::series(0);
        assert!(count_near(&p, [c.0, c.1, c.2]) > 300);
        let s = palette::shade(0);
        assert!(crate::report::testutil::count_near(&p, [s.0, s.1, s.2]) > 10_000);
    }

    #[test]
    fn line_plot_rejects_empty_input_with_the_file_name() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("empty.png");
        let err = line_plot(
            &p,
            "t",
            "x",
            "y",
            &[Series::new("nan", vec![(0.0, f64::NAN)])],
            &[],
        )
        .unwrap_err();
        assert!(err.to_string().contains("empty.png"), "{err}");
        assert!(!p.exists());
    }

    #[test]
    fn flat_ranges_are_widened() {
        let (mut a, mut b) = (3.0, 3.0);
        pad(&mut a, &mut b, 0.1);
        assert!(a < 3.0 && b > 3.0);
        assert_eq!(min_max([f64::NAN, 2.0, -1.0].into_iter()), (-1.0, 2.0));
    }
}
