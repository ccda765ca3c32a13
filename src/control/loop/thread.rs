//! The loop's thread: `run` paces ticks and waits on the command channel between them,
//! `close` shuts the bench down, and [`spawn`] / [`spawn_with`] start it all behind a
//! [`ControlHandle`].

use std::sync::mpsc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::watch;

use super::{ControlError, ControlLoop, ControlOptions};
use crate::control::snapshot::{Command, Snapshot};
use crate::robot::bench::Bench;
use crate::session::Session;

impl ControlLoop {
    /// Final shutdown: stop recording, torque off, flush the dataset, disconnect. `run` calls
    /// it at the end; synchronous users call it once when done.
    pub fn close(&mut self) {
        self.finish_mode();
        self.torque_off();
        let t = self.now();
        if let Some(sink) = self.opts.sink.as_mut() {
            if let Err(e) = sink.finish() {
                self.events
                    .error(t, format!("finishing the dataset failed: {e}"));
            }
        }
        if let Err(e) = self.follower.disconnect() {
            self.events.error(t, format!("disconnect failed: {e}"));
        }
        if let Some(l) = self.leader.as_mut() {
            let _ = l.disconnect();
        }
        self.events.info(t, "control loop stopped");
        self.publish();
    }

    /// Run until Shutdown (or the command channel closes), publishing every tick. Between
    /// ticks wait on the command channel until the next period starts; on an unpaced
    /// simulated clock only drain it.
    pub fn run(
        mut self,
        commands: mpsc::Receiver<Command>,
        snapshots: watch::Sender<Arc<Snapshot>>,
    ) {
        let mut next_wall = Instant::now();
        loop {
            // The rate changes with the armed mode (teleop_fps for plain teleop).
            let period = Duration::from_secs_f64(self.period());
            let work = self.step();
            self.after_step(work);
            let _ = snapshots.send(self.snapshot());
            if self.finished() {
                break;
            }
            next_wall += period;
            let now = Instant::now();
            if next_wall + period < now {
                next_wall = now; // far behind: do not race to catch up
            }
            let mut disconnected = false;
            if self.virtual_time {
                let mut batch = Vec::new();
                loop {
                    match commands.try_recv() {
                        Ok(c) => batch.push(c),
                        Err(mpsc::TryRecvError::Empty) => break,
                        Err(mpsc::TryRecvError::Disconnected) => {
                            disconnected = true;
                            break;
                        }
                    }
                }
                if !batch.is_empty() {
                    self.handle_all(batch);
                    let _ = snapshots.send(self.snapshot());
                }
            } else {
                loop {
                    let wait = next_wall.saturating_duration_since(Instant::now());
                    match commands.recv_timeout(wait) {
                        Ok(c) => {
                            let mut batch = vec![c];
                            while let Ok(c) = commands.try_recv() {
                                batch.push(c);
                            }
                            self.handle_all(batch);
                            let _ = snapshots.send(self.snapshot());
                        }
                        Err(mpsc::RecvTimeoutError::Timeout) => break,
                        Err(mpsc::RecvTimeoutError::Disconnected) => {
                            disconnected = true;
                            break;
                        }
                    }
                }
            }
            if disconnected && !self.shutdown {
                // The front end is gone: stop safely.
                self.handle(Command::Shutdown);
            }
            let next = self.clock.now() + self.period();
            self.clock.advance_to(next);
        }
        self.close();
        let _ = snapshots.send(self.snapshot());
    }
}

/// The running loop, seen from a front end.
pub struct ControlHandle {
    /// The newest snapshot (1-deep: stale ones are dropped).
    pub snapshots: watch::Receiver<Arc<Snapshot>>,
    /// Commands to the loop. Prefer [`Command::estop_now`] for e-stops (latency measured
    /// from the key press).
    pub commands: mpsc::Sender<Command>,
    thread: std::thread::JoinHandle<()>,
}

impl ControlHandle {
    /// Wait for the loop thread to end (after a Shutdown).
    pub fn join(self) -> Result<(), ControlError> {
        self.thread.join().map_err(|p| {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            ControlError::Panicked(msg)
        })
    }
}

/// Connect the bench and run the loop on its own thread with default wiring.
pub fn spawn(bench: Bench, session: Session) -> Result<ControlHandle, ControlError> {
    spawn_with(bench, session, ControlOptions::default())
}

/// Connect the bench and run the loop on its own thread.
pub fn spawn_with(
    bench: Bench,
    session: Session,
    opts: ControlOptions,
) -> Result<ControlHandle, ControlError> {
    let lp = ControlLoop::with_options(bench, session, opts)?;
    let (tx, rx) = mpsc::channel();
    let (snap_tx, snap_rx) = watch::channel(lp.snapshot());
    let thread = std::thread::Builder::new()
        .name("pact-control".into())
        .spawn(move || lp.run(rx, snap_tx))
        .map_err(ControlError::Spawn)?;
    Ok(ControlHandle {
        snapshots: snap_rx,
        commands: tx,
        thread,
    })
}
