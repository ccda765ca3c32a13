//! Drawing the SO-101: base, link capsules between the joint origins from forward kinematics,
//! joint hubs, the wrist/gripper body and the two jaws opening with the gripper value.

use super::canvas::{Canvas, Label, Rgb};
use super::view::{to_f32, View};
use crate::robot::sim::kinematics::ArmFrames;

const LINK: Rgb = [52, 56, 66];
const HUB: Rgb = [238, 128, 30];
const JAW: Rgb = [250, 150, 40];

/// The fixed base (drawn once into the background).
pub fn draw_base(c: &mut Canvas, v: &View) {
    c.cylinder(
        v,
        [0.02, 0.0],
        0.0,
        0.055,
        0.045,
        0.03,
        LINK,
        [70, 74, 84],
        LINK,
        Label::Arm,
    );
}

fn offset(p: [f64; 3], a: [f64; 3], k: f64, b: [f64; 3], m: f64) -> [f32; 3] {
    to_f32([
        p[0] + k * a[0] + m * b[0],
        p[1] + k * a[1] + m * b[1],
        p[2] + k * a[2] + m * b[2],
    ])
}

/// Links, hubs and jaws for one set of link frames.
pub fn draw_arm(c: &mut Canvas, v: &View, f: &ArmFrames, gripper: f64) {
    let pts = f.chain_points();
    let p: Vec<[f32; 3]> = pts.iter().map(|x| to_f32(*x)).collect();
    let label = Label::Arm;
    // shoulder, upper arm, forearm, wrist
    c.capsule(v, p[0], p[1], 0.026, LINK, label);
    c.capsule(v, p[1], p[2], 0.02, LINK, label);
    c.capsule(v, p[2], p[3], 0.018, LINK, label);
    c.capsule(v, p[3], p[4], 0.016, LINK, label);
    for (i, r) in [(1, 0.024f32), (2, 0.021), (3, 0.019)] {
        c.capsule(v, p[i], p[i], r, HUB, label);
    }
    let t = f.tool;
    let z = t.axis(2);
    let x = t.axis(0);
    // gripper body from the roll joint to the jaw roots
    let root = offset(t.pos, z, -0.062, x, 0.0);
    c.capsule(v, p[4], root, 0.017, HUB, label);
    // fixed jaw along the tool axis, moving jaw hinged at the root
    c.capsule(
        v,
        offset(t.pos, z, -0.06, x, -0.010),
        offset(t.pos, z, 0.0, x, -0.008),
        0.0065,
        JAW,
        label,
    );
    let a = (4.0 + gripper.clamp(0.0, 100.0) * 0.4).to_radians();
    let hinge = [
        t.pos[0] - 0.06 * z[0] + 0.010 * x[0],
        t.pos[1] - 0.06 * z[1] + 0.010 * x[1],
        t.pos[2] - 0.06 * z[2] + 0.010 * x[2],
    ];
    let end = offset(hinge, z, 0.062 * a.cos(), x, 0.062 * a.sin());
    c.capsule(v, to_f32(hinge), end, 0.006, JAW, label);
}
