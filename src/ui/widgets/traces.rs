//! Action traces for one joint, or for all six on demand: the raw policy action, the executed
//! (TE-smoothed or chunk) action and the measured position over the last seconds, with chunk
//! seams as dotted vertical marks and the joint's unit on the y axis. Each series is its own
//! canvas layer and a later layer replaces an earlier one's cells, so the executed action is
//! drawn last: with TE on it tracks the measured position closely and would vanish under it.
//! Where the panel is wide enough the legend also gives each series' newest value.

use std::collections::VecDeque;

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Chart, Dataset, GraphType};
use ratatui::Frame;

use crate::control::snapshot::TraceSample;
use crate::robot::{JOINT_NAMES, NUM_JOINTS};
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

/// The unit of a joint's values: degrees, or percent open for the gripper.
pub fn unit(joint: usize) -> &'static str {
    if joint == NUM_JOINTS - 1 {
        "%"
    } else {
        "°"
    }
}

/// The traces of `joint`, or of all six joints when `all` (the selected one highlighted).
pub fn draw(
    f: &mut Frame,
    area: Rect,
    samples: &VecDeque<TraceSample>,
    joint: usize,
    all: bool,
    theme: &Theme,
) {
    if all {
        draw_all(f, area, samples, joint, theme);
    } else {
        draw_one(f, area, samples, joint, None, theme);
    }
}

/// The colour key of the series.
fn legend_line<'a>(theme: &Theme) -> Line<'a> {
    Line::from(vec![
        Span::styled(" raw policy ", theme.style(Role::TraceRaw)),
        Span::styled("executed (TE/chunk) ", theme.style(Role::TraceSmoothed)),
        Span::styled("measured ", theme.style(Role::TraceMeasured)),
        Span::styled("┆ chunk seam ", theme.style(Role::Seam)),
    ])
}

/// Six small charts: three columns where the area is wide, else two.
fn draw_all(
    f: &mut Frame,
    area: Rect,
    samples: &VecDeque<TraceSample>,
    selected: usize,
    theme: &Theme,
) {
    let cols = if area.width >= 100 { 3 } else { 2 };
    let rows = NUM_JOINTS.div_ceil(cols);
    if area.height < 1 + 6 * rows as u16 {
        // too short for six charts: every joint's newest values
        draw_values(f, area, samples, selected, theme);
        return;
    }
    let [key, grid] = Layout::vertical([Constraint::Length(1), Constraint::Min(0)]).areas(area);
    f.render_widget(
        ratatui::widgets::Paragraph::new(legend_line(theme)).right_aligned(),
        key,
    );
    let row_areas = Layout::vertical(vec![Constraint::Ratio(1, rows as u32); rows]).split(grid);
    for (r, row) in row_areas.iter().enumerate() {
        let cells = Layout::horizontal(vec![Constraint::Ratio(1, cols as u32); cols]).split(*row);
        for (c, cell) in cells.iter().enumerate() {
            let j = r * cols + c;
            if j < NUM_JOINTS {
                draw_one(f, *cell, samples, j, Some(j == selected), theme);
            }
        }
    }
}

/// A row per joint with the newest raw, executed and measured values (the selected joint
/// highlighted).
fn draw_values(
    f: &mut Frame,
    area: Rect,
    samples: &VecDeque<TraceSample>,
    selected: usize,
    theme: &Theme,
) {
    let last = samples.back();
    let v = |x: Option<f32>, j: usize| {
        x.map(|v| format!("{v:>6.1}{}", unit(j)))
            .unwrap_or_else(|| format!("{:>7}", "—"))
    };
    let mut lines = vec![Line::from(vec![
        Span::styled(format!("{:<13}", "newest"), theme.style(Role::Muted)),
        Span::styled(format!("{:>8}", "raw"), theme.style(Role::TraceRaw)),
        Span::styled(format!("{:>8}", "exec"), theme.style(Role::TraceSmoothed)),
        Span::styled(format!("{:>8}", "meas"), theme.style(Role::TraceMeasured)),
    ])];
    for (j, name) in JOINT_NAMES.iter().enumerate() {
        let role = if j == selected {
            Role::Focus
        } else {
            Role::Text
        };
        lines.push(Line::from(vec![
            Span::styled(format!("{name:<13}"), theme.style(role)),
            Span::styled(
                format!(" {}", v(last.and_then(|l| l.raw.map(|r| r[j])), j)),
                theme.style(Role::TraceRaw),
            ),
            Span::styled(
                format!(" {}", v(last.and_then(|l| l.smoothed.map(|r| r[j])), j)),
                theme.style(Role::TraceSmoothed),
            ),
            Span::styled(
                format!(" {}", v(last.map(|l| l.measured[j]), j)),
                theme.style(Role::TraceMeasured),
            ),
        ]));
    }
    f.render_widget(
        ratatui::widgets::Paragraph::new(lines).block(panel("Traces: all joints", theme)),
        area,
    );
}

/// One joint's chart with its legend, or as one of six (`among_six`: no legend of its own;
/// `Some(true)` for the selected joint, whose border is highlighted).
fn draw_one(
    f: &mut Frame,
    area: Rect,
    samples: &VecDeque<TraceSample>,
    joint: usize,
    among_six: Option<bool>,
    theme: &Theme,
) {
    let s = series(samples, joint);
    let name = JOINT_NAMES.get(joint).copied().unwrap_or("?");
    let u = unit(joint);
    let narrow = area.width < 70 || among_six.is_some();
    let title = if narrow {
        name.to_string()
    } else {
        format!("Traces: {name} ({u})")
    };
    let last = samples.back();
    let newest = (
        last.and_then(|l| l.raw.map(|r| r[joint])),
        last.and_then(|l| l.smoothed.map(|r| r[joint])),
        last.map(|l| l.measured[joint]),
    );
    let v = |x: Option<f32>| {
        x.map(|v| format!("{v:.1}{u}"))
            .unwrap_or_else(|| "—".into())
    };
    let (raw, exec, meas, seam) = if area.width >= 110 && among_six.is_none() {
        (
            format!(" raw policy {} ", v(newest.0)),
            format!("executed (TE/chunk) {} ", v(newest.1)),
            format!("measured {} ", v(newest.2)),
            "┆ chunk seam ",
        )
    } else if narrow {
        (" raw ".into(), "exec ".into(), "meas ".into(), "┆ ")
    } else {
        (
            " raw policy ".into(),
            "executed (TE/chunk) ".into(),
            "measured ".into(),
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
    let mut block = panel(&title, theme);
    match among_six {
        None => block = block.title(legend),
        Some(true) => block = block.border_style(theme.style(Role::Focus)),
        Some(false) => {}
    }
    if area.height < 6 {
        // too short for a chart: the newest values as text
        let text = Line::from(vec![
            Span::styled(format!("raw {} ", v(newest.0)), theme.style(Role::TraceRaw)),
            Span::styled(
                format!("exec {} ", v(newest.1)),
                theme.style(Role::TraceSmoothed),
            ),
            Span::styled(
                format!("meas {}", v(newest.2)),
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
            .style(theme.style(Role::TraceMeasured))
            .data(&s.measured),
        // Last: on top of the measured position it follows.
        Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(theme.style(Role::TraceSmoothed))
            .data(&s.smoothed),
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
        .y_axis(Axis::default().bounds(s.y_bounds).style(muted).labels([
            Span::raw(format!("{y0:.0}{u}")),
            Span::raw(format!("{y1:.0}{u}")),
        ]));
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
