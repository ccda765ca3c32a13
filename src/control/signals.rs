//! Process-level stops: SIGTERM, SIGHUP and SIGINT send an e-stop first, then a shutdown, to
//! the control loop (a watcher thread via signal-hook); a panic hook that e-stops and waits
//! briefly for the loop to confirm torque is off before the panic report continues.

use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
use signal_hook::iterator::Signals;
use tokio::sync::watch;

use super::snapshot::{Command, Snapshot};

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

/// Install a panic hook that e-stops the loop and waits up to `wait` for the confirmation,
/// then runs the previous hook (the report). Only the first panic e-stops.
pub fn install_panic_estop(
    commands: Sender<Command>,
    snapshots: watch::Receiver<Arc<Snapshot>>,
    wait: Duration,
) {
    let state = Mutex::new(Some((commands, snapshots)));
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let taken = state.lock().ok().and_then(|mut s| s.take());
        if let Some((tx, mut rx)) = taken {
            let _ = tx.send(Command::estop_now());
            if !wait_for_estop(&mut rx, wait) {
                eprintln!("pact: panic: the control loop did not confirm the e-stop in {wait:?}");
            }
        }
        previous(info);
    }));
}
