//! This tick's goal before the clamp: the parking ramp while parking, otherwise the armed
//! mode's proposal. The policy mode also reports what the console shows of it (latency,
//! phase, traces), its watchdog (inference overruns) and the end of a trial.

use std::time::{Duration, Instant};

use super::{Active, ControlLoop};
use crate::control::modes::policy::{PolicyMode, TrialEnd};
use crate::control::modes::record::RecordMode;
use crate::control::modes::Proposal;
use crate::control::snapshot::TraceSample;
use crate::robot::Observation;

/// What was proposed this tick, and what came with it.
#[derive(Default)]
pub(super) struct Proposed {
    pub(super) proposal: Proposal,
    /// The policy's raw / smoothed action for the console's traces.
    pub(super) trace: Option<TraceSample>,
    /// The policy trial ended this tick.
    pub(super) trial_end: Option<TrialEnd>,
    /// Wall time inference took on an unpaced simulated clock, which is not control time.
    pub(super) virtual_wait: Duration,
}

impl Proposed {
    fn plain(proposal: Proposal) -> Proposed {
        Proposed {
            proposal,
            ..Proposed::default()
        }
    }
}

impl ControlLoop {
    pub(super) fn propose(&mut self, t: f64, obs: Option<&Observation>) -> Proposed {
        if let Some(p) = &self.parking {
            return Proposed::plain(p.proposal(t, self.session.safety.park_time_s));
        }
        // The mode is taken out while it runs so it can borrow the rest of the loop.
        let active = std::mem::replace(&mut self.active, Active::None);
        let (proposed, back) = match active {
            Active::Teleop(mut m) => {
                let p = m.propose(&self.ctx_parts().view(obs));
                (Proposed::plain(p), Active::Teleop(m))
            }
            Active::Record(mut m) => {
                let p = self.propose_record(&mut m, obs);
                (Proposed::plain(p), Active::Record(m))
            }
            Active::Replay(mut m) => {
                let p = m.propose(&self.ctx_parts().view(obs));
                (Proposed::plain(p), Active::Replay(m))
            }
            Active::Policy(mut m) => {
                let p = self.propose_policy(&mut m, t, obs);
                (p, Active::Policy(m))
            }
            Active::None => (Proposed::plain(Proposal::hold()), Active::None),
        };
        self.active = back;
        proposed
    }

    fn propose_record(&mut self, m: &mut RecordMode, obs: Option<&Observation>) -> Proposal {
        let mut parts = self.ctx_parts();
        let mut ctx = parts.ctx();
        ctx.obs = obs;
        m.propose(&mut ctx)
    }

    fn propose_policy(
        &mut self,
        m: &mut PolicyMode,
        t: f64,
        obs: Option<&Observation>,
    ) -> Proposed {
        let w0 = Instant::now();
        let probe_due = self.probe.as_ref().is_some_and(|p| p.due(w0));
        let frame = m.frame();
        let (out, probe_input) = {
            let mut parts = self.ctx_parts();
            let ctx = parts.view(obs);
            let input = if probe_due { m.input(&ctx) } else { None };
            (m.propose(&ctx), input)
        };
        if let (Some(p), Some(input)) = (self.probe.as_mut(), probe_input) {
            p.offer(frame, input, w0);
        }
        let virtual_wait = if self.virtual_time {
            w0.elapsed()
        } else {
            Duration::ZERO
        };
        if let Some(e) = &out.error {
            self.events.error(t, format!("inference failed: {e}"));
        }
        match out.overrun {
            Some(reused) => {
                let trip = self.dogs.inference_overrun(reused);
                self.on_trip(&trip);
            }
            None if out.raw.is_some() => self.dogs.inference_ok(),
            None => {}
        }
        self.last_policy_latency = (m.latency.percentile(50.0), m.latency.percentile(99.0));
        self.phase_view.frame = m.frame();
        self.phase_view.max_frames = m.max_frames();
        self.phase_view.phase = m.phase();
        let trace = out.end.is_none().then_some(TraceSample {
            t,
            raw: out.raw,
            smoothed: out.smoothed,
            measured: self.position,
            seam: out.seam,
        });
        Proposed {
            proposal: out.proposal,
            trace,
            trial_end: out.end,
            virtual_wait,
        }
    }
}
