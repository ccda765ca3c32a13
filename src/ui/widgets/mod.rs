//! Reusable drawing pieces. Each takes immutable data, a [`Theme`](super::theme::Theme) and an
//! area, and draws into the frame; none of them holds state.

pub mod camera_view;
pub mod counters;
pub mod event_log;
pub mod footer;
pub mod joint_table;
pub mod panel;
pub mod paths;
pub mod phase_clock;
pub mod phase_saliency;
pub mod status_line;
pub mod text;
pub mod traces;
