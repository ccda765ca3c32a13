//! One control tick as a sequence of named steps: measure the rate, read, insist on the
//! safe state when nothing may move, consult the watchdogs, let the mode (or the parking
//! ramp) propose, clamp and send, record what was sent, and park when the mode is done.

use std::sync::Arc;
use std::time::{Duration, Instant};

use super::{Active, ControlLoop};
use crate::control::modes::Proposal;
use crate::control::snapshot::TraceSample;
use crate::control::watchdog::Response;
use crate::robot::{Joints, Observation};

/// The tick ends early (e-stopped, or nothing may move); the views are still updated.
pub(super) struct EndTick;

impl ControlLoop {
    /// One control tick followed by advancing the bench clock by one period (no waiting):
    /// the deterministic entry point for tests and headless runs.
    pub fn tick(&mut self) {
        let work = self.step();
        self.after_step(work);
        let next = self.clock.now() + self.period();
        self.clock.advance_to(next);
    }

    /// The tick's work; returns the time the deadline watchdog judges: the whole tick's wall
    /// time on a paced clock, and only the bus I/O on an unpaced simulated clock (where
    /// rendering, disk and inference cost no control time, but an injected slow bus does).
    pub(super) fn step(&mut self) -> Duration {
        self.io_wall = Duration::ZERO;
        // The deadline watchdog judges this tick against the period it runs at.
        self.dogs.set_fps(self.rate());
        let work = self.step_inner();
        if self.virtual_time {
            self.io_wall
        } else {
            work
        }
    }

    /// Deadline watchdog and publishing after a tick's work.
    pub(super) fn after_step(&mut self, work: Duration) {
        self.check_deadline(work);
        self.publish();
    }

    fn step_inner(&mut self) -> Duration {
        let wall0 = Instant::now();
        let virtual_wait = self.tick_steps().unwrap_or(Duration::ZERO);
        self.update_views();
        wall0.elapsed().saturating_sub(virtual_wait)
    }

    /// The steps of a tick in order; returns the inference wait that is not control time.
    fn tick_steps(&mut self) -> Result<Duration, EndTick> {
        let t = self.now();
        self.measure_rate(t);
        self.apply_scene_reset();
        let (obs, bus_err) = self.read_inputs();
        self.calibrator
            .poll(&mut *self.follower, self.leader.as_deref_mut());
        self.require_motion(bus_err.as_deref())?;
        let worst = self.check_watchdogs(t, obs.is_some(), bus_err.as_deref());
        let hold = self.respond(worst, obs.is_some())?;
        let mut proposed = self.propose(t, obs.as_ref());
        let trial_ended = proposed.trial_end.is_some();
        if let Some(end) = proposed.trial_end.take() {
            if let Active::Policy(m) = std::mem::replace(&mut self.active, Active::None) {
                self.end_trial(m, end);
            }
        }
        let sent = self.send_goal(hold, obs.as_ref(), &proposed.proposal)?;
        if let (Some(sent), false) = (sent, hold) {
            self.record_sent(sent, obs.as_ref(), proposed.proposal.leader_raw);
        }
        self.push_trace(proposed.trace.take());
        if proposed.proposal.finished || trial_ended {
            self.on_finished(t);
        }
        Ok(proposed.virtual_wait)
    }

    /// The achieved rate, smoothed over ticks of bench time.
    fn measure_rate(&mut self, t: f64) {
        if let Some(prev) = self.last_tick_t {
            let dt = t - prev;
            if dt > 0.0 {
                let hz = 1.0 / dt;
                self.achieved_hz = if self.achieved_hz == 0.0 {
                    hz
                } else {
                    0.9 * self.achieved_hz + 0.1 * hz
                };
            }
        }
        self.last_tick_t = Some(t);
    }

    /// A recording between episodes resets the sim's scene before the tick reads it.
    fn apply_scene_reset(&mut self) {
        if let Active::Record(r) = &mut self.active {
            if let Some(seed) = r.take_scene_reset() {
                if let Some(o) = self.oracle.as_mut() {
                    o.reset_episode(seed);
                }
            }
        }
    }

    /// Only an armed or parking arm is commanded. A driver that cut torque under motion
    /// latches an e-stop; while e-stopped, the torque-off write is repeated until it holds.
    fn require_motion(&mut self, bus_err: Option<&str>) -> Result<(), EndTick> {
        let moving = self.moving();
        if moving && !self.follower.torque_enabled() {
            // The driver cut torque itself (a bus that stopped answering properly): the arm
            // is limp, so the state shown must say so — latch an e-stop now.
            let cause = match bus_err {
                Some(e) => format!("bus fault, follower torque cut by the driver: {e}"),
                None => "follower torque went off under a moving mode".to_string(),
            };
            self.estop(cause, Instant::now());
            return Err(EndTick);
        }
        if !moving {
            if self.safety.state().is_estopped() && self.follower.torque_enabled() {
                self.torque_off();
            }
            return Err(EndTick);
        }
        Ok(())
    }

    /// Clamp and send the goal: the proposal, or on a held tick the observed position (with
    /// no reading, nothing). A failed write counts as a bus error and may e-stop.
    fn send_goal(
        &mut self,
        hold: bool,
        obs: Option<&Observation>,
        proposal: &Proposal,
    ) -> Result<Option<Joints>, EndTick> {
        let wanted = if hold {
            obs.map(|o| o.position)
        } else {
            proposal.goal
        };
        let Some(goal) = wanted else {
            return Ok(None);
        };
        if !self.have_position {
            return Ok(None);
        }
        let clamped = self.clamp.apply(&goal, &self.position);
        let io0 = Instant::now();
        let result = self.follower.send_action(&clamped.goal);
        self.io_wall += io0.elapsed();
        match result {
            Ok(actual) => {
                self.goal = Some(actual);
                Ok(Some(actual))
            }
            Err(e) => {
                if let Some(trip) = self.dogs.check_bus(Some(&e.to_string())) {
                    if self.on_trip(&trip) == Response::EStop {
                        self.estop(trip.cause.clone(), Instant::now());
                        return Err(EndTick);
                    }
                }
                Ok(None)
            }
        }
    }

    /// Recording (and a recorded policy trial) stores exactly what was sent.
    fn record_sent(&mut self, sent: Joints, obs: Option<&Observation>, leader_raw: Option<Joints>) {
        let state = obs.map(|o| o.position).unwrap_or(self.position);
        match std::mem::replace(&mut self.active, Active::None) {
            Active::Record(mut r) => {
                {
                    let mut parts = self.ctx_parts();
                    r.after_send(&mut parts.ctx(), &state, &sent, &leader_raw.unwrap_or(sent));
                }
                self.active = Active::Record(r);
            }
            Active::Policy(p) => {
                self.active = Active::Policy(p);
                self.record_trial_frame(&state, &sent);
            }
            other => self.active = other,
        }
    }

    /// The console's action traces: the last five seconds, measured after the send.
    fn push_trace(&mut self, trace: Option<TraceSample>) {
        if let Some(mut s) = trace {
            s.measured = self.position;
            let cap = (self.fps as usize * 5).max(10);
            let tr = Arc::make_mut(&mut self.traces);
            if tr.len() >= cap {
                tr.pop_front();
            }
            tr.push_back(s);
        }
    }
}
