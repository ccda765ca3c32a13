//! Fault injection for the simulated bench, from the session's `[faults]` section: added read
//! latency (wall-clock sleep, as a slow bus would cost), dropped reads (a timeout error),
//! servo error bits on one joint from a time on, a reported temperature, and a camera that
//! stops delivering new frames. Times are seconds since the episode started.

use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg32;

use serde::{Deserialize, Serialize};

use crate::robot::{RobotError, ServoErrorBits};

/// `[faults]`: injected faults for the simulated bench (for watchdog tests and drills).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct FaultConfig {
    /// Added latency of every follower read, milliseconds.
    pub read_latency_ms: f64,
    /// Probability that a follower read fails with a timeout.
    pub drop_read_rate: f64,
    /// Servo error bits to report (e.g. 0x20 overload, 0x04 overheat) ...
    pub error_bits: u8,
    /// ... on this joint index (0–5) ...
    pub error_joint: usize,
    /// ... from this simulated time on (seconds; 0 = from the start).
    pub error_after_s: f64,
    /// Temperature the servos report, °C (0 = normal).
    pub temperature_c: f32,
    /// Camera stops delivering new frames after this many seconds (0 = never).
    pub camera_stall_after_s: f64,
    /// Name of the stalling camera (empty = all).
    pub camera_stall_name: String,
}

/// How long a dropped read waits before it times out (lerobot's patched Feetech timeout).
pub const READ_TIMEOUT: Duration = Duration::from_micros(50_500);

/// The active faults of one bench.
#[derive(Debug, Clone)]
pub struct Faults {
    cfg: FaultConfig,
    rng: Pcg32,
}

impl Faults {
    pub fn new(cfg: &FaultConfig, seed: u64) -> Faults {
        Faults {
            cfg: cfg.clone(),
            rng: Pcg32::seed_from_u64(seed ^ 0xfa17),
        }
    }

    pub fn config(&self) -> &FaultConfig {
        &self.cfg
    }

    /// Added latency of a follower read.
    pub fn read_latency(&self) -> Option<Duration> {
        (self.cfg.read_latency_ms > 0.0)
            .then(|| Duration::from_secs_f64(self.cfg.read_latency_ms / 1000.0))
    }

    /// Decide whether this read is dropped; the error names the first servo on the bus.
    pub fn drop_read(&mut self) -> Result<(), RobotError> {
        if self.cfg.drop_read_rate > 0.0 && self.rng.random::<f64>() < self.cfg.drop_read_rate {
            return Err(RobotError::Timeout {
                id: 1,
                waited: READ_TIMEOUT,
            });
        }
        Ok(())
    }

    /// Error bits joint `j` reports at episode time `t`.
    pub fn error_bits(&self, j: usize, t: f64) -> u8 {
        if self.cfg.error_bits != 0 && j == self.cfg.error_joint && t >= self.cfg.error_after_s {
            self.cfg.error_bits
        } else {
            0
        }
    }

    /// True when joint `j` reports an overload at time `t` (its load then reads near 100 %).
    pub fn overloaded(&self, j: usize, t: f64) -> bool {
        self.error_bits(j, t) & ServoErrorBits::OVERLOAD != 0
    }

    /// Reported temperature override, °C.
    pub fn temperature(&self, j: usize, t: f64) -> Option<f32> {
        if self.error_bits(j, t) & ServoErrorBits::OVERHEAT != 0 {
            return Some(self.cfg.temperature_c.max(72.0));
        }
        (self.cfg.temperature_c > 0.0).then_some(self.cfg.temperature_c)
    }

    /// The camera `name` stopped delivering frames at time `t`.
    pub fn camera_stalled(&self, name: &str, t: f64) -> bool {
        self.cfg.camera_stall_after_s > 0.0
            && t >= self.cfg.camera_stall_after_s
            && (self.cfg.camera_stall_name.is_empty() || self.cfg.camera_stall_name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drop_rate_is_roughly_honoured_and_seeded() {
        let cfg = FaultConfig {
            drop_read_rate: 0.25,
            ..Default::default()
        };
        let mut a = Faults::new(&cfg, 3);
        let mut b = Faults::new(&cfg, 3);
        let da: Vec<bool> = (0..400).map(|_| a.drop_read().is_err()).collect();
        let db: Vec<bool> = (0..400).map(|_| b.drop_read().is_err()).collect();
        assert_eq!(da, db);
        let n = da.iter().filter(|d| **d).count();
        assert!((70..130).contains(&n), "{n}");
    }

    #[test]
    fn error_bits_start_at_the_configured_time_on_one_joint() {
        let cfg = FaultConfig {
            error_bits: ServoErrorBits::OVERHEAT,
            error_joint: 2,
            error_after_s: 1.5,
            ..Default::default()
        };
        let f = Faults::new(&cfg, 0);
        assert_eq!(f.error_bits(2, 1.0), 0);
        assert_eq!(f.error_bits(2, 1.6), ServoErrorBits::OVERHEAT);
        assert_eq!(f.error_bits(1, 1.6), 0);
        assert!(f.temperature(2, 2.0).unwrap() >= 70.0);
    }
}
