//! Watchdogs of the control loop, each with the response `[safety]` specifies:
//! - loop deadline: a period longer than `deadline_factor` × nominal → hold; that many
//!   `deadline_misses_to_estop` in a row → e-stop;
//! - inference overrun: the policy had no fresh chunk in time → reuse the ensemble or hold
//!   (counted; the policy mode decides which);
//! - stale camera frame: newest frame older than `max_frame_age_ms` → hold;
//! - bus failures: `bus_failures_to_hold` consecutive → hold, `bus_failures_to_torque_off`
//!   → e-stop (torque off). A real follower does not wait for that: its driver cuts torque on
//!   the first status read that fails while torque is on (`serial_arm`), and the loop latches
//!   an e-stop as soon as it sees a moving mode's torque gone;
//! - temperature at or over `max_temperature_c` → park (controlled stop while the servos can
//!   still move); overload (|load| ≥ `max_load_pct` for `overload_ticks` ticks, or the servo's
//!   overload / overheat bit) → e-stop, since holding torque against a stall burns the motor.
//!
//! A trip is reported once when it starts ([`Trip::fresh`]) so the log names each cause once.

use crate::camera::Frame;
use crate::robot::{MotorHealth, ServoErrorBits, JOINT_NAMES, NUM_JOINTS};
use crate::session::SafetySection;

/// What the loop must do about a trip, mildest first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Response {
    /// Keep the arm where it is this tick (no new goal from the mode).
    Hold,
    /// Controlled stop: ramp to rest, then torque off.
    Park,
    /// Torque off at once (latched e-stop).
    EStop,
}

/// Which watchdog tripped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TripKind {
    Deadline,
    InferenceOverrun,
    StaleFrame,
    Bus,
    Temperature,
    Overload,
}

/// One watchdog verdict for this tick.
#[derive(Debug, Clone, PartialEq)]
pub struct Trip {
    pub kind: TripKind,
    pub response: Response,
    pub cause: String,
    /// True on the first tick of this trip (log it), false while it persists.
    pub fresh: bool,
}

/// The state of all watchdogs across ticks.
#[derive(Debug, Clone)]
pub struct Watchdogs {
    cfg: SafetySection,
    period_s: f64,
    consecutive_misses: u32,
    consecutive_bus_failures: u32,
    overload_ticks: [u32; NUM_JOINTS],
    active: Vec<TripKind>,
    /// Totals for the status line.
    pub missed_deadlines: u64,
    pub bus_errors: u64,
    pub inference_overruns: u64,
}

impl Watchdogs {
    pub fn new(cfg: &SafetySection, fps: u32) -> Self {
        Watchdogs {
            cfg: cfg.clone(),
            period_s: 1.0 / fps.max(1) as f64,
            consecutive_misses: 0,
            consecutive_bus_failures: 0,
            overload_ticks: [0; NUM_JOINTS],
            active: Vec::new(),
            missed_deadlines: 0,
            bus_errors: 0,
            inference_overruns: 0,
        }
    }

    /// Forget the per-run streaks (arming starts clean; totals are kept).
    pub fn reset_streaks(&mut self) {
        self.consecutive_misses = 0;
        self.consecutive_bus_failures = 0;
        self.overload_ticks = [0; NUM_JOINTS];
        self.active.clear();
    }

    pub fn set_fps(&mut self, fps: u32) {
        self.period_s = 1.0 / fps.max(1) as f64;
    }

    fn trip(&mut self, kind: TripKind, response: Response, cause: String) -> Trip {
        let fresh = !self.active.contains(&kind);
        if fresh {
            self.active.push(kind);
        }
        Trip {
            kind,
            response,
            cause,
            fresh,
        }
    }

    fn clear(&mut self, kind: TripKind) {
        self.active.retain(|k| *k != kind);
    }

    /// The loop's own work for the last tick took `work_s` seconds.
    pub fn check_deadline(&mut self, work_s: f64) -> Option<Trip> {
        let limit = self.period_s * self.cfg.deadline_factor;
        if work_s <= limit {
            self.consecutive_misses = 0;
            self.clear(TripKind::Deadline);
            return None;
        }
        self.missed_deadlines += 1;
        self.consecutive_misses += 1;
        let n = self.consecutive_misses;
        let ms = work_s * 1000.0;
        let limit_ms = limit * 1000.0;
        if n >= self.cfg.deadline_misses_to_estop.max(1) {
            // Escalation is always fresh: it is a new, stronger response.
            self.clear(TripKind::Deadline);
            return Some(self.trip(
                TripKind::Deadline,
                Response::EStop,
                format!("control loop missed {n} deadlines in a row (last tick {ms:.1} ms > {limit_ms:.1} ms)"),
            ));
        }
        Some(self.trip(
            TripKind::Deadline,
            Response::Hold,
            format!("control loop tick took {ms:.1} ms > {limit_ms:.1} ms: holding"),
        ))
    }

    /// A follower read (or write) succeeded or failed.
    pub fn check_bus(&mut self, error: Option<&str>) -> Option<Trip> {
        let Some(error) = error else {
            self.consecutive_bus_failures = 0;
            self.clear(TripKind::Bus);
            return None;
        };
        self.bus_errors += 1;
        self.consecutive_bus_failures += 1;
        let n = self.consecutive_bus_failures;
        if n >= self.cfg.bus_failures_to_torque_off.max(1) {
            self.clear(TripKind::Bus);
            return Some(self.trip(
                TripKind::Bus,
                Response::EStop,
                format!("{n} consecutive bus failures (last: {error}): torque off"),
            ));
        }
        if n >= self.cfg.bus_failures_to_hold.max(1) {
            return Some(self.trip(
                TripKind::Bus,
                Response::Hold,
                format!("{n} consecutive bus failures (last: {error}): holding"),
            ));
        }
        None
    }

    /// The newest frame of every camera the mode needs, at bench time `now`. A camera that
    /// has delivered nothing yet counts as stale.
    pub fn check_frames(&mut self, now: f64, frames: &[(String, Option<&Frame>)]) -> Option<Trip> {
        let max_s = self.cfg.max_frame_age_ms / 1000.0;
        for (name, frame) in frames {
            let stale = match frame {
                None => Some("no frame yet".to_string()),
                Some(f) => {
                    let age = now - f.captured_at;
                    (age > max_s).then(|| format!("newest frame is {:.0} ms old", age * 1000.0))
                }
            };
            if let Some(what) = stale {
                return Some(self.trip(
                    TripKind::StaleFrame,
                    Response::Hold,
                    format!(
                        "camera `{name}`: {what} (limit {:.0} ms): holding",
                        self.cfg.max_frame_age_ms
                    ),
                ));
            }
        }
        self.clear(TripKind::StaleFrame);
        None
    }

    /// Servo health from this tick's reading.
    pub fn check_health(&mut self, health: &[MotorHealth; NUM_JOINTS]) -> Option<Trip> {
        let mut worst: Option<(Response, TripKind, String)> = None;
        let mut consider = |r: Response, k: TripKind, msg: String| {
            if worst.as_ref().is_none_or(|(w, _, _)| r > *w) {
                worst = Some((r, k, msg));
            }
        };
        for (j, h) in health.iter().enumerate() {
            let name = JOINT_NAMES[j];
            if h.error_bits & (ServoErrorBits::OVERLOAD | ServoErrorBits::OVERHEAT) != 0 {
                consider(
                    Response::EStop,
                    TripKind::Overload,
                    format!(
                        "{name}: servo reports {}: torque off",
                        ServoErrorBits::describe(h.error_bits).join(", ")
                    ),
                );
            }
            if h.load_pct.abs() >= self.cfg.max_load_pct {
                self.overload_ticks[j] += 1;
                if self.overload_ticks[j] >= self.cfg.overload_ticks.max(1) {
                    consider(
                        Response::EStop,
                        TripKind::Overload,
                        format!(
                            "{name}: load {:.0} % ≥ {:.0} % for {} ticks: torque off",
                            h.load_pct.abs(),
                            self.cfg.max_load_pct,
                            self.overload_ticks[j]
                        ),
                    );
                }
            } else {
                self.overload_ticks[j] = 0;
            }
            if h.temperature_c >= self.cfg.max_temperature_c {
                consider(
                    Response::Park,
                    TripKind::Temperature,
                    format!(
                        "{name}: temperature {:.0} °C ≥ {:.0} °C: parking",
                        h.temperature_c, self.cfg.max_temperature_c
                    ),
                );
            }
        }
        match worst {
            Some((r, k, msg)) => Some(self.trip(k, r, msg)),
            None => {
                self.clear(TripKind::Overload);
                self.clear(TripKind::Temperature);
                None
            }
        }
    }

    /// The policy had no fresh chunk for this tick. `reused` when the ensemble or queue still
    /// supplied an action (the caller lets it through); otherwise the response is a hold.
    pub fn inference_overrun(&mut self, reused: bool) -> Trip {
        self.inference_overruns += 1;
        let what = if reused {
            "reusing the ensemble"
        } else {
            "holding"
        };
        self.trip(
            TripKind::InferenceOverrun,
            Response::Hold,
            format!("inference slower than the control period: {what}"),
        )
    }

    /// Inference delivered in time again.
    pub fn inference_ok(&mut self) {
        self.clear(TripKind::InferenceOverrun);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn dogs() -> Watchdogs {
        Watchdogs::new(&SafetySection::default(), 30)
    }

    #[test]
    fn one_missed_deadline_holds_and_a_streak_estops() {
        let mut w = dogs();
        assert_eq!(w.check_deadline(0.010), None);
        let first = w.check_deadline(0.060).unwrap();
        assert_eq!((first.response, first.fresh), (Response::Hold, true));
        for _ in 0..3 {
            let t = w.check_deadline(0.060).unwrap();
            assert_eq!((t.response, t.fresh), (Response::Hold, false));
        }
        let t = w.check_deadline(0.060).unwrap();
        assert_eq!((t.response, t.fresh), (Response::EStop, true));
        assert!(t.cause.contains("5 deadlines"), "{}", t.cause);
        assert_eq!(w.missed_deadlines, 5);
    }

    #[test]
    fn a_good_tick_resets_the_deadline_streak() {
        let mut w = dogs();
        for _ in 0..4 {
            w.check_deadline(0.060);
        }
        assert_eq!(w.check_deadline(0.020), None);
        assert_eq!(w.check_deadline(0.060).unwrap().response, Response::Hold);
    }

    #[test]
    fn bus_failures_hold_then_cut_torque() {
        let mut w = dogs();
        assert_eq!(w.check_bus(Some("timeout")), None);
        let responses: Vec<Response> = (0..5)
            .map(|_| w.check_bus(Some("timeout")).unwrap().response)
            .collect();
        assert_eq!(
            responses,
            vec![
                Response::Hold,
                Response::Hold,
                Response::Hold,
                Response::Hold,
                Response::EStop
            ]
        );
        assert_eq!(w.check_bus(None), None);
        assert_eq!(w.bus_errors, 6);
    }

    #[test]
    fn stale_and_missing_frames_hold() {
        let mut w = dogs();
        let f = Frame {
            width: 1,
            height: 1,
            rgb: Arc::new(vec![0; 3]),
            captured_at: 1.0,
            seq: 0,
        };
        assert_eq!(w.check_frames(1.2, &[("top".into(), Some(&f))]), None);
        let t = w.check_frames(1.3, &[("top".into(), Some(&f))]).unwrap();
        assert_eq!(t.response, Response::Hold);
        assert!(
            t.cause.contains("`top`") && t.cause.contains("300 ms"),
            "{}",
            t.cause
        );
        assert!(w.check_frames(1.0, &[("side".into(), None)]).is_some());
    }

    #[test]
    fn temperature_parks_and_overload_cuts_torque() {
        let mut w = dogs();
        let mut h = [MotorHealth::default(); NUM_JOINTS];
        h[2].temperature_c = 70.0;
        let t = w.check_health(&h).unwrap();
        assert_eq!(
            (t.kind, t.response),
            (TripKind::Temperature, Response::Park)
        );
        assert!(t.cause.starts_with("elbow_flex"), "{}", t.cause);
        h[1].error_bits = ServoErrorBits::OVERLOAD;
        let t = w.check_health(&h).unwrap();
        assert_eq!((t.kind, t.response), (TripKind::Overload, Response::EStop));
    }

    #[test]
    fn sustained_load_cuts_torque_after_the_tick_count() {
        let mut w = dogs();
        let mut h = [MotorHealth::default(); NUM_JOINTS];
        h[0].load_pct = -95.0;
        for _ in 0..29 {
            assert_eq!(w.check_health(&h), None);
        }
        assert_eq!(w.check_health(&h).unwrap().response, Response::EStop);
    }
}
