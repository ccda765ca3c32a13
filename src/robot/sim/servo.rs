//! An STS3215-like position servo, independent of any world: a goal position, a first-order
//! position loop (the lag) limited in velocity and acceleration, readings quantised to the
//! encoder (4096 steps per turn) with small seeded noise, and a simple thermal / load model.
//! Units are the caller's (degrees for arm joints, 0–100 for the gripper, raw steps for a bus
//! emulator): `units_per_step` converts.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg32;

/// Encoder resolution of the STS3215.
pub const STEPS_PER_TURN: f64 = 4096.0;

/// Dynamics of one servo, in the caller's units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoParams {
    /// Maximum speed, units per second.
    pub max_velocity: f64,
    /// Maximum acceleration, units per second².
    pub max_acceleration: f64,
    /// Time constant of the position loop, seconds (the lag).
    pub time_constant: f64,
    /// Size of one encoder step in the caller's units.
    pub units_per_step: f64,
    /// Standard deviation of the reading noise, in encoder steps.
    pub noise_steps: f64,
    /// Seed of the noise generator.
    pub seed: u64,
}

impl ServoParams {
    /// An SO-101 arm joint in degrees (0.0879°/step; ~270 °/s no-load at 12 V).
    pub fn sts3215_degrees(seed: u64) -> Self {
        ServoParams {
            max_velocity: 240.0,
            max_acceleration: 2400.0,
            time_constant: 0.06,
            units_per_step: 360.0 / STEPS_PER_TURN,
            noise_steps: 0.6,
            seed,
        }
    }

    /// The SO-101 gripper in LeRobot's 0–100 range (its calibrated range spans ~1450 steps).
    pub fn sts3215_gripper(seed: u64) -> Self {
        ServoParams {
            max_velocity: 250.0,
            max_acceleration: 3000.0,
            time_constant: 0.05,
            units_per_step: 100.0 / 1448.0,
            noise_steps: 0.6,
            seed,
        }
    }
}

impl ServoParams {
    /// The same dynamics expressed in raw encoder steps (`units_per_step = 1.0`), as a bus
    /// emulator needs them; `noise_steps` and `seed` are kept.
    pub fn in_steps(&self) -> ServoParams {
        let k = 1.0 / self.units_per_step;
        ServoParams {
            max_velocity: self.max_velocity * k,
            max_acceleration: self.max_acceleration * k,
            time_constant: self.time_constant,
            units_per_step: 1.0,
            noise_steps: self.noise_steps,
            seed: self.seed,
        }
    }
}

/// One simulated position servo.
#[derive(Debug, Clone)]
pub struct ServoModel {
    params: ServoParams,
    goal: f64,
    position: f64,
    velocity: f64,
    torque: bool,
    /// Lower bound an object in the way imposes (e.g. a gripper closing on a bottle).
    blocked_below: Option<f64>,
    load_pct: f64,
    temperature_c: f64,
    rng: Pcg32,
}

impl ServoModel {
    pub fn new(params: ServoParams) -> Self {
        ServoModel {
            params,
            goal: 0.0,
            position: 0.0,
            velocity: 0.0,
            torque: true,
            blocked_below: None,
            load_pct: 0.0,
            temperature_c: 30.0,
            rng: Pcg32::seed_from_u64(params.seed),
        }
    }

    pub fn params(&self) -> &ServoParams {
        &self.params
    }

    /// Put the servo at `position` at rest, goal included.
    pub fn reset(&mut self, position: f64) {
        self.position = position;
        self.goal = position;
        self.velocity = 0.0;
        self.load_pct = 0.0;
        self.blocked_below = None;
    }

    /// Reseed the reading noise.
    pub fn reseed(&mut self, seed: u64) {
        self.rng = Pcg32::seed_from_u64(seed);
    }

    pub fn set_goal(&mut self, goal: f64) {
        self.goal = goal;
    }

    pub fn goal(&self) -> f64 {
        self.goal
    }

    pub fn set_torque(&mut self, enabled: bool) {
        self.torque = enabled;
    }

    pub fn torque(&self) -> bool {
        self.torque
    }

    /// An obstacle stops the servo from moving below `limit` (None clears it).
    pub fn block_below(&mut self, limit: Option<f64>) {
        self.blocked_below = limit;
    }

    /// Advance the dynamics by `dt` seconds.
    pub fn step(&mut self, dt: f64) {
        let p = &self.params;
        if !self.torque {
            // Unpowered: the joint coasts to a stop (friction), no restoring force.
            self.velocity *= (-dt / 0.05).exp();
            self.position += self.velocity * dt;
            self.load_pct = 0.0;
            self.cool(dt, 0.0);
            return;
        }
        let wanted =
            ((self.goal - self.position) / p.time_constant).clamp(-p.max_velocity, p.max_velocity);
        let dv_max = p.max_acceleration * dt;
        let dv = (wanted - self.velocity).clamp(-dv_max, dv_max);
        self.velocity += dv;
        self.position += self.velocity * dt;
        let mut stalled = false;
        if let Some(limit) = self.blocked_below {
            if self.position < limit {
                self.position = limit;
                self.velocity = 0.0;
                stalled = self.goal < limit;
            }
        }
        let effort = if stalled {
            ((limit_gap(self.goal, self.blocked_below) / (p.max_velocity * p.time_constant))
                * 100.0)
                .clamp(20.0, 70.0)
        } else {
            (dv / dv_max.max(1e-9)).abs() * 25.0 + (self.velocity / p.max_velocity).abs() * 10.0
        };
        let sign = if self.goal >= self.position {
            1.0
        } else {
            -1.0
        };
        self.load_pct = sign * effort;
        self.cool(dt, effort);
    }

    fn cool(&mut self, dt: f64, effort: f64) {
        // First-order thermal model: ambient 30 °C, +0.25 °C per % sustained effort.
        let target = 30.0 + 0.25 * effort;
        self.temperature_c += (target - self.temperature_c) * (dt / 120.0).min(1.0);
    }

    /// True position (not quantised).
    pub fn true_position(&self) -> f64 {
        self.position
    }

    /// The encoder reading: quantised to the step size, with seeded noise.
    pub fn position(&mut self) -> f64 {
        let p = self.params;
        let noise: f64 = if p.noise_steps > 0.0 {
            // Sum of two uniforms: a cheap bell-shaped noise with the requested deviation.
            let u: f64 = self.rng.random::<f64>() + self.rng.random::<f64>() - 1.0;
            u * p.noise_steps * 2.449
        } else {
            0.0
        };
        let steps = (self.position / p.units_per_step + noise).round();
        steps * p.units_per_step
    }

    /// Velocity reading, units per second (quantised to one step per second).
    pub fn velocity(&self) -> f64 {
        (self.velocity / self.params.units_per_step).round() * self.params.units_per_step
    }

    /// Load as a signed percentage of the maximum torque.
    pub fn load_pct(&self) -> f64 {
        self.load_pct
    }

    pub fn temperature_c(&self) -> f64 {
        self.temperature_c
    }
}

fn limit_gap(goal: f64, limit: Option<f64>) -> f64 {
    limit.map(|l| (l - goal).max(0.0)).unwrap_or(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn servo() -> ServoModel {
        let mut s = ServoModel::new(ServoParams::sts3215_degrees(7));
        s.reset(0.0);
        s
    }

    #[test]
    fn reaches_goal_with_lag_and_speed_limit() {
        let mut s = servo();
        s.set_goal(90.0);
        let dt = 1.0 / 240.0;
        for _ in 0..24 {
            s.step(dt);
        }
        // 0.1 s: bounded by the speed limit (≤ 24°) and clearly moving.
        assert!(
            s.true_position() > 5.0 && s.true_position() <= 24.0,
            "{}",
            s.true_position()
        );
        for _ in 0..240 {
            s.step(dt);
        }
        assert!((s.true_position() - 90.0).abs() < 0.05);
    }

    #[test]
    fn readings_are_quantised_to_4096_steps_per_turn() {
        let mut s = servo();
        s.reset(10.0);
        let step = 360.0 / 4096.0;
        for _ in 0..50 {
            let r = s.position();
            let k = r / step;
            assert!((k - k.round()).abs() < 1e-9);
            assert!((r - 10.0).abs() < 4.0 * step, "{r}");
        }
    }

    #[test]
    fn same_seed_same_noise() {
        let mut a = servo();
        let mut b = servo();
        let ra: Vec<f64> = (0..20).map(|_| a.position()).collect();
        let rb: Vec<f64> = (0..20).map(|_| b.position()).collect();
        assert_eq!(ra, rb);
    }

    #[test]
    fn dynamics_in_steps_match_the_dynamics_in_degrees() {
        let deg = ServoParams::sts3215_degrees(3);
        let steps = deg.in_steps();
        assert_eq!(steps.units_per_step, 1.0);
        let k = STEPS_PER_TURN / 360.0;
        assert!((steps.max_velocity - deg.max_velocity * k).abs() < 1e-9);
        let (mut a, mut b) = (ServoModel::new(deg), ServoModel::new(steps));
        a.reset(0.0);
        b.reset(0.0);
        a.set_goal(45.0);
        b.set_goal(45.0 * k);
        for _ in 0..60 {
            a.step(1.0 / 240.0);
            b.step(1.0 / 240.0);
            assert!((a.true_position() * k - b.true_position()).abs() < 1e-6);
        }
    }

    #[test]
    fn blocked_servo_stalls_and_reports_load() {
        let mut s = ServoModel::new(ServoParams::sts3215_gripper(1));
        s.reset(80.0);
        s.block_below(Some(35.0));
        s.set_goal(0.0);
        for _ in 0..240 {
            s.step(1.0 / 240.0);
        }
        assert!((s.true_position() - 35.0).abs() < 1e-9);
        assert!(s.load_pct() < -19.0, "{}", s.load_pct());
    }
}
