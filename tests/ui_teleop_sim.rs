//! Teleop on the simulated bench, driven by the console's keys through the real control loop:
//! the sim's operator demonstrates back to back (a new scene and demonstration after each one,
//! armed or not), so arming long after start-up still shows a moving arm; the Teleop screen
//! says what to do in the arm's state; and a refused key is answered in the footer of the
//! screen where it was pressed, not only in the dashboard's events.

use std::sync::Arc;

use pact::control::bench::expert::builtin_session;
use pact::control::bench::sim::build_sim_bench;
use pact::control::snapshot::{ArmedMode, SafetyState};
use pact::control::ControlLoop;
use pact::robot::sim::rest_pose;
use pact::robot::sim::TaskKind;
use pact::ui::{App, Keymap, Theme};
use ratatui::backend::TestBackend;
use ratatui::Terminal;

/// The console's wiring of the sim (unpaced): the operator demonstrates continuously.
fn console_on_sim() -> (ControlLoop, App) {
    let mut s = builtin_session(TaskKind::Feeding);
    s.sim.as_mut().unwrap().realtime = false;
    let mut bench = build_sim_bench(&s).unwrap();
    bench.oracle.as_mut().unwrap().demonstrate_continuously();
    let lp = ControlLoop::new(bench, s.clone()).unwrap();
    let mut app = App::new(lp.snapshot(), Keymap::defaults());
    app.camera_names = s.cameras.iter().map(|c| c.name.clone()).collect();
    (lp, app)
}

/// Press keys by their keymap names, each answered by the loop before the next.
fn press(lp: &mut ControlLoop, app: &mut App, keys: &[&str]) {
    for k in keys {
        let key = pact::ui::keymap::Key::parse(k).unwrap();
        let cmds = app.handle_key(key);
        lp.handle_all(cmds);
        app.set_snapshot(lp.snapshot());
    }
}

fn tick(lp: &mut ControlLoop, app: &mut App, seconds: f64) -> Vec<Arc<pact::control::Snapshot>> {
    let n = (seconds * 30.0).round() as usize;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        lp.tick();
        out.push(lp.snapshot());
    }
    app.set_snapshot(lp.snapshot());
    out
}

fn screen_text(app: &App, w: u16, h: u16) -> Vec<String> {
    let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
    t.draw(|f| pact::ui::draw(f, app, &Theme::default()))
        .unwrap();
    let buf = t.backend().buffer();
    (0..h)
        .map(|y| (0..w).map(|x| buf[(x, y)].symbol()).collect::<String>())
        .collect()
}

/// Largest arm-joint distance from the rest pose.
fn off_rest(j: &[f32; 6]) -> f32 {
    let rest = rest_pose(TaskKind::Feeding);
    (0..5).map(|i| (j[i] - rest[i]).abs()).fold(0.0, f32::max)
}

/// Demonstrations seen in a run of snapshots: the leader leaving the rest pose.
fn demonstrations(snaps: &[Arc<pact::control::Snapshot>]) -> usize {
    let mut away = false;
    let mut n = 0;
    for s in snaps {
        let d = off_rest(&s.joints.leader.unwrap());
        if !away && d > 15.0 {
            away = true;
            n += 1;
        } else if away && d < 2.0 {
            away = false;
        }
    }
    n
}

#[test]
fn the_sim_operator_demonstrates_back_to_back_and_arming_late_moves_the_arm() {
    let (mut lp, mut app) = console_on_sim();
    // Disarmed: the operator goes on with a new scene after each demonstration.
    let idle = tick(&mut lp, &mut app, 60.0);
    assert!(
        demonstrations(&idle) >= 2,
        "the leader demonstrated {} time(s) in 60 s",
        demonstrations(&idle)
    );
    assert_eq!(app.snapshot.safety, SafetyState::Disarmed);
    let before = app.snapshot.joints.follower;
    assert!(off_rest(&before) < 2.0, "a disarmed follower stays at rest");

    // Arming long after start-up: a new demonstration starts and the follower copies it.
    press(&mut lp, &mut app, &["2", "a"]);
    assert_eq!(app.snapshot.safety, SafetyState::Armed(ArmedMode::Teleop));
    let armed = tick(&mut lp, &mut app, 4.0);
    let moved = armed
        .iter()
        .map(|s| off_rest(&s.joints.follower))
        .fold(0.0, f32::max);
    assert!(
        moved > 15.0,
        "the follower moved at most {moved:.1}° in 4 s"
    );
    // ... and keeps copying it: a second demonstration while armed.
    let more = tick(&mut lp, &mut app, 50.0);
    let all: Vec<_> = armed.into_iter().chain(more).collect();
    assert!(demonstrations(&all) >= 2, "{}", demonstrations(&all));
    let followed = all
        .iter()
        .filter(|s| off_rest(&s.joints.follower) > 15.0)
        .count();
    assert!(
        followed > 30 * 5,
        "the follower was away from rest for {followed} ticks"
    );
}

#[test]
fn teleop_screen_says_what_to_do_in_each_state() {
    let (mut lp, mut app) = console_on_sim();
    press(&mut lp, &mut app, &["2"]);
    let text = screen_text(&app, 100, 40).join("\n");
    assert!(text.contains("Press a to arm teleop"), "{text}");
    press(&mut lp, &mut app, &["a"]);
    tick(&mut lp, &mut app, 0.5);
    for (w, h) in [(80, 24), (100, 40), (160, 48)] {
        let text = screen_text(&app, w, h).join("\n");
        assert!(text.contains("Teleop armed at 30 fps"), "{w}x{h}\n{text}");
        assert!(!text.contains("to arm teleop"), "{w}x{h}\n{text}");
    }
    press(&mut lp, &mut app, &["p"]);
    let text = screen_text(&app, 100, 40).join("\n");
    assert!(text.contains("Parking: the arm ramps to rest"), "{text}");
}

#[test]
fn a_refused_key_is_answered_on_the_screen_where_it_was_pressed() {
    let (mut lp, mut app) = console_on_sim();
    press(&mut lp, &mut app, &["2", "a"]);
    tick(&mut lp, &mut app, 0.5);
    // Arming Record while teleop runs: the loop refuses; the Record screen's footer says so.
    press(&mut lp, &mut app, &["3", "a"]);
    assert_eq!(app.snapshot.safety, SafetyState::Armed(ArmedMode::Teleop));
    for (w, h) in [(80, 24), (100, 40), (160, 48)] {
        let rows = screen_text(&app, w, h);
        let footer = rows.last().unwrap();
        assert!(
            footer.contains("E-STOP") && footer.contains("not allowed while armed in Teleop"),
            "{w}x{h}: {footer}"
        );
    }
    // The essential keys stay beside the answer where it fits.
    let footer = screen_text(&app, 100, 40).pop().unwrap();
    assert!(
        footer.contains("p park") && footer.contains("q quit"),
        "{footer}"
    );
    // Only where it was pressed: the dashboard's footer shows its keys.
    app.screen = pact::ui::ScreenId::Dashboard;
    let footer = screen_text(&app, 100, 40).pop().unwrap();
    assert!(!footer.contains("not allowed"), "{footer}");
    // It fades with bench time, and the next key clears it.
    app.screen = pact::ui::ScreenId::Record;
    tick(&mut lp, &mut app, 7.0);
    let footer = screen_text(&app, 100, 40).pop().unwrap();
    assert!(!footer.contains("not allowed"), "{footer}");

    // A key the console answers itself: toggling TE with no policy loaded.
    press(&mut lp, &mut app, &["6", "t"]);
    let footer = screen_text(&app, 100, 40).pop().unwrap();
    assert!(footer.contains("no policy loaded"), "{footer}");
    press(&mut lp, &mut app, &["]"]);
    let footer = screen_text(&app, 100, 40).pop().unwrap();
    assert!(!footer.contains("no policy loaded"), "{footer}");
}
