//! The watchdogs as the tick consults them: each trip is logged once when fresh, and the
//! worst response of the tick (hold < park < e-stop) is what the loop acts on.

use std::time::{Duration, Instant};

use super::tick::EndTick;
use super::{Active, ControlLoop};
use crate::camera::Frame;
use crate::control::watchdog::{Response, Trip};

/// The worst response this tick, with its cause.
pub(super) type Worst = Option<(Response, String)>;

fn escalate(worst: &mut Worst, r: Response, cause: &str) {
    if worst.as_ref().is_none_or(|(w, _)| r > *w) {
        *worst = Some((r, cause.to_string()));
    }
}

impl ControlLoop {
    /// Log a trip when it is fresh (a hold warns, anything worse is an error).
    pub(super) fn on_trip(&mut self, trip: &Trip) -> Response {
        let t = self.now();
        if trip.fresh {
            let msg = format!("watchdog {:?}: {}", trip.kind, trip.cause);
            match trip.response {
                Response::Hold => self.events.warn(t, msg),
                _ => self.events.error(t, msg),
            }
        }
        trip.response
    }

    fn consider(&mut self, worst: &mut Worst, trip: Option<Trip>) {
        if let Some(trip) = trip {
            let r = self.on_trip(&trip);
            escalate(worst, r, &trip.cause);
        }
    }

    /// Bus, servo health (with a fresh reading), camera freshness (recording and policy
    /// runs) and last tick's missed deadline.
    pub(super) fn check_watchdogs(
        &mut self,
        t: f64,
        have_obs: bool,
        bus_err: Option<&str>,
    ) -> Worst {
        let mut worst = None;
        let trip = self.dogs.check_bus(bus_err);
        self.consider(&mut worst, trip);
        if have_obs {
            let trip = self.dogs.check_health(&self.health);
            self.consider(&mut worst, trip);
        }
        if matches!(self.active, Active::Record(_) | Active::Policy(_)) {
            let trip = self.check_frames(t);
            self.consider(&mut worst, trip);
        }
        if self.hold_next {
            self.hold_next = false;
            escalate(&mut worst, Response::Hold, "missed deadline");
        }
        worst
    }

    /// The cameras the mode needs (the policy's features, or all of them while recording).
    fn check_frames(&mut self, t: f64) -> Option<Trip> {
        let needed: Vec<String> = match &self.active {
            Active::Policy(p) => p
                .runner()
                .spec()
                .cameras
                .iter()
                .map(|(n, _)| n.clone())
                .collect(),
            _ => self.cameras.iter().map(|c| c.name().to_string()).collect(),
        };
        let frames: Vec<(String, Option<&Frame>)> = needed
            .iter()
            .map(|n| {
                let f = self
                    .cameras
                    .iter()
                    .position(|c| c.name() == n)
                    .and_then(|i| self.frames[i].as_ref());
                (n.clone(), f)
            })
            .collect();
        self.dogs.check_frames(t, &frames)
    }

    /// Act on the worst response: an e-stop ends the tick, a park starts the ramp. Returns
    /// whether to hold this tick (also without a fresh reading: nothing new is commanded,
    /// the servos keep their last goal).
    pub(super) fn respond(&mut self, worst: Worst, have_obs: bool) -> Result<bool, EndTick> {
        match &worst {
            Some((Response::EStop, cause)) => {
                self.estop(cause.clone(), Instant::now());
                return Err(EndTick);
            }
            Some((Response::Park, cause)) if self.parking.is_none() => {
                let cause = cause.clone();
                self.park(&cause);
            }
            _ => {}
        }
        Ok(matches!(worst, Some((Response::Hold, _))) || !have_obs)
    }

    /// The deadline watchdog judges the tick's work while anything moves: a miss holds the
    /// next tick, a streak of them e-stops.
    pub(super) fn check_deadline(&mut self, work: Duration) {
        if !self.moving() {
            return;
        }
        if let Some(trip) = self.dogs.check_deadline(work.as_secs_f64()) {
            match self.on_trip(&trip) {
                Response::EStop => self.estop(trip.cause.clone(), Instant::now()),
                _ => self.hold_next = true,
            }
        }
    }
}
