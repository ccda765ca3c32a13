//! Live phase saliency for the console: a worker thread with its own differentiable copy of
//! the running checkpoint ([`SaliencyModel`]) computes ∂S/∂φ (S = L2 norm of the predicted
//! chunk) for the newest policy input, at most once per [`PROBE_INTERVAL`]. The loop never
//! waits on it: it offers inputs through a one-slot mailbox (`try_lock`; the newest input
//! overwrites an unread one) and drains finished points with `try_recv`. The checkpoint is
//! loaded on the worker, so loading costs the loop nothing either.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use super::snapshot::{PhaseSaliencyPoint, PhaseSaliencyView};
use crate::policy::saliency::{SaliencyModel, Target};
use crate::policy::PolicyInput;

/// How often the loop hands the worker a new observation.
pub const PROBE_INTERVAL: Duration = Duration::from_millis(500);
/// Points kept per trial (at 2 Hz: the last 5 minutes).
const MAX_POINTS: usize = 600;

struct Job {
    generation: u64,
    frame: usize,
    input: PolicyInput,
}

#[derive(Default)]
struct Mailbox {
    job: Option<Job>,
    stop: bool,
}

enum Message {
    /// The checkpoint has no phase input (ACT): nothing will be computed.
    NoPhaseInput,
    Point(u64, PhaseSaliencyPoint),
    Failed(String),
}

/// Handle to the saliency worker; dropping it stops the thread.
pub struct PhaseProbe {
    mailbox: Arc<(Mutex<Mailbox>, Condvar)>,
    results: mpsc::Receiver<Message>,
    last_offer: Option<Instant>,
    generation: u64,
    view: Arc<PhaseSaliencyView>,
    dir: PathBuf,
}

impl PhaseProbe {
    /// Start the worker for the checkpoint at `dir` (it loads the model itself).
    pub fn spawn(dir: &Path) -> std::io::Result<PhaseProbe> {
        let mailbox = Arc::new((Mutex::new(Mailbox::default()), Condvar::new()));
        let (tx, rx) = mpsc::channel();
        let shared = Arc::clone(&mailbox);
        let path = dir.to_path_buf();
        thread::Builder::new()
            .name("pact-saliency".into())
            .spawn(move || worker(&path, &shared, &tx))?;
        Ok(PhaseProbe {
            mailbox,
            results: rx,
            last_offer: None,
            generation: 0,
            view: Arc::new(PhaseSaliencyView::default()),
            dir: dir.to_path_buf(),
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Whether an offer now would be taken (rate limit).
    pub fn due(&self, now: Instant) -> bool {
        !self.view.no_phase_input
            && self
                .last_offer
                .is_none_or(|t| now.duration_since(t) >= PROBE_INTERVAL)
    }

    /// Hand the worker the newest input; never blocks (skipped if the worker holds the lock).
    pub fn offer(&mut self, frame: usize, input: PolicyInput, now: Instant) {
        if !self.due(now) {
            return;
        }
        let (lock, cv) = &*self.mailbox;
        if let Ok(mut m) = lock.try_lock() {
            m.job = Some(Job {
                generation: self.generation,
                frame,
                input,
            });
            cv.notify_one();
            self.last_offer = Some(now);
        }
    }

    /// A new trial: forget the trace (points still in flight for the old one are dropped).
    pub fn reset(&mut self) {
        self.generation += 1;
        let no_phase = self.view.no_phase_input;
        self.view = Arc::new(PhaseSaliencyView {
            no_phase_input: no_phase,
            ..Default::default()
        });
        self.last_offer = None;
    }

    /// Collect finished points; true when the view changed.
    pub fn poll(&mut self) -> bool {
        let mut changed = false;
        while let Ok(msg) = self.results.try_recv() {
            let v = Arc::make_mut(&mut self.view);
            match msg {
                Message::NoPhaseInput => v.no_phase_input = true,
                Message::Point(generation, p) if generation == self.generation => {
                    if v.points.len() == MAX_POINTS {
                        v.points.remove(0);
                    }
                    v.points.push(p);
                    v.error = None;
                }
                Message::Point(..) => continue,
                Message::Failed(e) => v.error = Some(e),
            }
            changed = true;
        }
        changed
    }

    /// The trace so far (cheap to clone: shared).
    pub fn view(&self) -> Arc<PhaseSaliencyView> {
        Arc::clone(&self.view)
    }
}

impl Drop for PhaseProbe {
    fn drop(&mut self) {
        let (lock, cv) = &*self.mailbox;
        if let Ok(mut m) = lock.lock() {
            m.stop = true;
        }
        cv.notify_all();
    }
}

fn worker(dir: &Path, mailbox: &(Mutex<Mailbox>, Condvar), tx: &mpsc::Sender<Message>) {
    let model = match SaliencyModel::load(dir) {
        Ok(m) => m,
        Err(e) => {
            let _ = tx.send(Message::Failed(format!("{}: {e}", dir.display())));
            return;
        }
    };
    if !model.config().pact {
        let _ = tx.send(Message::NoPhaseInput);
        return;
    }
    let (lock, cv) = mailbox;
    loop {
        let job = {
            let Ok(mut m) = lock.lock() else { return };
            while m.job.is_none() && !m.stop {
                m = match cv.wait(m) {
                    Ok(m) => m,
                    Err(_) => return,
                };
            }
            if m.stop {
                return;
            }
            m.job.take()
        };
        let Some(job) = job else { continue };
        let t0 = Instant::now();
        let msg = match model.phase_saliency(std::slice::from_ref(&job.input), Target::ChunkNorm) {
            Ok(v) => Message::Point(
                job.generation,
                PhaseSaliencyPoint {
                    frame: job.frame,
                    phase: job.input.phase,
                    gradient: v.first().copied().unwrap_or(0.0),
                    ms: t0.elapsed().as_secs_f64() * 1000.0,
                },
            ),
            Err(e) => Message::Failed(e.to_string()),
        };
        if tx.send(msg).is_err() {
            return;
        }
    }
}
