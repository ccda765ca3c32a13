//! SO-101 kinematics from the URDF table (`so101_new_calib.urdf`): forward kinematics of every
//! link frame and the gripper tip, and a damped least-squares inverse kinematics for a tool
//! point with a requested pitch. Angles at this API are LeRobot DEGREES (URDF angle =
//! deg2rad(value)); lengths are metres in `base_link` (z up, the arm reaches along +x).

/// A 3-vector in metres.
pub type Vec3 = [f64; 3];

/// A rigid transform: rotation (row-major 3×3) and translation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub rot: [[f64; 3]; 3],
    pub pos: Vec3,
}

impl Pose {
    pub const IDENTITY: Pose = Pose {
        rot: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        pos: [0.0, 0.0, 0.0],
    };

    /// URDF `origin`: translation `xyz`, fixed-axis `rpy` (R = Rz(y)·Ry(p)·Rx(r)).
    pub fn from_xyz_rpy(xyz: Vec3, rpy: Vec3) -> Pose {
        let (sr, cr) = rpy[0].sin_cos();
        let (sp, cp) = rpy[1].sin_cos();
        let (sy, cy) = rpy[2].sin_cos();
        Pose {
            rot: [
                [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                [-sp, cp * sr, cp * cr],
            ],
            pos: xyz,
        }
    }

    /// Rotation about the local z axis by `angle` radians.
    pub fn rot_z(angle: f64) -> Pose {
        let (s, c) = angle.sin_cos();
        Pose {
            rot: [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]],
            pos: [0.0; 3],
        }
    }

    /// `self · other`.
    pub fn then(&self, other: &Pose) -> Pose {
        let a = &self.rot;
        let b = &other.rot;
        let mut rot = [[0.0; 3]; 3];
        for (i, row) in rot.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
            }
        }
        Pose {
            rot,
            pos: self.apply(other.pos),
        }
    }

    /// Transform a point.
    pub fn apply(&self, p: Vec3) -> Vec3 {
        let r = &self.rot;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + self.pos[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + self.pos[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + self.pos[2],
        ]
    }

    /// Local axis `i` (0 = x, 1 = y, 2 = z) expressed in the parent frame.
    pub fn axis(&self, i: usize) -> Vec3 {
        [self.rot[0][i], self.rot[1][i], self.rot[2][i]]
    }
}

/// One URDF joint: parent → joint frame origin; every joint rotates about its local z.
struct UrdfJoint {
    xyz: Vec3,
    rpy: Vec3,
}

/// The five arm joints and the gripper joint, in bus order (`so101_new_calib.urdf`). The
/// URDF's printed values (3.14159, 1.5708) are kept verbatim so FK matches its test vectors.
#[allow(clippy::approx_constant)]
const JOINTS: [UrdfJoint; 6] = [
    UrdfJoint {
        xyz: [0.0388353, -8.97657e-09, 0.0624],
        rpy: [3.14159, 4.18253e-17, -3.14159],
    },
    UrdfJoint {
        xyz: [-0.0303992, -0.0182778, -0.0542],
        rpy: [-1.5708, -1.5708, 0.0],
    },
    UrdfJoint {
        xyz: [-0.11257, -0.028, 1.73763e-16],
        rpy: [-3.63608e-16, 8.74301e-16, 1.5708],
    },
    UrdfJoint {
        xyz: [-0.1349, 0.0052, 3.62355e-17],
        rpy: [4.02456e-15, 8.67362e-16, -1.5708],
    },
    UrdfJoint {
        xyz: [5.55112e-17, -0.0611, 0.0181],
        rpy: [1.5708, 0.0486795, 3.14159],
    },
    UrdfJoint {
        xyz: [0.0202, 0.0188, -0.0234],
        rpy: [1.5708, -5.24284e-08, -1.41553e-15],
    },
];

/// Fixed `gripper_frame_joint`: gripper_link → gripper_frame_link (the tool tip).
#[allow(clippy::approx_constant)]
const TOOL: UrdfJoint = UrdfJoint {
    xyz: [-0.0079, -0.000218121, -0.0981274],
    rpy: [0.0, 3.14159, 0.0],
};

/// URDF joint limits in degrees for the five arm joints (gripper handled in 0–100 units).
pub const ARM_LIMITS_DEG: [(f64, f64); 5] = [
    (-110.0, 110.0),
    (-100.0, 100.0),
    (-96.8, 96.8),
    (-95.0, 95.0),
    (-157.2, 162.8),
];

/// Moving-jaw angle (radians) for a LeRobot gripper value (0 = closed … 100 = open).
pub fn gripper_angle_rad(gripper: f64) -> f64 {
    let g = gripper.clamp(0.0, 100.0) / 100.0;
    (-10.0 + 110.0 * g).to_radians()
}

/// Frames of every link of the arm for one joint vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmFrames {
    /// shoulder, upper_arm, lower_arm, wrist, gripper, moving_jaw link frames in `base_link`.
    pub links: [Pose; 6],
    /// `gripper_frame_link`: the tool tip; its z axis points out of the gripper.
    pub tool: Pose,
}

impl ArmFrames {
    /// Joint origins (= link frame origins) plus the tool tip, base to tip.
    pub fn chain_points(&self) -> [Vec3; 7] {
        let mut out = [[0.0; 3]; 7];
        for (o, l) in out.iter_mut().zip(self.links.iter()) {
            *o = l.pos;
        }
        out[6] = self.tool.pos;
        out
    }
}

/// Forward kinematics: `joints_deg` = (pan, lift, elbow, wrist_flex, wrist_roll) in LeRobot
/// degrees and `gripper` in 0–100.
pub fn forward(joints_deg: &[f64; 5], gripper: f64) -> ArmFrames {
    let mut links = [Pose::IDENTITY; 6];
    let mut frame = Pose::IDENTITY;
    for i in 0..6 {
        let j = &JOINTS[i];
        let angle = if i < 5 {
            joints_deg[i].to_radians()
        } else {
            gripper_angle_rad(gripper)
        };
        let parent = if i == 5 { links[4] } else { frame };
        let f = parent
            .then(&Pose::from_xyz_rpy(j.xyz, j.rpy))
            .then(&Pose::rot_z(angle));
        links[i] = f;
        if i < 5 {
            frame = f;
        }
    }
    let tool = links[4].then(&Pose::from_xyz_rpy(TOOL.xyz, TOOL.rpy));
    ArmFrames { links, tool }
}

/// Tool tip position only.
pub fn tip_position(joints_deg: &[f64; 5]) -> Vec3 {
    forward(joints_deg, 0.0).tool.pos
}

/// Pitch of the tool axis below the horizontal, degrees (90 = pointing straight down).
pub fn tool_pitch_deg(tool: &Pose) -> f64 {
    let z = tool.axis(2);
    (-z[2]).clamp(-1.0, 1.0).asin().to_degrees()
}

/// An inverse-kinematics goal: put the point `offset` metres along the tool axis from the tip at
/// `target`, with the tool axis `pitch_deg` below the horizontal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkGoal {
    pub target: Vec3,
    pub pitch_deg: f64,
    pub offset: f64,
    /// Wrist roll to hold, degrees.
    pub roll_deg: f64,
}

/// The IK solver did not reach the goal.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("target ({x:.3}, {y:.3}, {z:.3}) m at pitch {pitch:.0}° is out of reach (residual {residual_mm:.1} mm incl. pitch)")]
pub struct IkError {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub pitch: f64,
    pub residual_mm: f64,
}

/// Metres of residual per radian of pitch error.
const PITCH_WEIGHT: f64 = 0.03;
/// Accepted IK position error, metres, and pitch error, degrees.
const IK_POS_TOL: f64 = 1e-3;
const IK_PITCH_TOL_DEG: f64 = 8.0;

fn ik_residual(q: &[f64; 5], goal: &IkGoal) -> [f64; 4] {
    let f = forward(q, 0.0);
    let z = f.tool.axis(2);
    let p = f.tool.pos;
    let e = [
        p[0] + goal.offset * z[0] - goal.target[0],
        p[1] + goal.offset * z[1] - goal.target[1],
        p[2] + goal.offset * z[2] - goal.target[2],
    ];
    // Pitch error weighted as 0.03 m per radian: position first, the pitch gives way a little
    // at the edge of the workspace.
    let pitch = (-z[2]).clamp(-1.0, 1.0).asin();
    [
        e[0],
        e[1],
        e[2],
        PITCH_WEIGHT * (pitch - goal.pitch_deg.to_radians()),
    ]
}

/// Damped least-squares IK on pan, lift, elbow and wrist flex, starting from `seed`.
/// Returns joints in degrees (wrist roll = `goal.roll_deg`) within the URDF limits.
pub fn inverse(goal: &IkGoal, seed: &[f64; 5]) -> Result<[f64; 5], IkError> {
    // The caller's seed first (keeps trajectories continuous), then a few standard postures.
    let mut best = solve_from(goal, seed);
    for alt in [
        [0.0, 0.0, 45.0, 45.0, 0.0],
        [0.0, -40.0, 60.0, 60.0, 0.0],
        [0.0, 30.0, 20.0, 40.0, 0.0],
    ] {
        if best.is_ok() {
            break;
        }
        if let Ok(q) = solve_from(goal, &alt) {
            best = Ok(q);
        }
    }
    best
}

#[allow(clippy::needless_range_loop)]
fn solve_from(goal: &IkGoal, seed: &[f64; 5]) -> Result<[f64; 5], IkError> {
    let mut q = *seed;
    q[4] = goal.roll_deg;
    // The pan joint rotates about −z through the pan axis at x = 0.0388: aim it directly.
    q[0] = (-(goal.target[1]).atan2(goal.target[0] - 0.0388353))
        .to_degrees()
        .clamp(ARM_LIMITS_DEG[0].0, ARM_LIMITS_DEG[0].1);
    let mut r = ik_residual(&q, goal);
    for _ in 0..60 {
        let norm = r.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm < 1e-5 {
            break;
        }
        // Numerical Jacobian (4 residuals × 4 joints), degrees.
        let h = 1e-3;
        let mut jac = [[0.0; 4]; 4];
        for j in 0..4 {
            let mut qh = q;
            qh[j] += h;
            let rh = ik_residual(&qh, goal);
            for i in 0..4 {
                jac[i][j] = (rh[i] - r[i]) / h;
            }
        }
        // (JᵀJ + λ²I) dq = −Jᵀr
        let lambda2 = 1e-11;
        let mut a = [[0.0; 4]; 4];
        let mut b = [0.0; 4];
        for i in 0..4 {
            for j in 0..4 {
                a[i][j] = (0..4).map(|k| jac[k][i] * jac[k][j]).sum::<f64>();
            }
            a[i][i] += lambda2;
            b[i] = -(0..4).map(|k| jac[k][i] * r[k]).sum::<f64>();
        }
        let Some(dq) = solve4(a, b) else { break };
        let step = dq.iter().map(|v| v.abs()).fold(0.0, f64::max);
        let scale = if step > 20.0 { 20.0 / step } else { 1.0 };
        for j in 0..4 {
            q[j] = (q[j] + dq[j] * scale).clamp(ARM_LIMITS_DEG[j].0, ARM_LIMITS_DEG[j].1);
        }
        r = ik_residual(&q, goal);
    }
    let pos_err = (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt();
    let pitch_err = (r[3] / PITCH_WEIGHT).abs().to_degrees();
    if pos_err > IK_POS_TOL || pitch_err > IK_PITCH_TOL_DEG {
        let residual = pos_err + (r[3]).abs();
        return Err(IkError {
            x: goal.target[0],
            y: goal.target[1],
            z: goal.target[2],
            pitch: goal.pitch_deg,
            residual_mm: residual * 1000.0,
        });
    }
    Ok(q)
}

/// Gaussian elimination with partial pivoting for a 4×4 system.
#[allow(clippy::needless_range_loop)]
fn solve4(mut a: [[f64; 4]; 4], mut b: [f64; 4]) -> Option<[f64; 4]> {
    for c in 0..4 {
        let p = (c..4).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c].abs() < 1e-12 {
            return None;
        }
        a.swap(c, p);
        b.swap(c, p);
        for r in c + 1..4 {
            let f = a[r][c] / a[c][c];
            for k in c..4 {
                a[r][k] -= f * a[c][k];
            }
            b[r] -= f * b[c];
        }
    }
    let mut x = [0.0; 4];
    for r in (0..4).rev() {
        let s: f64 = (r + 1..4).map(|k| a[r][k] * x[k]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ik_round_trips_through_fk() {
        let goal = IkGoal {
            target: [0.2, -0.08, 0.06],
            pitch_deg: 85.0,
            offset: 0.0,
            roll_deg: 0.0,
        };
        let q = inverse(&goal, &[0.0, 0.0, 45.0, 45.0, 0.0]).unwrap();
        let f = forward(&q, 0.0);
        for k in 0..3 {
            assert!(
                (f.tool.pos[k] - goal.target[k]).abs() < 1e-3,
                "{:?}",
                f.tool.pos
            );
        }
        assert!(
            (tool_pitch_deg(&f.tool) - 85.0).abs() < 0.5,
            "{q:?} pitch {}",
            tool_pitch_deg(&f.tool)
        );
    }

    #[test]
    fn ik_rejects_unreachable_target() {
        let goal = IkGoal {
            target: [0.9, 0.0, 0.2],
            pitch_deg: 0.0,
            offset: 0.0,
            roll_deg: 0.0,
        };
        assert!(inverse(&goal, &[0.0; 5]).is_err());
    }
}
