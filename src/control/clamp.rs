//! Goal clamping above the backend seam: joint limits, then `max_relative_target` measured from
//! the LAST OBSERVED position (the reading the loop already has, no extra bus read). On by
//! default and applied to the first command too, so arming never makes the arm jump.

use crate::robot::{clamp_to_limits, JointLimit, Joints, NUM_JOINTS};

/// The result of clamping one goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clamped {
    /// The goal to send.
    pub goal: Joints,
    /// Largest amount any joint was moved by the relative clamp (0 when none was).
    pub max_clip: f32,
}

/// Joint limits and the relative-step cap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalClamp {
    limits: [JointLimit; NUM_JOINTS],
    /// Maximum |goal − present| per tick; 0 disables the relative clamp.
    max_relative_target: f32,
}

impl GoalClamp {
    pub fn new(limits: [JointLimit; NUM_JOINTS], max_relative_target: f32) -> Self {
        GoalClamp {
            limits,
            max_relative_target,
        }
    }

    pub fn limits(&self) -> &[JointLimit; NUM_JOINTS] {
        &self.limits
    }

    /// Clamp `goal` to the joint limits, then to within `max_relative_target` of `present`.
    /// Limits come first: if the arm sits outside a limit, the goal moves toward the limit by
    /// at most the cap instead of jumping to it. Non-finite goal values hold the joint.
    pub fn apply(&self, goal: &Joints, present: &Joints) -> Clamped {
        let mut out = clamp_to_limits(goal, &self.limits);
        let mut max_clip = 0f32;
        for ((g, p), raw) in out.iter_mut().zip(present.iter()).zip(goal.iter()) {
            if !raw.is_finite() {
                *g = *p;
                continue;
            }
            if self.max_relative_target > 0.0 {
                let cap = self.max_relative_target;
                let diff = *g - *p;
                let safe = p + diff.clamp(-cap, cap);
                max_clip = max_clip.max((safe - *g).abs());
                *g = safe;
            }
        }
        Clamped {
            goal: out,
            max_clip,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits() -> [JointLimit; NUM_JOINTS] {
        let mut l = [JointLimit {
            min: -100.0,
            max: 100.0,
        }; NUM_JOINTS];
        l[5] = JointLimit {
            min: 0.0,
            max: 100.0,
        };
        l
    }

    #[test]
    fn relative_cap_is_measured_from_the_observed_position() {
        let c = GoalClamp::new(limits(), 10.0);
        let present = [0.0, 5.0, -5.0, 0.0, 0.0, 50.0];
        let goal = [30.0, 6.0, -40.0, 0.0, 0.0, 55.0];
        let r = c.apply(&goal, &present);
        assert_eq!(r.goal, [10.0, 6.0, -15.0, 0.0, 0.0, 55.0]);
        assert_eq!(r.max_clip, 25.0);
    }

    #[test]
    fn limits_apply_before_the_relative_cap() {
        let c = GoalClamp::new(limits(), 10.0);
        // The gripper is below its range: the goal moves toward the range by the cap only.
        let present = [95.0, 0.0, 0.0, 0.0, 0.0, -30.0];
        let goal = [150.0, 0.0, 0.0, 0.0, 0.0, 50.0];
        let r = c.apply(&goal, &present);
        assert_eq!(r.goal[0], 100.0);
        assert_eq!(r.goal[5], -20.0);
    }

    #[test]
    fn zero_disables_the_relative_cap_but_not_the_limits() {
        let c = GoalClamp::new(limits(), 0.0);
        let r = c.apply(&[150.0, -20.0, 0.0, 0.0, 0.0, 50.0], &[0.0; 6]);
        assert_eq!(r.goal, [100.0, -20.0, 0.0, 0.0, 0.0, 50.0]);
        assert_eq!(r.max_clip, 0.0);
    }

    #[test]
    fn non_finite_goals_hold_the_joint() {
        let c = GoalClamp::new(limits(), 10.0);
        let present = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let r = c.apply(&[f32::NAN, f32::INFINITY, 3.0, 4.0, 5.0, 6.0], &present);
        assert_eq!(r.goal, present);
    }
}
