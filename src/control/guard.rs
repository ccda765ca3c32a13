//! What stops the arm when the program itself fails: the drop guard around the follower
//! (whatever unwinds the control thread, a panic or an early return, cuts torque on every
//! servo; normal code uses it as the follower itself, `Deref`), and the process's one panic
//! hook, which e-stops the running loop and restores the console's terminal before the
//! report is printed.

use std::ops::{Deref, DerefMut};
use std::panic::PanicHookInfo;
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::watch;

use super::signals::wait_for_estop;
use super::snapshot::{Command, Snapshot};
use crate::robot::Follower;

/// Owns the follower; torque off on drop.
pub struct TorqueGuard {
    follower: Box<dyn Follower>,
}

impl TorqueGuard {
    pub fn new(follower: Box<dyn Follower>) -> Self {
        TorqueGuard { follower }
    }
}

impl Deref for TorqueGuard {
    type Target = dyn Follower;
    fn deref(&self) -> &Self::Target {
        self.follower.as_ref()
    }
}

impl DerefMut for TorqueGuard {
    fn deref_mut(&mut self) -> &mut Self::Target {
        self.follower.as_mut()
    }
}

impl Drop for TorqueGuard {
    fn drop(&mut self) {
        // Always write torque off (the cached flag may be wrong after a bus error); retry once.
        if self.follower.set_torque(false).is_err() {
            if let Err(e) = self.follower.set_torque(false) {
                tracing::error!(target: "pact::control", "drop guard: torque off failed: {e}");
            }
        }
    }
}

/// The front end's loop, armed for the panic hook.
struct PanicStop {
    commands: Sender<Command>,
    snapshots: watch::Receiver<Arc<Snapshot>>,
    wait: Duration,
    /// Runs once the e-stop is confirmed or the wait is over (the console restores its
    /// terminal here, so the panic report is readable).
    then: Box<dyn FnOnce() + Send>,
}

/// The loop a panic must stop; a slot rather than a hook per caller, so the process has one
/// panic hook ([`install_panic_hook`]) and its order never depends on who installed last.
static PANIC_STOP: Mutex<Option<PanicStop>> = Mutex::new(None);

fn panic_stop_slot() -> std::sync::MutexGuard<'static, Option<PanicStop>> {
    PANIC_STOP
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// While alive, a panic on any thread e-stops this loop (see [`install_panic_hook`]).
#[must_use = "the panic e-stop is disarmed when the guard is dropped"]
pub struct PanicStopGuard(());

impl Drop for PanicStopGuard {
    fn drop(&mut self) {
        panic_stop_slot().take();
    }
}

/// Arm the panic hook for a running loop: on the first panic it sends an e-stop, waits up to
/// `wait` for a snapshot confirming it, then runs `then`. A panic in the control thread
/// itself is covered by the [`TorqueGuard`] as it unwinds.
pub fn arm_panic_stop(
    commands: Sender<Command>,
    snapshots: watch::Receiver<Arc<Snapshot>>,
    wait: Duration,
    then: impl FnOnce() + Send + 'static,
) -> PanicStopGuard {
    *panic_stop_slot() = Some(PanicStop {
        commands,
        snapshots,
        wait,
        then: Box::new(then),
    });
    PanicStopGuard(())
}

/// E-stop the armed loop, if any (only the first panic finds it), then run its `then`.
fn stop_on_panic() {
    let Some(stop) = panic_stop_slot().take() else {
        return;
    };
    let PanicStop {
        commands,
        mut snapshots,
        wait,
        then,
    } = stop;
    let _ = commands.send(Command::estop_now());
    if !wait_for_estop(&mut snapshots, wait) {
        eprintln!("pact: panic: the control loop did not confirm the e-stop in {wait:?}");
    }
    then();
}

/// The process's one panic hook: e-stop the armed loop and restore the terminal (via
/// [`arm_panic_stop`]), then print the usual report unless `quiet` says this panic needs
/// none (`main` silences the closed-pipe panic).
pub fn install_panic_hook(quiet: impl Fn(&PanicHookInfo<'_>) -> bool + Send + Sync + 'static) {
    let report = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        stop_on_panic();
        if !quiet(info) {
            report(info);
        }
    }));
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::{AtomicUsize, Ordering};

    use super::*;
    use crate::control::bench::expert::builtin_session;
    use crate::control::snapshot::SafetyState;
    use crate::robot::sim::TaskKind;

    #[test]
    fn a_panic_estops_the_armed_loop_once_then_runs_its_follow_up() {
        let session = builtin_session(TaskKind::Feeding);
        let mut snap = crate::control::control_loop::empty_snapshot(&session);
        snap.safety = SafetyState::EStopped {
            reason: "test".into(),
            acknowledged: false,
        };
        let (_snap_tx, snap_rx) = watch::channel(Arc::new(snap));
        let (tx, rx) = std::sync::mpsc::channel();
        let restored = Arc::new(AtomicUsize::new(0));
        let r = restored.clone();
        let guard = arm_panic_stop(tx, snap_rx, Duration::from_millis(50), move || {
            r.fetch_add(1, Ordering::SeqCst);
        });
        stop_on_panic();
        stop_on_panic();
        assert!(matches!(rx.try_recv(), Ok(Command::EStop { at: Some(_) })));
        assert!(rx.try_recv().is_err(), "only the first panic e-stops");
        assert_eq!(restored.load(Ordering::SeqCst), 1);
        drop(guard);
        assert!(panic_stop_slot().is_none());
    }
}
