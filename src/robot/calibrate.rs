//! The calibration procedure as LeRobot runs it, as steps a front end drives: reset the
//! motors' calibration registers, half-turn homing (the pose in the middle of every range reads
//! 2047), range recording while the user moves each joint, a direction check, and the
//! resulting calibration file.

use super::calibration::{
    half_turn_offset_dynamixel, half_turn_offset_feetech, Calibration, MotorCalibration,
};
use super::protocol::Protocol;
use super::serial_arm::SerialArm;
use super::{RobotError, JOINT_NAMES, NUM_JOINTS};

/// Joints LeRobot treats as full-turn (range forced to 0..4095) for an arm kind.
pub fn full_turn_joints(kind: &str) -> &'static [usize] {
    if kind.starts_with("koch") {
        &[0, 4]
    } else {
        &[4]
    }
}

/// Drive modes LeRobot records (the Koch leader reverses elbow_flex in the servo).
pub fn drive_modes(kind: &str) -> [i64; NUM_JOINTS] {
    if kind == "koch_leader" {
        [0, 0, 1, 0, 0, 0]
    } else {
        [0; NUM_JOINTS]
    }
}

/// Write Homing_Offset 0 and limits 0..4095 on every motor (torque off first).
pub fn reset_calibration(arm: &mut SerialArm) -> Result<(), RobotError> {
    let kind = arm.spec().kind;
    let identity = build(
        kind,
        arm.spec().ids,
        &[0; NUM_JOINTS],
        &[(0, 4095); NUM_JOINTS],
    );
    arm.set_calibration(identity)?;
    arm.write_calibration()
}

/// Half-turn homing: read raw positions (after a reset) and return the offsets that make the
/// present pose read 2047. Fails naming the motor when an offset does not fit.
pub fn half_turn_offsets(
    protocol: Protocol,
    raw: &[i32; NUM_JOINTS],
) -> Result<[i64; NUM_JOINTS], RobotError> {
    let mut out = [0; NUM_JOINTS];
    for j in 0..NUM_JOINTS {
        out[j] = match protocol {
            Protocol::Feetech => half_turn_offset_feetech(JOINT_NAMES[j], raw[j] as i64)
                .map_err(|e| RobotError::Config(e.to_string()))?,
            Protocol::Dynamixel => half_turn_offset_dynamixel(raw[j] as i64),
        };
    }
    Ok(out)
}

/// Running min / max of every joint while the user moves the arm.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeRecorder {
    pub min: [i32; NUM_JOINTS],
    pub max: [i32; NUM_JOINTS],
}

impl RangeRecorder {
    pub fn new(start: &[i32; NUM_JOINTS]) -> RangeRecorder {
        RangeRecorder {
            min: *start,
            max: *start,
        }
    }
    pub fn update(&mut self, raw: &[i32; NUM_JOINTS]) {
        for (j, r) in raw.iter().enumerate() {
            self.min[j] = self.min[j].min(*r);
            self.max[j] = self.max[j].max(*r);
        }
    }
    /// Ranges per joint, full-turn joints forced to 0..4095; an unmoved joint is an error.
    pub fn ranges(&self, full_turn: &[usize]) -> Result<[(i64, i64); NUM_JOINTS], RobotError> {
        let mut out = [(0, 0); NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            out[j] = if full_turn.contains(&j) {
                (0, 4095)
            } else if self.min[j] == self.max[j] {
                return Err(RobotError::Config(format!(
                    "motor `{}` did not move while recording ranges (min = max = {}); move every joint through its full range",
                    JOINT_NAMES[j], self.min[j]
                )));
            } else {
                (self.min[j] as i64, self.max[j] as i64)
            };
        }
        Ok(out)
    }
}

/// Direction check: the joint was moved "up"/positive, so its raw value must grow.
pub fn direction_ok(before: i32, after: i32) -> bool {
    after > before
}

/// The calibration file of a finished procedure.
pub fn build(
    kind: &str,
    ids: [u8; NUM_JOINTS],
    offsets: &[i64; NUM_JOINTS],
    ranges: &[(i64, i64); NUM_JOINTS],
) -> Calibration {
    let modes = drive_modes(kind);
    Calibration {
        motors: (0..NUM_JOINTS)
            .map(|j| {
                (
                    JOINT_NAMES[j].to_string(),
                    MotorCalibration {
                        id: ids[j] as i64,
                        drive_mode: modes[j],
                        homing_offset: offsets[j],
                        range_min: ranges[j].0,
                        range_max: ranges[j].1,
                    },
                )
            })
            .collect(),
        trailing_newline: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_and_ranges() {
        let raw = [0, 1000, 3000, 4094, 2047, 2048];
        assert_eq!(
            half_turn_offsets(Protocol::Feetech, &raw).unwrap(),
            [-2047, -1047, 953, 2047, 0, 1]
        );
        let e = half_turn_offsets(Protocol::Feetech, &[4095, 0, 0, 0, 0, 0])
            .unwrap_err()
            .to_string();
        assert!(e.contains("shoulder_pan"), "{e}");
        assert_eq!(
            half_turn_offsets(Protocol::Dynamixel, &raw).unwrap()[2],
            -953
        );
        let mut r = RangeRecorder::new(&[2047; 6]);
        r.update(&[1000, 3000, 2000, 2100, 2047, 2500]);
        r.update(&[3000, 1000, 2100, 1900, 2047, 2000]);
        let e = RangeRecorder::new(&[2047; 6])
            .ranges(&[4])
            .unwrap_err()
            .to_string();
        assert!(e.contains("shoulder_pan"), "{e}");
        let ranges = r.ranges(full_turn_joints("so101_follower")).unwrap();
        assert_eq!(ranges[0], (1000, 3000));
        assert_eq!(ranges[4], (0, 4095));
        let cal = build("koch_leader", [1, 2, 3, 4, 5, 6], &[0; 6], &ranges);
        assert_eq!(cal.get("elbow_flex").unwrap().drive_mode, 1);
        assert!(direction_ok(2000, 2100) && !direction_ok(2000, 1900));
    }
}
