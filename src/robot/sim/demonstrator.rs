//! The scripted demonstrator: the "operator" that moves the simulated leader arm. A task gives
//! a script of moves (free moves, straight tool-space lines, pauses, return to rest); the
//! demonstrator turns it into a joint trajectory by inverse kinematics, with human-like
//! variation drawn from the episode seed: overall and per-move speed, short hesitations, small
//! target scatter and a physiological tremor. The trajectory is sampled once at reset, so the
//! leader's reading depends only on the seed and the time.

use rand::Rng;
use rand_pcg::Pcg64;

use super::kinematics::{self, IkError, IkGoal, Vec3};
use crate::robot::{Joints, NUM_JOINTS};

/// One step of a task script. Positions are of the task's tool point (see
/// [`super::tasks::Task::tool_offset`]); pitch is the tool axis below the horizontal, degrees.
#[derive(Debug, Clone, PartialEq)]
pub enum Move {
    /// Joint-space move (smooth, any path) to the IK solution of a tool pose.
    Free {
        target: Vec3,
        pitch: f64,
        gripper: f64,
        duration: f64,
    },
    /// Straight line of the tool point (and linear pitch) from the previous pose.
    Line {
        target: Vec3,
        pitch: f64,
        gripper: f64,
        duration: f64,
    },
    /// Hold still.
    Pause { duration: f64 },
    /// Joint-space move back to the rest pose.
    Rest { duration: f64 },
}

/// Samples per second of the planned trajectory.
const RATE: f64 = 100.0;

/// A planned leader trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    samples: Vec<Joints>,
    tremor: [(f64, f64, f64); NUM_JOINTS],
}

fn min_jerk(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

impl Trajectory {
    /// Plan `script` from `rest` for a tool point `offset` metres along the tool axis, holding
    /// wrist roll `roll_deg`.
    pub fn plan(
        script: &[Move],
        rest: &Joints,
        offset: f64,
        roll_deg: f64,
        rng: &mut Pcg64,
    ) -> Result<Trajectory, IkError> {
        let speed: f64 = rng.random_range(0.9..1.12);
        let mut samples: Vec<Joints> = vec![*rest];
        let mut q: [f64; 5] = [0.0; 5];
        for (d, s) in q.iter_mut().zip(rest.iter()) {
            *d = *s as f64;
        }
        let mut grip = rest[5] as f64;
        // Last tool pose (target, pitch) if the previous move ended on one.
        let mut pose: Option<(Vec3, f64)> = None;
        let ik_seed = [0.0, 0.0, 45.0, 45.0, roll_deg];
        for m in script {
            let factor = speed * rng.random_range(0.93..1.07);
            match *m {
                Move::Pause { duration } => {
                    let n = (duration * factor * RATE).round() as usize;
                    let last = *samples.last().unwrap_or(rest);
                    samples.extend(std::iter::repeat_n(last, n));
                }
                Move::Rest { duration } => {
                    let from = (q, grip);
                    let n = ((duration * factor * RATE).round() as usize).max(1);
                    for k in 1..=n {
                        let s = min_jerk(k as f64 / n as f64);
                        let mut j: Joints = [0.0; NUM_JOINTS];
                        for i in 0..5 {
                            j[i] = lerp(from.0[i], rest[i] as f64, s) as f32;
                        }
                        j[5] = lerp(from.1, rest[5] as f64, s) as f32;
                        samples.push(j);
                    }
                    for (d, s) in q.iter_mut().zip(rest.iter()) {
                        *d = *s as f64;
                    }
                    grip = rest[5] as f64;
                    pose = None;
                }
                Move::Free {
                    target,
                    pitch,
                    gripper,
                    duration,
                } => {
                    let target = scatter(target, rng);
                    let goal = IkGoal {
                        target,
                        pitch_deg: pitch,
                        offset,
                        roll_deg,
                    };
                    let seed = if pose.is_some() { q } else { ik_seed };
                    let end = solve(&goal, &seed)?;
                    let n = ((duration * factor * RATE).round() as usize).max(1);
                    for k in 1..=n {
                        let s = min_jerk(k as f64 / n as f64);
                        let mut j: Joints = [0.0; NUM_JOINTS];
                        for i in 0..5 {
                            j[i] = lerp(q[i], end[i], s) as f32;
                        }
                        j[5] = lerp(grip, gripper, s) as f32;
                        samples.push(j);
                    }
                    q = end;
                    grip = gripper;
                    pose = Some((target, pitch));
                }
                Move::Line {
                    target,
                    pitch,
                    gripper,
                    duration,
                } => {
                    let target = scatter(target, rng);
                    let (from, from_pitch) = match pose {
                        Some(p) => p,
                        None => {
                            let f = kinematics::forward(&q, 0.0);
                            let z = f.tool.axis(2);
                            let p = f.tool.pos;
                            (
                                [
                                    p[0] + offset * z[0],
                                    p[1] + offset * z[1],
                                    p[2] + offset * z[2],
                                ],
                                kinematics::tool_pitch_deg(&f.tool),
                            )
                        }
                    };
                    let n = ((duration * factor * RATE).round() as usize).max(1);
                    let g0 = grip;
                    for k in 1..=n {
                        let s = min_jerk(k as f64 / n as f64);
                        let p = [
                            lerp(from[0], target[0], s),
                            lerp(from[1], target[1], s),
                            lerp(from[2], target[2], s),
                        ];
                        let goal = IkGoal {
                            target: p,
                            pitch_deg: lerp(from_pitch, pitch, s),
                            offset,
                            roll_deg,
                        };
                        q = solve(&goal, &q)?;
                        let mut j: Joints = [0.0; NUM_JOINTS];
                        for i in 0..5 {
                            j[i] = q[i] as f32;
                        }
                        grip = lerp(g0, gripper, s);
                        j[5] = grip as f32;
                        samples.push(j);
                    }
                    pose = Some((target, pitch));
                }
            }
            // A short hesitation now and then, as a person would.
            if !matches!(m, Move::Pause { .. }) && rng.random_bool(0.25) {
                let n = (rng.random_range(0.05..0.25) * RATE).round() as usize;
                let last = *samples.last().unwrap_or(rest);
                samples.extend(std::iter::repeat_n(last, n));
            }
        }
        let mut tremor = [(0.0, 0.0, 0.0); NUM_JOINTS];
        for t in tremor.iter_mut() {
            // (amplitude in degrees, frequency in Hz, phase)
            *t = (
                rng.random_range(0.08..0.2),
                rng.random_range(5.0..9.0),
                rng.random_range(0.0..std::f64::consts::TAU),
            );
        }
        Ok(Trajectory { samples, tremor })
    }

    /// A trajectory that holds `pose` (used when no script is planned).
    pub fn hold(pose: &Joints) -> Trajectory {
        Trajectory {
            samples: vec![*pose],
            tremor: [(0.0, 0.0, 0.0); NUM_JOINTS],
        }
    }

    /// Planned duration, seconds.
    pub fn duration(&self) -> f64 {
        (self.samples.len().saturating_sub(1)) as f64 / RATE
    }

    /// The leader's joints at time `t` since the episode start (holds the last pose after).
    pub fn at(&self, t: f64) -> Joints {
        let u = (t.max(0.0) * RATE).min((self.samples.len() - 1) as f64);
        let i = u.floor() as usize;
        let f = (u - i as f64) as f32;
        let a = self.samples[i];
        let b = self.samples[(i + 1).min(self.samples.len() - 1)];
        let mut out = [0.0; NUM_JOINTS];
        let moving = t < self.duration();
        for k in 0..NUM_JOINTS {
            out[k] = a[k] + (b[k] - a[k]) * f;
            if moving && k < 5 {
                let (amp, hz, ph) = self.tremor[k];
                out[k] += (amp * (std::f64::consts::TAU * hz * t + ph).sin()) as f32;
            }
        }
        out
    }
}

/// IK for a goal; where the requested tilt is out of reach a person tilts the tool a little
/// more (or less) instead, so nearby tilts are tried before giving up.
fn solve(goal: &IkGoal, seed: &[f64; 5]) -> Result<[f64; 5], IkError> {
    let first = kinematics::inverse(goal, seed);
    if first.is_ok() {
        return first;
    }
    for d in [6.0, -6.0, 12.0, -12.0, 18.0, 24.0, 30.0] {
        let g = IkGoal {
            pitch_deg: (goal.pitch_deg + d).min(90.0),
            ..*goal
        };
        if let Ok(q) = kinematics::inverse(&g, seed) {
            return Ok(q);
        }
    }
    first
}

/// A person does not hit the same spot twice: ±2 mm scatter on every target.
fn scatter(p: Vec3, rng: &mut Pcg64) -> Vec3 {
    [
        p[0] + rng.random_range(-0.002..0.002),
        p[1] + rng.random_range(-0.002..0.002),
        p[2] + rng.random_range(-0.001..0.001),
    ]
}
