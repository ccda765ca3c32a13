//! Drawing cost of the console: the dashboard (joints, phase clock, traces, two camera
//! previews, counters, events) at 200×60 and 160×48, the compact 80×24 layout, and the
//! camera half-block painter alone. Goal: < 2 ms per dashboard frame at 200×60.
//! Run: `cargo bench --bench ui`.

use std::hint::black_box;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion};
// The console snapshots the screen tests use (test support, not part of the library).
#[path = "../tests/common/ui_fixture.rs"]
#[allow(dead_code)]
mod ui_fixture;

use pact::ui::widgets::camera_view;
use pact::ui::{App, Keymap, ScreenId, Theme};
use ratatui::backend::TestBackend;
use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::Terminal;
use ui_fixture::demo_snapshot;

fn draw_bench(c: &mut Criterion, name: &str, w: u16, h: u16, screen: ScreenId) {
    let theme = Theme::default();
    let mut app = App::new(Arc::new(demo_snapshot(7)), Keymap::defaults());
    app.camera_names = vec!["top".into(), "side".into()];
    app.screen = screen;
    let mut terminal = Terminal::new(TestBackend::new(w, h)).expect("test backend");
    c.bench_function(name, |b| {
        b.iter(|| {
            terminal
                .draw(|f| pact::ui::draw(f, black_box(&app), &theme))
                .expect("draw");
        })
    });
}

fn benches(c: &mut Criterion) {
    draw_bench(c, "dashboard_200x60", 200, 60, ScreenId::Dashboard);
    draw_bench(c, "dashboard_160x48", 160, 48, ScreenId::Dashboard);
    draw_bench(c, "dashboard_80x24", 80, 24, ScreenId::Dashboard);
    draw_bench(c, "run_200x60", 200, 60, ScreenId::Run);
    let snap = demo_snapshot(7);
    let frame = snap.cameras[0].clone();
    let area = Rect::new(0, 0, 40, 15);
    let mut buf = Buffer::empty(area);
    c.bench_function("camera_halfblock_40x15", |b| {
        b.iter(|| camera_view::paint(&mut buf, black_box(area), black_box(&frame)))
    });
}

criterion_group!(ui, benches);
criterion_main!(ui);
