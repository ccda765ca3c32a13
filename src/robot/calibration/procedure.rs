//! The calibration procedure as LeRobot runs it, as steps a front end drives: reset the
//! motors' calibration registers, half-turn homing (the pose in the middle of every range reads
//! 2047), range recording while the user moves each joint, a direction check, and the
//! resulting calibration file written into the motors and saved where LeRobot looks for it.
//!
//! [`Procedure`] is the one implementation: `pact calibrate` drives it from a plain terminal,
//! the control loop drives it for the console's Calibrate screen (through a
//! [`CalibrationBus`] the follower or leader hands out), and both show its [`ProcedureView`].

use std::path::{Path, PathBuf};

use crate::robot::calibration::{
    self, half_turn_offset_dynamixel, half_turn_offset_feetech, Calibration, CalibrationError,
    MotorCalibration,
};
use crate::robot::protocol::Protocol;
use crate::robot::serial_arm::{ArmSpec, SerialArm};
use crate::robot::{RobotError, JOINT_NAMES, NUM_JOINTS};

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
pub fn reset_calibration(arm: &mut dyn CalibrationBus) -> Result<(), RobotError> {
    let spec = arm.arm_spec();
    let identity = build(
        spec.kind,
        spec.ids,
        &[0; NUM_JOINTS],
        &[(0, 4095); NUM_JOINTS],
    );
    arm.apply_calibration(identity)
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

/// What the procedure needs from an arm on a servo bus.
pub trait CalibrationBus {
    /// The arm's description (kind, ids, protocol, calibration folders).
    fn arm_spec(&self) -> &ArmSpec;
    /// Raw Present_Position of every joint (after the motors' homing offset).
    fn read_raw(&mut self) -> Result<[i32; NUM_JOINTS], RobotError>;
    /// Use `calibration` in the driver and write it into the motors (torque goes off).
    fn apply_calibration(&mut self, calibration: Calibration) -> Result<(), RobotError>;
    /// The calibration the driver uses now.
    fn current_calibration(&self) -> Calibration;
}

impl CalibrationBus for SerialArm {
    fn arm_spec(&self) -> &ArmSpec {
        self.spec()
    }
    fn read_raw(&mut self) -> Result<[i32; NUM_JOINTS], RobotError> {
        self.read_raw_positions()
    }
    fn apply_calibration(&mut self, calibration: Calibration) -> Result<(), RobotError> {
        self.set_calibration(calibration)?;
        self.write_calibration()
    }
    fn current_calibration(&self) -> Calibration {
        self.calibration().clone()
    }
}

/// Where the calibration of arm `id` is saved: the existing file if there is one (under `dir`,
/// default LeRobot's calibration root), else LeRobot's newest folder layout for this arm.
pub fn calibration_path(dir: Option<&Path>, spec: &ArmSpec, id: &str) -> PathBuf {
    let root = dir
        .map(Path::to_path_buf)
        .unwrap_or_else(calibration::calibration_root);
    calibration::find(Some(&root), spec.device, spec.calibration_classes, id).unwrap_or_else(|_| {
        let mut c = calibration::candidate_paths(&root, spec.device, spec.calibration_classes, id);
        if c.is_empty() {
            root.join(format!("{id}.json"))
        } else {
            c.swap_remove(0)
        }
    })
}

/// Why a calibration step failed (the procedure stays at that step).
#[derive(Debug, thiserror::Error)]
pub enum ProcedureError {
    #[error(transparent)]
    Robot(#[from] RobotError),
    #[error(transparent)]
    File(#[from] CalibrationError),
    #[error("the calibration is finished; start a new one")]
    Finished,
}

/// The step the operator is at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// Move every joint to the middle of its range, then confirm.
    Homing,
    /// Move each joint through its full range, then confirm.
    Ranges,
    /// Move `joint` up / positive a little, then confirm: its raw ticks must grow.
    Direction { joint: usize },
    /// Written into the motors and saved.
    Done,
}

impl Step {
    /// What the operator must do now.
    pub fn instruction(&self) -> String {
        match self {
            Step::Homing => {
                "Move every joint to the MIDDLE of its range, then confirm (half-turn homing)."
                    .into()
            }
            Step::Ranges => {
                "Move each joint through its FULL range of motion, then confirm.".into()
            }
            Step::Direction { joint } => format!(
                "Direction check: move {} UP / positive a little, then confirm; the number must grow.",
                JOINT_NAMES[*joint]
            ),
            Step::Done => "Calibration written into the motors and saved.".into(),
        }
    }

    /// Step number of three (Done counts as 3).
    pub fn number(&self) -> usize {
        match self {
            Step::Homing => 1,
            Step::Ranges => 2,
            Step::Direction { .. } | Step::Done => 3,
        }
    }
}

/// One joint's direction check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DirectionCheck {
    pub before: i32,
    pub after: i32,
    /// The raw value grew (the joint's sign is right).
    pub ok: bool,
}

/// What a front end shows of the procedure.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcedureView {
    /// LeRobot arm type ("so101_follower").
    pub kind: String,
    /// Where the file is saved.
    pub path: PathBuf,
    pub step: Step,
    /// Live raw ticks per joint (newest reading).
    pub raw: [i32; NUM_JOINTS],
    /// Homing offsets once homing is done.
    pub offsets: Option<[i64; NUM_JOINTS]>,
    /// Recorded (min, max) raw ticks per joint, during and after the range step.
    pub ranges: Option<[(i64, i64); NUM_JOINTS]>,
    pub directions: [Option<DirectionCheck>; NUM_JOINTS],
    /// Whether the direction check runs.
    pub check_direction: bool,
    /// The last problem (a joint that did not move, a failed read), cleared on success.
    pub problem: Option<String>,
}

/// LeRobot's calibration procedure, one step at a time.
#[derive(Debug, Clone)]
pub struct Procedure {
    kind: &'static str,
    ids: [u8; NUM_JOINTS],
    protocol: Protocol,
    path: PathBuf,
    step: Step,
    raw: [i32; NUM_JOINTS],
    offsets: Option<[i64; NUM_JOINTS]>,
    recorder: Option<RangeRecorder>,
    ranges: Option<[(i64, i64); NUM_JOINTS]>,
    directions: [Option<DirectionCheck>; NUM_JOINTS],
    check_direction: bool,
    direction_before: i32,
    problem: Option<String>,
    /// The arm's calibration before the procedure reset it (written back on cancel).
    previous: Calibration,
}

impl Procedure {
    /// Reset the motors' calibration registers (torque off, offsets 0, limits 0..4095) and
    /// start at homing. `path` is where the finished file goes (see [`calibration_path`]).
    pub fn begin(
        arm: &mut dyn CalibrationBus,
        path: PathBuf,
        check_direction: bool,
    ) -> Result<Procedure, ProcedureError> {
        let spec = arm.arm_spec();
        let (kind, ids, protocol) = (spec.kind, spec.ids, spec.protocol);
        let previous = arm.current_calibration();
        reset_calibration(arm)?;
        let raw = arm.read_raw()?;
        Ok(Procedure {
            kind,
            ids,
            protocol,
            path,
            step: Step::Homing,
            raw,
            offsets: None,
            recorder: None,
            ranges: None,
            directions: [None; NUM_JOINTS],
            check_direction,
            direction_before: 0,
            problem: None,
            previous,
        })
    }

    /// Abandon the procedure: write the arm's previous calibration back into the motors
    /// (nothing is saved). After Done there is nothing to undo.
    pub fn cancel(&self, arm: &mut dyn CalibrationBus) -> Result<(), RobotError> {
        if self.step == Step::Done {
            return Ok(());
        }
        arm.apply_calibration(self.previous.clone())
    }

    pub fn step(&self) -> Step {
        self.step
    }

    /// Read the live ticks (call it every display tick); during the range step the reading
    /// also widens the recorded ranges. A failed read is kept as the problem and returned.
    pub fn poll(&mut self, arm: &mut dyn CalibrationBus) -> Result<[i32; NUM_JOINTS], RobotError> {
        if self.step == Step::Done {
            return Ok(self.raw);
        }
        match arm.read_raw() {
            Ok(raw) => {
                self.raw = raw;
                if let Some(r) = self.recorder.as_mut() {
                    r.update(&raw);
                }
                Ok(raw)
            }
            Err(e) => {
                self.problem = Some(format!("read failed: {e}"));
                Err(e)
            }
        }
    }

    /// The operator confirms the current step: homing writes the half-turn offsets, the range
    /// step checks every joint moved, each direction check is recorded, and after the last one
    /// the calibration is written into the motors and saved. On an error the step stays and
    /// [`ProcedureView::problem`] says why.
    pub fn confirm(&mut self, arm: &mut dyn CalibrationBus) -> Result<Step, ProcedureError> {
        let r = self.advance(arm);
        self.problem = r.as_ref().err().map(|e| e.to_string());
        r.map(|()| self.step)
    }

    fn advance(&mut self, arm: &mut dyn CalibrationBus) -> Result<(), ProcedureError> {
        match self.step {
            Step::Homing => {
                let mid = arm.read_raw()?;
                let offsets = half_turn_offsets(self.protocol, &mid)?;
                arm.apply_calibration(build(
                    self.kind,
                    self.ids,
                    &offsets,
                    &[(0, 4095); NUM_JOINTS],
                ))?;
                self.raw = arm.read_raw()?;
                self.offsets = Some(offsets);
                self.recorder = Some(RangeRecorder::new(&self.raw));
                self.step = Step::Ranges;
            }
            Step::Ranges => {
                let raw = arm.read_raw()?;
                let rec = self
                    .recorder
                    .get_or_insert_with(|| RangeRecorder::new(&raw));
                rec.update(&raw);
                let ranges = rec.ranges(full_turn_joints(self.kind))?;
                self.ranges = Some(ranges);
                self.recorder = None;
                self.raw = raw;
                if self.check_direction {
                    self.direction_before = raw[0];
                    self.step = Step::Direction { joint: 0 };
                } else {
                    self.finish(arm)?;
                }
            }
            Step::Direction { joint } => {
                let after = arm.read_raw()?[joint];
                let before = self.direction_before;
                self.directions[joint] = Some(DirectionCheck {
                    before,
                    after,
                    ok: direction_ok(before, after),
                });
                if joint + 1 < NUM_JOINTS {
                    self.direction_before = arm.read_raw()?[joint + 1];
                    self.step = Step::Direction { joint: joint + 1 };
                } else {
                    self.finish(arm)?;
                }
            }
            Step::Done => return Err(ProcedureError::Finished),
        }
        Ok(())
    }

    fn finish(&mut self, arm: &mut dyn CalibrationBus) -> Result<(), ProcedureError> {
        let cal = self.calibration().ok_or(ProcedureError::Finished)?;
        arm.apply_calibration(cal.clone())?;
        cal.save(&self.path)?;
        self.step = Step::Done;
        Ok(())
    }

    /// The calibration the procedure has arrived at (once the ranges are recorded).
    pub fn calibration(&self) -> Option<Calibration> {
        match (self.offsets, self.ranges) {
            (Some(o), Some(r)) => Some(build(self.kind, self.ids, &o, &r)),
            _ => None,
        }
    }

    /// Where the file is saved.
    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn view(&self) -> ProcedureView {
        let ranges = self.ranges.or_else(|| {
            self.recorder.as_ref().map(|r| {
                let mut out = [(0, 0); NUM_JOINTS];
                for (j, o) in out.iter_mut().enumerate() {
                    *o = (r.min[j] as i64, r.max[j] as i64);
                }
                out
            })
        });
        ProcedureView {
            kind: self.kind.to_string(),
            path: self.path.clone(),
            step: self.step,
            raw: self.raw,
            offsets: self.offsets,
            ranges,
            directions: self.directions,
            check_direction: self.check_direction,
            problem: self.problem.clone(),
        }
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

    /// Six STS3215s: present = shaft - homing offset, as the servo reports it.
    struct FakeArm {
        spec: ArmSpec,
        shaft: [i32; NUM_JOINTS],
        offsets: [i64; NUM_JOINTS],
        writes: usize,
    }

    impl CalibrationBus for FakeArm {
        fn arm_spec(&self) -> &ArmSpec {
            &self.spec
        }
        fn read_raw(&mut self) -> Result<[i32; NUM_JOINTS], RobotError> {
            Ok(std::array::from_fn(|j| {
                self.shaft[j] - self.offsets[j] as i32
            }))
        }
        fn apply_calibration(&mut self, c: Calibration) -> Result<(), RobotError> {
            for (j, (_, m)) in c.motors.iter().enumerate() {
                self.offsets[j] = m.homing_offset;
            }
            self.writes += 1;
            Ok(())
        }
        fn current_calibration(&self) -> Calibration {
            build(
                self.spec.kind,
                self.spec.ids,
                &self.offsets,
                &[(0, 4095); 6],
            )
        }
    }

    #[test]
    fn procedure_homes_records_ranges_checks_direction_and_saves() {
        let dir = tempfile::tempdir().unwrap();
        let spec = crate::robot::so_arm::follower(crate::robot::so_arm::SoVariant::So101, true);
        let path = calibration_path(Some(dir.path()), &spec, "arm");
        assert!(path.starts_with(dir.path()) && path.ends_with("arm.json"));
        let mut arm = FakeArm {
            spec,
            shaft: [1000, 1500, 2000, 2500, 3000, 3500],
            offsets: [7; NUM_JOINTS],
            writes: 0,
        };
        let mut p = Procedure::begin(&mut arm, path.clone(), true).unwrap();
        assert_eq!(
            (p.step(), arm.offsets, arm.writes),
            (Step::Homing, [0; 6], 1)
        );
        assert_eq!(p.confirm(&mut arm).unwrap(), Step::Ranges);
        // Homed: the middle pose reads 2047 on every joint.
        assert_eq!(p.poll(&mut arm).unwrap(), [2047; 6]);
        // Confirming before anything moved names the first unmoved joint and stays.
        let e = p.confirm(&mut arm).unwrap_err().to_string();
        assert!(e.contains("shoulder_pan"), "{e}");
        assert_eq!(p.step(), Step::Ranges);
        assert!(p.view().problem.unwrap().contains("shoulder_pan"));
        for (lo, hi) in [(-400, 300), (-200, 900)] {
            arm.shaft = std::array::from_fn(|j| [1000, 1500, 2000, 2500, 3000, 3500][j] + lo);
            p.poll(&mut arm).unwrap();
            arm.shaft = std::array::from_fn(|j| [1000, 1500, 2000, 2500, 3000, 3500][j] + hi);
            p.poll(&mut arm).unwrap();
        }
        assert_eq!(p.view().ranges.unwrap()[0], (2047 - 400, 2047 + 900));
        assert_eq!(p.confirm(&mut arm).unwrap(), Step::Direction { joint: 0 });
        assert!(p.view().problem.is_none());
        for j in 0..NUM_JOINTS {
            // Joint 2 is moved the wrong way: recorded, not fatal.
            arm.shaft[j] += if j == 2 { -50 } else { 50 };
            p.confirm(&mut arm).unwrap();
        }
        assert_eq!(p.step(), Step::Done);
        let v = p.view();
        assert_eq!(v.directions[2].map(|d| d.ok), Some(false));
        assert!(v
            .directions
            .iter()
            .enumerate()
            .all(|(j, d)| d.unwrap().ok == (j != 2)));
        let saved = Calibration::load(&path).unwrap();
        let m = saved.get("shoulder_pan").unwrap();
        assert_eq!(
            (m.homing_offset, m.range_min, m.range_max),
            (1000 - 2047, 1647, 2947)
        );
        // wrist_roll is full-turn.
        let w = saved.get("wrist_roll").unwrap();
        assert_eq!((w.range_min, w.range_max), (0, 4095));
        assert_eq!(arm.offsets[0], 1000 - 2047, "written into the motors");
        assert!(matches!(p.confirm(&mut arm), Err(ProcedureError::Finished)));

        // Cancelling half-way writes the previous calibration back.
        let before = arm.offsets;
        let p = Procedure::begin(&mut arm, dir.path().join("other.json"), false).unwrap();
        assert_eq!(arm.offsets, [0; 6]);
        p.cancel(&mut arm).unwrap();
        assert_eq!(arm.offsets, before);
        assert!(!dir.path().join("other.json").exists());
    }
}
