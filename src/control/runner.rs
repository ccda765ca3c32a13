//! The policy runner: `Policy::predict_chunk` on its own thread, so the control loop never
//! waits on inference. One request in flight at a time; replies carry the tick they were
//! asked for and how long the model took.

use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use crate::policy::{Policy, PolicyInput, PolicySpec};

/// A finished inference.
#[derive(Debug)]
pub struct Reply {
    /// The control tick the input was taken at.
    pub tick: u64,
    pub chunk: Result<Vec<Vec<f32>>, String>,
    pub elapsed: Duration,
}

struct Request {
    tick: u64,
    input: PolicyInput,
}

/// Handle to the inference thread.
pub struct Runner {
    spec: PolicySpec,
    requests: mpsc::Sender<Request>,
    replies: mpsc::Receiver<Reply>,
    in_flight: bool,
}

impl Runner {
    /// Start the thread; it owns the policy and exits when the runner is dropped.
    pub fn spawn(mut policy: Box<dyn Policy>) -> std::io::Result<Runner> {
        let spec = policy.spec().clone();
        let (req_tx, req_rx) = mpsc::channel::<Request>();
        let (rep_tx, rep_rx) = mpsc::channel::<Reply>();
        thread::Builder::new()
            .name("pact-inference".into())
            .spawn(move || {
                while let Ok(req) = req_rx.recv() {
                    let t0 = Instant::now();
                    let chunk = policy.predict_chunk(&req.input).map_err(|e| e.to_string());
                    let reply = Reply {
                        tick: req.tick,
                        chunk,
                        elapsed: t0.elapsed(),
                    };
                    if rep_tx.send(reply).is_err() {
                        break;
                    }
                }
            })?;
        Ok(Runner {
            spec,
            requests: req_tx,
            replies: rep_rx,
            in_flight: false,
        })
    }

    pub fn spec(&self) -> &PolicySpec {
        &self.spec
    }

    /// A request is being computed.
    pub fn busy(&self) -> bool {
        self.in_flight
    }

    /// Ask for a chunk; false when a request is already in flight (or the thread died).
    pub fn submit(&mut self, tick: u64, input: PolicyInput) -> bool {
        if self.in_flight {
            return false;
        }
        self.in_flight = self.requests.send(Request { tick, input }).is_ok();
        self.in_flight
    }

    /// The reply, if it has arrived. Never blocks.
    pub fn poll(&mut self) -> Option<Reply> {
        match self.replies.try_recv() {
            Ok(r) => {
                self.in_flight = false;
                Some(r)
            }
            Err(_) => None,
        }
    }

    /// Wait up to `timeout` for the reply (simulated time only: the sim clock does not run
    /// while the model thinks, so waiting costs no control time there).
    pub fn wait(&mut self, timeout: Duration) -> Option<Reply> {
        match self.replies.recv_timeout(timeout) {
            Ok(r) => {
                self.in_flight = false;
                Some(r)
            }
            Err(_) => None,
        }
    }
}

/// Inference time percentiles over a sliding window.
#[derive(Debug, Clone, Default)]
pub struct LatencyWindow {
    samples: std::collections::VecDeque<f64>,
}

impl LatencyWindow {
    const CAP: usize = 256;

    pub fn push(&mut self, ms: f64) {
        if self.samples.len() == Self::CAP {
            self.samples.pop_front();
        }
        self.samples.push_back(ms);
    }

    /// Nearest-rank percentile `p` in [0, 100].
    pub fn percentile(&self, p: f64) -> Option<f64> {
        if self.samples.is_empty() {
            return None;
        }
        let mut v: Vec<f64> = self.samples.iter().copied().collect();
        v.sort_by(f64::total_cmp);
        let rank = ((p / 100.0) * v.len() as f64).ceil().max(1.0) as usize;
        v.get(rank.min(v.len()) - 1).copied()
    }

    pub fn median(&self) -> Option<f64> {
        self.percentile(50.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_use_nearest_rank() {
        let mut w = LatencyWindow::default();
        assert_eq!(w.median(), None);
        for ms in 1..=100 {
            w.push(ms as f64);
        }
        assert_eq!(w.percentile(50.0), Some(50.0));
        assert_eq!(w.percentile(99.0), Some(99.0));
        assert_eq!(w.percentile(0.0), Some(1.0));
    }
}
