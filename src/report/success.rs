//! Success rate vs model dim for one task: a line per architecture (ACT, ACT+TE, PACT,
//! PACT+TE) on a log2 dim axis, with Wilson 95 % error bars.

use std::path::Path;

use plotters::prelude::*;

use super::raster::render;
use super::table::{task_title, TableCell, VARIANTS};
use super::{font::FAMILY, palette, ReportError};

/// Figure size in pixels.
pub const SUCCESS_SIZE: (u32, u32) = (900, 600);

/// Plot the cells of `task` (others are ignored) and write a PNG of [`SUCCESS_SIZE`]. The x
/// axis is log2(dim) spanning at least 32..512; the four variants are nudged sideways a little
/// so their error bars do not hide each other.
pub fn success_vs_dim(path: &Path, task: &str, cells: &[TableCell]) -> Result<(), ReportError> {
    let mine: Vec<&TableCell> = cells
        .iter()
        .filter(|c| c.task == task && c.trials > 0 && c.dim > 0)
        .collect();
    if mine.is_empty() {
        return Err(ReportError::input(
            path,
            format!("no evaluated cells for task `{task}`"),
        ));
    }
    let lg = |d: usize| (d as f64).log2();
    let lo = mine
        .iter()
        .map(|c| lg(c.dim))
        .fold(5.0_f64, f64::min)
        .floor();
    let hi = mine
        .iter()
        .map(|c| lg(c.dim))
        .fold(9.0_f64, f64::max)
        .ceil();
    let (x0, x1) = (lo - 0.4, hi + 0.4);
    let (w, h) = SUCCESS_SIZE;
    let title = format!(
        "{}: success vs model dim (Wilson 95 % CI)",
        task_title(task)
    );
    let img = render(path, w, h, |root| {
        let err = |e: &dyn std::fmt::Display| ReportError::draw(path, e);
        let mut chart = ChartBuilder::on(root)
            .caption(&title, (FAMILY, 24).into_font())
            .margin(14)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, 0.0..104.0)
            .map_err(|e| err(&e))?;
        // Ticks every 0.1 in log2 units; only the integers (the powers of two) are labelled.
        let n_ticks = ((x1 - x0) * 10.0).round() as usize + 1;
        chart
            .configure_mesh()
            .x_desc("embedding dim (log2 scale)")
            .y_desc("success %")
            .axis_desc_style((FAMILY, 18))
            .label_style((FAMILY, 16))
            .x_labels(n_ticks)
            .x_label_formatter(&|x| {
                let r = x.round();
                if (x - r).abs() < 1e-6 {
                    format!("{}", 2f64.powf(r) as u64)
                } else {
                    String::new()
                }
            })
            .disable_x_mesh()
            .y_labels(11)
            .y_label_formatter(&|y| format!("{y:.0}"))
            .light_line_style(TRANSPARENT)
            .bold_line_style(RGBColor(215, 215, 215))
            .draw()
            .map_err(|e| err(&e))?;
        for (i, (arch, te)) in VARIANTS.iter().enumerate() {
            let mut pts: Vec<&TableCell> = mine
                .iter()
                .copied()
                .filter(|c| c.arch == *arch && c.te == *te)
                .collect();
            if pts.is_empty() {
                continue;
            }
            pts.sort_by_key(|c| c.dim);
            let nudge = (i as f64 - 1.5) * 0.06;
            let colour = palette::series(i);
            let dashed = !*te;
            let xy: Vec<(f64, f64)> = pts
                .iter()
                .map(|c| (lg(c.dim) + nudge, c.rate * 100.0))
                .collect();
            let line_style = colour.stroke_width(if dashed { 2 } else { 3 });
            let anno = if dashed {
                chart
                    .draw_series(DashedLineSeries::new(xy.clone(), 8, 5, line_style))
                    .map_err(|e| err(&e))?
            } else {
                chart
                    .draw_series(LineSeries::new(xy.clone(), line_style))
                    .map_err(|e| err(&e))?
            };
            // Legend swatch: dashed for the raw variants, solid for TE, like the lines.
            let gap = if dashed { 5 } else { 0 };
            anno.label(arch.label(*te)).legend(move |(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(0, 0), (10, 0)], colour.stroke_width(3))
                    + PathElement::new(vec![(10 + gap, 0), (26, 0)], colour.stroke_width(3))
            });
            // Error bars: a vertical segment with caps, then the marker.
            let cap = 0.035;
            for (c, (x, _)) in pts.iter().zip(&xy) {
                let (l, u) = (c.ci95[0] * 100.0, c.ci95[1] * 100.0);
                chart
                    .draw_series([
                        PathElement::new(vec![(*x, l), (*x, u)], colour.stroke_width(2)),
                        PathElement::new(vec![(x - cap, l), (x + cap, l)], colour.stroke_width(2)),
                        PathElement::new(vec![(x - cap, u), (x + cap, u)], colour.stroke_width(2)),
                    ])
                    .map_err(|e| err(&e))?;
            }
            chart
                .draw_series(xy.iter().map(|p| Circle::new(*p, 5, colour.filled())))
                .map_err(|e| err(&e))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.9))
            .border_style(RGBColor(160, 160, 160))
            .label_font((FAMILY, 16))
            .draw()
            .map_err(|e| err(&e))?;
        Ok(())
    })?;
    img.save_png(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::table::Arch;
    use crate::report::testutil::{assert_png_legible, count_near};

    #[test]
    fn success_plot_has_all_four_variants_with_error_bars() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("success_feeding.png");
        let mut cells = Vec::new();
        for (k, dim) in [32usize, 64, 128, 256, 512].into_iter().enumerate() {
            for (j, (arch, te)) in VARIANTS.into_iter().enumerate() {
                let s = (10 + 8 * k + 5 * j).min(50);
                cells.push(TableCell::new("feeding", arch, dim, te, 50, s, 2000, 1));
            }
        }
        // A cell of another task must not disturb the plot.
        cells.push(TableCell::new(
            "wiping",
            Arch::Act,
            1024,
            false,
            50,
            50,
            2000,
            1,
        ));
        success_vs_dim(&p, "feeding", &cells).unwrap();
        assert_png_legible(&p, SUCCESS_SIZE.0, SUCCESS_SIZE.1);
        for i in 0..4 {
            let c = palette::series(i);
            assert!(count_near(&p, [c.0, c.1, c.2]) > 200, "variant {i} missing");
        }
    }

    #[test]
    fn a_task_without_cells_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.png");
        let err = success_vs_dim(&p, "wiping", &[]).unwrap_err().to_string();
        assert!(err.contains("wiping") && err.contains("s.png"), "{err}");
    }
}
