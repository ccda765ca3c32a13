//! Autonomous run: the loaded policy and its effective execution settings (TE or chunked,
//! queue depth, inference time against the period), trial tallies, phase clock, the joints
//! with their health, traces (one joint or all six), the live phase-saliency trace and the
//! cameras where there is room.

use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::text::{Line, Span};
use ratatui::widgets::Paragraph;
use ratatui::Frame;

use crate::control::snapshot::Snapshot;
use crate::ui::app::App;
use crate::ui::theme::{Role, Theme};
use crate::ui::widgets::{
    counters, joint_table, panel::panel, paths, phase_clock, phase_saliency, traces,
};

/// Lines describing the loaded policy (or how to load one).
pub fn policy_lines<'a>(snap: &Snapshot, theme: &Theme) -> Vec<Line<'a>> {
    let m = theme.style(Role::Muted);
    let t = theme.style(Role::Text);
    let Some(p) = &snap.policy else {
        return vec![Line::styled(
            "no policy loaded: pick a checkpoint on the Models screen (5)",
            theme.style(Role::Warn),
        )];
    };
    let exec = if p.temporal_ensemble {
        Span::styled(
            format!(
                "TE on (coeff {})",
                p.te_coeff
                    .map(|c| format!("{c}"))
                    .unwrap_or_else(|| "—".into())
            ),
            theme.style(Role::JointOk),
        )
    } else {
        Span::styled(
            format!("chunked, {} steps per inference", p.n_action_steps),
            theme.style(Role::Warn),
        )
    };
    let period = if snap.stats.nominal_hz > 0.0 {
        1000.0 / snap.stats.nominal_hz
    } else {
        0.0
    };
    let inf = match (snap.stats.inference_p50_ms, snap.stats.inference_p99_ms) {
        (Some(a), Some(b)) => format!("{a:.1}/{b:.1} ms, period {period:.1}"),
        _ => "no inference yet".to_string(),
    };
    vec![
        Line::from(vec![
            Span::styled(p.name.clone(), theme.style(Role::Title)),
            Span::styled(format!("  {} d={}", p.arch.to_uppercase(), p.dim), t),
        ]),
        Line::from(vec![Span::styled("execution ", m), exec]),
        Line::from(vec![
            Span::styled("chunk ", m),
            Span::styled(p.chunk_size.to_string(), t),
            Span::styled("  queue ", m),
            Span::styled(p.queue_depth.to_string(), t),
            Span::styled("  overruns ", m),
            Span::styled(
                snap.stats.inference_overruns.to_string(),
                theme.style(if snap.stats.inference_overruns > 0 {
                    Role::Warn
                } else {
                    Role::Text
                }),
            ),
        ]),
        Line::from(vec![
            Span::styled("inference p50/p99 ", m),
            Span::styled(inf, t),
        ]),
    ]
}

pub fn draw(f: &mut Frame, area: Rect, app: &App, theme: &Theme) {
    let snap = &app.snapshot;
    let rich = super::is_rich(area);
    let [top, phase, rest] = Layout::vertical([
        Constraint::Length(6),
        Constraint::Length(if rich { 5 } else { 4 }),
        Constraint::Min(0),
    ])
    .areas(area);
    let [pol, count] =
        Layout::horizontal([Constraint::Percentage(55), Constraint::Percentage(45)]).areas(top);
    f.render_widget(
        Paragraph::new(policy_lines(snap, theme)).block(panel("Policy", theme)),
        pol,
    );
    counters::draw_captioned(
        f,
        count,
        &snap.episode,
        counters::recording_live(snap),
        paths::trials_line(app, theme),
        theme,
    );
    phase_clock::draw(f, phase, &snap.phase, snap.stats.nominal_hz, theme);
    if rest.height < 4 {
        return;
    }
    // Below the rich size the live phase-saliency strip spans the width under the rest.
    let rest = match &snap.phase_saliency {
        Some(v) if !rich && rest.height >= 12 => {
            let [r, s] = Layout::vertical([Constraint::Min(9), Constraint::Length(3)]).areas(rest);
            phase_saliency::draw(f, s, v, theme);
            r
        }
        _ => rest,
    };
    // Joints (position, range, temperature, load) beside the traces; the cameras under the
    // joints when there is room.
    let side_w = if rich {
        rest.width * 42 / 100
    } else {
        44.min(rest.width / 2)
    };
    let [tr, side] =
        Layout::horizontal([Constraint::Min(0), Constraint::Length(side_w)]).areas(rest);
    let joints_h = 9.min(side.height);
    let [joints, cams] =
        Layout::vertical([Constraint::Length(joints_h), Constraint::Min(0)]).areas(side);
    joint_table::draw(
        f,
        joints,
        &snap.joints,
        app.selected_joint,
        side.width < 90,
        theme,
    );
    let cams = (cams.height >= 6).then_some(cams);
    // The live phase-saliency trace under the action traces, when a worker runs.
    let tr = match &snap.phase_saliency {
        Some(v) if rich && tr.height >= 14 => {
            let [t, s] = Layout::vertical([Constraint::Min(6), Constraint::Length(8)]).areas(tr);
            phase_saliency::draw(f, s, v, theme);
            t
        }
        _ => tr,
    };
    traces::draw(
        f,
        tr,
        &snap.traces,
        app.selected_joint,
        app.all_joints,
        theme,
    );
    if let Some(cams) = cams {
        super::draw_cameras(f, cams, app, theme);
    }
}
