//! The console loop: an input thread feeds key and resize events; the newest control
//! snapshot is taken from a watch channel (older ones are simply skipped); commands go out on
//! an unbounded channel, so the UI never blocks the control loop. Input is handled as soon as
//! it arrives (Space is sent before anything is drawn); drawing happens at most ~30 times a
//! second. Every E-STOP is stamped with the instant its key event arrived, so the loop's
//! measured latency starts at the key press. SIGTERM / SIGHUP / SIGINT (the control module's
//! signal watcher) and a lost terminal send E-STOP, then the console exits restored; a panic
//! e-stops and waits briefly for the loop's confirmation before the terminal is restored.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crossterm::event::{self, Event};

use crate::control::guard::arm_panic_stop;
use crate::control::signals::install_signal_estop;
use crate::control::snapshot::{Command, Snapshot};

use super::app::App;
use super::keymap::Key;
use super::terminal::TerminalGuard;
use super::theme::Theme;

/// Minimum time between two drawn frames (~30 fps).
pub const FRAME_INTERVAL: Duration = Duration::from_millis(33);

/// The two channels between the console and the control loop.
pub struct ConsoleLink {
    /// Newest snapshot from the loop.
    pub snapshots: tokio::sync::watch::Receiver<Arc<Snapshot>>,
    /// Commands to the loop (never blocks).
    pub commands: Sender<Command>,
}

/// Why the console stopped other than by the operator's choice.
#[derive(Debug, thiserror::Error)]
pub enum ConsoleError {
    #[error("terminal error: {0}")]
    Terminal(#[from] std::io::Error),
    #[error("the control loop stopped (its snapshot channel closed); the arm was e-stopped")]
    LoopStopped,
    #[error("the terminal went away ({0}); the arm was e-stopped")]
    TerminalLost(String),
    #[error("received {0}; the arm was e-stopped")]
    Signal(&'static str),
}

enum Input {
    /// An event and the instant the input thread read it.
    Event(Event, Instant),
    Lost(String),
}

/// How long a panicking console waits for the loop to confirm the e-stop.
pub const PANIC_ESTOP_WAIT: Duration = Duration::from_millis(300);

/// Stamp e-stops with the key's arrival time (the loop measures latency from it).
pub fn stamp_estops(cmds: Vec<Command>, at: Instant) -> Vec<Command> {
    cmds.into_iter()
        .map(|c| match c {
            Command::EStop { at: None } => Command::EStop { at: Some(at) },
            other => other,
        })
        .collect()
}

/// Sends E-STOP when dropped unless disarmed: covers every early return and unwind.
struct EStopOnDrop {
    commands: Sender<Command>,
    armed: bool,
}

impl Drop for EStopOnDrop {
    fn drop(&mut self) {
        if self.armed {
            let _ = self.commands.send(Command::estop_now());
        }
    }
}

fn spawn_input_thread(stop: Arc<AtomicBool>) -> mpsc::Receiver<Input> {
    let (tx, rx) = mpsc::channel();
    std::thread::Builder::new()
        .name("console-input".into())
        .spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                match event::poll(Duration::from_millis(50)) {
                    Ok(true) => match event::read() {
                        Ok(ev) => {
                            if tx.send(Input::Event(ev, Instant::now())).is_err() {
                                return;
                            }
                        }
                        Err(e) => {
                            let _ = tx.send(Input::Lost(e.to_string()));
                            return;
                        }
                    },
                    Ok(false) => {}
                    Err(e) => {
                        let _ = tx.send(Input::Lost(e.to_string()));
                        return;
                    }
                }
            }
        })
        .ok();
    rx
}

fn signal_name(sig: i32) -> &'static str {
    match sig {
        signal_hook::consts::SIGTERM => "SIGTERM",
        signal_hook::consts::SIGHUP => "SIGHUP",
        signal_hook::consts::SIGINT => "SIGINT",
        _ => "a signal",
    }
}

/// Run the console until the operator quits, a signal arrives or the loop stops.
pub fn run_console(link: ConsoleLink, mut app: App, theme: &Theme) -> Result<(), ConsoleError> {
    let ConsoleLink {
        mut snapshots,
        commands,
    } = link;
    let mut guard_estop = EStopOnDrop {
        commands: commands.clone(),
        armed: true,
    };
    let signal: Arc<Mutex<Option<&'static str>>> = Arc::new(Mutex::new(None));
    let seen = signal.clone();
    // The watcher sends EStop + Shutdown itself, at once; the loop below only exits.
    let _signals = install_signal_estop(commands.clone(), move |sig| {
        if let Ok(mut s) = seen.lock() {
            *s = Some(signal_name(sig));
        }
    })?;
    let mut term = TerminalGuard::enter()?;
    // A panic from here on: e-stop, wait for the confirmation, restore the terminal, report.
    let _panic_stop = arm_panic_stop(
        commands.clone(),
        snapshots.clone(),
        PANIC_ESTOP_WAIT,
        super::terminal::restore,
    );
    let stop_input = Arc::new(AtomicBool::new(false));
    let input = spawn_input_thread(stop_input.clone());
    let send = |cmds: Vec<Command>| {
        for c in cmds {
            let _ = commands.send(c);
        }
    };
    app.set_snapshot(snapshots.borrow_and_update().clone());
    let mut dirty = true;
    let mut next_draw = Instant::now();
    let result = loop {
        let wait = if dirty {
            next_draw.saturating_duration_since(Instant::now())
        } else {
            FRAME_INTERVAL
        };
        let mut pending = Vec::new();
        match input.recv_timeout(wait) {
            Ok(i) => pending.push(i),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => {
                break Err(ConsoleError::TerminalLost("input thread ended".into()));
            }
        }
        pending.extend(input.try_iter());
        let mut lost = None;
        for i in pending {
            match i {
                Input::Event(Event::Key(k), at) => {
                    if let Some(key) = Key::from_event(&k) {
                        send(stamp_estops(app.handle_key(key), at));
                        dirty = true;
                    }
                }
                Input::Event(Event::Resize(_, _), _) => {
                    let _ = term.terminal.autoresize();
                    dirty = true;
                }
                Input::Event(..) => {}
                Input::Lost(e) => lost = Some(e),
            }
        }
        if let Some(e) = lost {
            break Err(ConsoleError::TerminalLost(e));
        }
        if let Some(name) = signal.lock().ok().and_then(|s| *s) {
            break Err(ConsoleError::Signal(name));
        }
        if app.should_quit {
            guard_estop.armed = false;
            break Ok(());
        }
        match snapshots.has_changed() {
            Ok(true) => {
                app.set_snapshot(snapshots.borrow_and_update().clone());
                dirty = true;
            }
            Ok(false) => {}
            Err(_) => break Err(ConsoleError::LoopStopped),
        }
        if dirty && Instant::now() >= next_draw {
            term.terminal.draw(|f| super::draw(f, &app, theme))?;
            dirty = false;
            next_draw = Instant::now() + FRAME_INTERVAL;
        }
    };
    stop_input.store(true, Ordering::Relaxed);
    drop(term);
    drop(guard_estop);
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estops_carry_the_key_instant_and_nothing_else_changes() {
        let at = Instant::now();
        let out = stamp_estops(vec![Command::EStop { at: None }, Command::Shutdown], at);
        assert_eq!(
            out,
            vec![Command::EStop { at: Some(at) }, Command::Shutdown]
        );
    }

    #[test]
    fn dropping_the_guard_estops_unless_disarmed() {
        let (tx, rx) = mpsc::channel();
        drop(EStopOnDrop {
            commands: tx.clone(),
            armed: true,
        });
        assert!(matches!(rx.try_recv(), Ok(Command::EStop { at: Some(_) })));
        drop(EStopOnDrop {
            commands: tx,
            armed: false,
        });
        assert!(rx.try_recv().is_err());
    }
}
