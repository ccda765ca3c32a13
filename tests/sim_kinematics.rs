//! Forward kinematics against every URDF test vector of servo_spec.md §6 (≤ 1 mm), the tool
//! orientation vectors, and IK round trips over the workspace the tasks use.

use pact::robot::sim::kinematics::{forward, inverse, tool_pitch_deg, IkGoal};

const VECTORS: [([f64; 5], [f64; 3]); 8] = [
    ([0.0, 0.0, 0.0, 0.0, 0.0], [0.39136, -0.00001, 0.22647]),
    ([90.0, 0.0, 0.0, 0.0, 0.0], [0.03883, -0.35253, 0.22647]),
    ([0.0, 90.0, 0.0, 0.0, 0.0], [0.17910, -0.00001, -0.20553]),
    ([0.0, -90.0, 0.0, 0.0, 0.0], [-0.04064, -0.00001, 0.43873]),
    ([0.0, 0.0, 90.0, 0.0, 0.0], [0.09453, -0.00001, -0.06496]),
    ([0.0, 0.0, 0.0, 90.0, 0.0], [0.22423, -0.00001, 0.07514]),
    (
        [10.0, -20.0, 30.0, -40.0, 50.0],
        [0.32579, -0.05681, 0.28876],
    ),
    (
        [-45.0, 30.0, -60.0, 20.0, -90.0],
        [0.30344, 0.27553, 0.29986],
    ),
];

#[test]
fn tool_tip_matches_every_urdf_vector_within_1mm() {
    for (q, want) in VECTORS {
        let got = forward(&q, 0.0).tool.pos;
        let err =
            ((got[0] - want[0]).powi(2) + (got[1] - want[1]).powi(2) + (got[2] - want[2]).powi(2))
                .sqrt();
        assert!(
            err <= 1e-3,
            "q={q:?}: got {got:?}, want {want:?} ({:.2} mm)",
            err * 1e3
        );
    }
}

#[test]
fn zero_pose_tool_frame_is_at_the_documented_point() {
    let p = forward(&[0.0; 5], 0.0).tool.pos;
    assert!(
        (p[0] - 0.3914).abs() < 1e-3 && p[1].abs() < 1e-3 && (p[2] - 0.2265).abs() < 1e-3,
        "{p:?}"
    );
}

#[test]
fn tool_rotations_match_the_urdf_vectors() {
    let cases: [([f64; 5], [[f64; 3]; 3]); 4] = [
        (
            [0.0; 5],
            [
                [0.0, 0.0, 1.0],
                [0.0487, 0.9988, 0.0],
                [-0.9988, 0.0487, 0.0],
            ],
        ),
        (
            [90.0, 0.0, 0.0, 0.0, 0.0],
            [
                [0.0487, 0.9988, 0.0],
                [0.0, 0.0, -1.0],
                [-0.9988, 0.0487, 0.0],
            ],
        ),
        (
            [10.0, -20.0, 30.0, -40.0, 50.0],
            [
                [0.2071, 0.4793, 0.8529],
                [-0.7817, 0.6053, -0.1504],
                [-0.5883, -0.6355, 0.5],
            ],
        ),
        (
            [-45.0, 30.0, -60.0, 20.0, -90.0],
            [
                [-0.7122, -0.0882, 0.6964],
                [0.7003, -0.1571, 0.6964],
                [0.0479, 0.9836, 0.1737],
            ],
        ),
    ];
    for (q, want) in cases {
        let r = forward(&q, 0.0).tool.rot;
        for i in 0..3 {
            for j in 0..3 {
                assert!(
                    (r[i][j] - want[i][j]).abs() < 2e-3,
                    "q={q:?} R[{i}][{j}] = {} want {}",
                    r[i][j],
                    want[i][j]
                );
            }
        }
    }
}

#[test]
fn every_link_frame_is_at_the_documented_joint_origin() {
    let want = [
        [0.03884, 0.0, 0.0624],
        [0.06923, -0.01828, 0.11660],
        [0.09723, -0.01828, 0.22917],
        [0.23213, -0.01828, 0.23437],
        [0.29323, -0.00018, 0.23437],
    ];
    let f = forward(&[0.0; 5], 0.0);
    for (k, w) in want.iter().enumerate() {
        let p = f.links[k].pos;
        for a in 0..3 {
            assert!((p[a] - w[a]).abs() < 1e-3, "link {k}: {p:?} vs {w:?}");
        }
    }
}

#[test]
fn ik_reaches_the_task_workspace_pointing_down_and_level() {
    for &(x, y, z, pitch, offset) in &[
        (0.27, 0.10, 0.10, 30.0, 0.075),
        (0.25, -0.10, 0.03, 42.0, 0.075),
        (0.28, 0.10, 0.19, 10.0, 0.075),
        (0.24, 0.03, -0.004, 78.0, 0.045),
        (0.30, -0.05, -0.004, 78.0, 0.045),
        (0.20, 0.10, 0.05, 82.0, 0.0),
        (0.19, -0.10, 0.10, 82.0, 0.0),
    ] {
        let goal = IkGoal {
            target: [x, y, z],
            pitch_deg: pitch,
            offset,
            roll_deg: 0.0,
        };
        let q = inverse(&goal, &[0.0, 0.0, 45.0, 45.0, 0.0]).unwrap_or_else(|e| panic!("{e}"));
        let f = forward(&q, 0.0);
        let zax = f.tool.axis(2);
        for ((p, z), t) in f.tool.pos.iter().zip(zax.iter()).zip(goal.target.iter()) {
            assert!((p + offset * z - t).abs() < 1.5e-3, "{goal:?}: {q:?}");
        }
        assert!((tool_pitch_deg(&f.tool) - pitch).abs() < 8.0);
    }
}
