//! Process-level stops: SIGTERM, SIGHUP and SIGINT send an e-stop first, then a shutdown, to
//! the control loop (a watcher thread via signal-hook). The panic hook is in `guard`.

use std::sync::atomic::{AtomicI32, Ordering};
use std::sync::mpsc::Sender;
use std::sync::Arc;
use std::time::{Duration, Instant};

use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
use signal_hook::iterator::Signals;
use tokio::sync::watch;

use super::snapshot::{Command, Snapshot};

/// The last stop signal a watcher saw (0: none). Headless commands end normally after one
/// (the loop shuts down cleanly), so the binary reads this to exit 128 + signal and say so.
static LAST_SIGNAL: AtomicI32 = AtomicI32::new(0);

/// The stop signal received since the process started, if any.
pub fn received() -> Option<i32> {
    match LAST_SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// The signal's name for messages.
pub fn name(sig: i32) -> &'static str {
    match sig {
        SIGTERM => "SIGTERM",
        SIGHUP => "SIGHUP",
        SIGINT => "SIGINT",
        _ => "a signal",
    }
}

/// Watch SIGTERM, SIGHUP and SIGINT for a command with no control loop (training): each is
/// only recorded ([`received`]); the command polls it and stops at its next safe point.
pub fn install_stop_flag() -> std::io::Result<SignalGuard> {
    let mut signals = Signals::new([SIGTERM, SIGHUP, SIGINT])?;
    let handle = signals.handle();
    std::thread::Builder::new()
        .name("pact-signals".into())
        .spawn(move || {
            for sig in signals.forever() {
                LAST_SIGNAL.store(sig, Ordering::SeqCst);
            }
        })?;
    Ok(SignalGuard { handle })
}

/// Stops the signal watcher thread when dropped.
pub struct SignalGuard {
    handle: signal_hook::iterator::Handle,
}

impl Drop for SignalGuard {
    fn drop(&mut self) {
        self.handle.close();
    }
}

/// Watch SIGTERM, SIGHUP and SIGINT: each sends an e-stop stamped now, then `Shutdown`.
/// `on_signal` runs after the commands are sent (e.g. to restore the terminal); it gets the
/// signal number.
pub fn install_signal_estop(
    commands: Sender<Command>,
    on_signal: impl Fn(i32) + Send + 'static,
) -> std::io::Result<SignalGuard> {
    let mut signals = Signals::new([SIGTERM, SIGHUP, SIGINT])?;
    let handle = signals.handle();
    std::thread::Builder::new()
        .name("pact-signals".into())
        .spawn(move || {
            for sig in signals.forever() {
                LAST_SIGNAL.store(sig, Ordering::SeqCst);
                let _ = commands.send(Command::estop_now());
                let _ = commands.send(Command::Shutdown);
                tracing::error!(target: "pact::control", "signal {sig}: e-stop and shutdown");
                on_signal(sig);
            }
        })?;
    Ok(SignalGuard { handle })
}

/// Wait until a snapshot shows the e-stop latched with torque cut, up to `timeout`.
pub fn wait_for_estop(snapshots: &mut watch::Receiver<Arc<Snapshot>>, timeout: Duration) -> bool {
    let deadline = Instant::now() + timeout;
    loop {
        if snapshots.borrow_and_update().safety.is_estopped() {
            return true;
        }
        if Instant::now() >= deadline {
            return false;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}
