//! Action traces for one joint: the raw policy action, the executed (TE-smoothed or chunk)
//! action and the measured position over the last seconds, with chunk seams as dotted
//! vertical marks.

use std::collections::VecDeque;

use ratatui::layout::Rect;
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Chart, Dataset, GraphType};
use ratatui::Frame;

use crate::control::snapshot::TraceSample;
use crate::robot::JOINT_NAMES;
use crate::ui::theme::{Role, Theme};

use super::panel::panel;

/// The series of one joint, ready to plot.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct TraceSeries {
    pub raw: Vec<(f64, f64)>,
    pub smoothed: Vec<(f64, f64)>,
    pub measured: Vec<(f64, f64)>,
    pub seams: Vec<f64>,
    pub x_bounds: [f64; 2],
    pub y_bounds: [f64; 2],
}

/// Extract the joint's series; x is seconds relative to the newest sample (≤ 0).
pub fn series(samples: &VecDeque<TraceSample>, joint: usize) -> TraceSeries {
    let mut s = TraceSeries::default();
    let Some(last) = samples.back() else {
        s.x_bounds = [-1.0, 0.0];
        s.y_bounds = [-1.0, 1.0];
        return s;
    };
    let t0 = last.t;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut push = |v: &mut Vec<(f64, f64)>, x: f64, y: f32| {
        let y = y as f64;
        lo = lo.min(y);
        hi = hi.max(y);
        v.push((x, y));
    };
    for smp in samples {
        let x = smp.t - t0;
        if let Some(r) = smp.raw {
            push(&mut s.raw, x, r[joint]);
        }
        if let Some(r) = smp.smoothed {
            push(&mut s.smoothed, x, r[joint]);
        }
        push(&mut s.measured, x, smp.measured[joint]);
        if smp.seam {
            s.seams.push(x);
        }
    }
    let first = samples.front().map(|f| f.t - t0).unwrap_or(-1.0);
    s.x_bounds = [first.min(-0.1), 0.0];
    let pad = ((hi - lo) * 0.1).max(1.0);
    s.y_bounds = [lo - pad, hi + pad];
    s
}

pub fn draw(
    f: &mut Frame,
    area: Rect,
    samples: &VecDeque<TraceSample>,
    joint: usize,
    theme: &Theme,
) {
    let s = series(samples, joint);
    let name = JOINT_NAMES.get(joint).copied().unwrap_or("?");
    let narrow = area.width < 70;
    let title = if narrow {
        name.to_string()
    } else {
        format!("Traces: {name}")
    };
    let (raw, exec, meas, seam) = if narrow {
        (" raw ", "exec ", "meas ", "┆ ")
    } else {
        (
            " raw policy ",
            "executed (TE/chunk) ",
            "measured ",
            "┆ chunk seam ",
        )
    };
    let legend = Line::from(vec![
        Span::styled(raw, theme.style(Role::TraceRaw)),
        Span::styled(exec, theme.style(Role::TraceSmoothed)),
        Span::styled(meas, theme.style(Role::TraceMeasured)),
        Span::styled(seam, theme.style(Role::Seam)),
    ])
    .right_aligned();
    let block = panel(&title, theme).title(legend);
    if area.height < 6 {
        // too short for a chart: the newest values as text
        let last = samples.back();
        let v = |x: Option<f32>| x.map(|v| format!("{v:.1}")).unwrap_or_else(|| "—".into());
        let text = Line::from(vec![
            Span::styled(
                format!("raw {} ", v(last.and_then(|l| l.raw.map(|r| r[joint])))),
                theme.style(Role::TraceRaw),
            ),
            Span::styled(
                format!(
                    "exec {} ",
                    v(last.and_then(|l| l.smoothed.map(|r| r[joint])))
                ),
                theme.style(Role::TraceSmoothed),
            ),
            Span::styled(
                format!("meas {}", v(last.map(|l| l.measured[joint]))),
                theme.style(Role::TraceMeasured),
            ),
        ]);
        f.render_widget(ratatui::widgets::Paragraph::new(text).block(block), area);
        return;
    }
    let seam_pts: Vec<(f64, f64)> = s
        .seams
        .iter()
        .flat_map(|x| {
            let [lo, hi] = s.y_bounds;
            (0..=12).map(move |k| (*x, lo + (hi - lo) * k as f64 / 12.0))
        })
        .collect();
    let datasets = vec![
        Dataset::default()
            .marker(Marker::Dot)
            .graph_type(GraphType::Scatter)
            .style(theme.style(Role::Seam))
            .data(&seam_pts),
        Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(theme.style(Role::TraceRaw))
            .data(&s.raw),
        Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(theme.style(Role::TraceSmoothed))
            .data(&s.smoothed),
        Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(theme.style(Role::TraceMeasured))
            .data(&s.measured),
    ];
    let [x0, x1] = s.x_bounds;
    let [y0, y1] = s.y_bounds;
    let muted = theme.style(Role::Muted);
    let chart = Chart::new(datasets)
        .block(block)
        .x_axis(Axis::default().bounds(s.x_bounds).style(muted).labels([
            Span::raw(format!("{x0:.1}s")),
            Span::raw(format!("{x1:.0}s")),
        ]))
        .y_axis(
            Axis::default()
                .bounds(s.y_bounds)
                .style(muted)
                .labels([Span::raw(format!("{y0:.0}")), Span::raw(format!("{y1:.0}"))]),
        );
    f.render_widget(chart, area);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_is_relative_to_newest_and_marks_seams() {
        let mut q = VecDeque::new();
        for k in 0..4 {
            q.push_back(TraceSample {
                t: 10.0 + k as f64 * 0.5,
                raw: if k == 0 { None } else { Some([k as f32; 6]) },
                smoothed: Some([1.0; 6]),
                measured: [2.0; 6],
                seam: k == 2,
            });
        }
        let s = series(&q, 3);
        assert_eq!(s.raw.len(), 3);
        assert_eq!(s.measured.first(), Some(&(-1.5, 2.0)));
        assert_eq!(s.seams, vec![-0.5]);
        assert_eq!(s.x_bounds, [-1.5, 0.0]);
        assert!(s.y_bounds[0] < 1.0 && s.y_bounds[1] > 3.0);
    }
}
