//! The live phase-saliency trace of a PACT run: ∂S/∂φ (S = L2 norm of the predicted chunk)
//! over the frames of this trial, computed off the control loop about twice a second. For
//! ACT it says that the saliency is exactly zero (the model has no phase input).

use ratatui::layout::Rect;
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Chart, Dataset, GraphType, Paragraph};
use ratatui::Frame;

use crate::control::snapshot::PhaseSaliencyView;
use crate::ui::theme::{Role, Theme};

use super::panel::panel;

/// (frame, ∂S/∂φ) points and the chart bounds (y symmetric around 0 so the sign reads).
pub fn series(v: &PhaseSaliencyView) -> (Vec<(f64, f64)>, [f64; 2], [f64; 2]) {
    let pts: Vec<(f64, f64)> = v
        .points
        .iter()
        .map(|p| (p.frame as f64, p.gradient as f64))
        .collect();
    let x0 = pts.first().map_or(0.0, |p| p.0);
    let x1 = pts.last().map_or(1.0, |p| p.0).max(x0 + 1.0);
    let m = pts
        .iter()
        .map(|p| p.1.abs())
        .filter(|a| a.is_finite())
        .fold(0.0, f64::max);
    let m = if m > 0.0 { m * 1.1 } else { 1.0 };
    (pts, [x0, x1], [-m, m])
}

pub fn draw(f: &mut Frame, area: Rect, v: &PhaseSaliencyView, theme: &Theme) {
    let muted = theme.style(Role::Muted);
    let latest = v.points.last();
    let legend = match latest {
        Some(p) => Line::from(vec![
            Span::styled(format!(" {:+.2} ", p.gradient), theme.style(Role::TraceRaw)),
            Span::styled(
                format!("at frame {} (φ {:.2}) · {:.0} ms ", p.frame, p.phase, p.ms),
                muted,
            ),
        ])
        .right_aligned(),
        None => Line::from(""),
    };
    let block = panel("Phase saliency ∂S/∂φ", theme).title(legend);
    let message = if v.no_phase_input {
        Some((
            "ACT has no phase input: its phase saliency is exactly 0".to_string(),
            Role::Muted,
        ))
    } else if let Some(e) = &v.error {
        Some((format!("saliency worker: {e}"), Role::Warn))
    } else if v.points.len() < 2 {
        Some((
            "computing (every 0.5 s, off the control loop)…".to_string(),
            Role::Muted,
        ))
    } else {
        None
    };
    if let Some((text, role)) = message {
        f.render_widget(
            Paragraph::new(Line::styled(text, theme.style(role))).block(block),
            area,
        );
        return;
    }
    let (pts, xb, yb) = series(v);
    if area.height < 5 {
        // One line: the newest value and the trial's range.
        let lo = v
            .points
            .iter()
            .map(|p| p.gradient)
            .fold(f32::INFINITY, f32::min);
        let hi = v
            .points
            .iter()
            .map(|p| p.gradient)
            .fold(f32::NEG_INFINITY, f32::max);
        let text = Line::from(vec![
            Span::styled("range this trial ", muted),
            Span::styled(format!("{lo:+.2} … {hi:+.2}"), theme.style(Role::Text)),
            Span::styled(format!("  ({} samples)", v.points.len()), muted),
        ]);
        f.render_widget(Paragraph::new(text).block(block), area);
        return;
    }
    let zero = [(xb[0], 0.0), (xb[1], 0.0)];
    let datasets = vec![
        Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(theme.style(Role::Seam))
            .data(&zero),
        Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(theme.style(Role::TraceRaw))
            .data(&pts),
    ];
    let chart = Chart::new(datasets)
        .block(block)
        .x_axis(Axis::default().bounds(xb).style(muted).labels([
            Span::raw(format!("f{:.0}", xb[0])),
            Span::raw(format!("f{:.0}", xb[1])),
        ]))
        .y_axis(Axis::default().bounds(yb).style(muted).labels([
            Span::raw(format!("{:.0}", yb[0])),
            Span::raw(format!("{:+.0}", yb[1])),
        ]));
    f.render_widget(chart, area);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::snapshot::PhaseSaliencyPoint;

    #[test]
    fn bounds_are_symmetric_and_follow_the_frames() {
        let v = PhaseSaliencyView {
            points: vec![
                PhaseSaliencyPoint {
                    frame: 10,
                    phase: 0.1,
                    gradient: -2.0,
                    ms: 3.0,
                },
                PhaseSaliencyPoint {
                    frame: 25,
                    phase: 0.2,
                    gradient: 5.0,
                    ms: 3.0,
                },
            ],
            ..Default::default()
        };
        let (pts, xb, yb) = series(&v);
        assert_eq!(pts, vec![(10.0, -2.0), (25.0, 5.0)]);
        assert_eq!(xb, [10.0, 25.0]);
        assert!((yb[1] - 5.5).abs() < 1e-9 && yb[0] == -yb[1]);
        let (_, xb, yb) = series(&PhaseSaliencyView::default());
        assert_eq!((xb, yb), ([0.0, 1.0], [-1.0, 1.0]));
    }
}
