//! Fetching medicine: grasp a pill bottle standing at a random place, carry it to a tray,
//! release it upright inside, return to rest. The approach to the bottle and the return from
//! the tray pass through similar poses; the gripper state and history tell them apart.

use rand::Rng;
use rand_pcg::Pcg64;

use super::{dist_xy, pick_colours, Stages, Task, ToolState, REST_STAGE};
use crate::robot::sim::demonstrator::Move;
use crate::robot::sim::kinematics::Vec3;
use crate::robot::sim::render::canvas::{Canvas, Label, Rgb};
use crate::robot::sim::render::view::{to_f32, View};
use crate::robot::sim::TaskKind;

/// Stage names, in order.
pub const STAGES: &[&str] = &["reach", "grasp", "lift", "place", REST_STAGE];
/// The `observation.environment_state` layout (metres, `base_link`).
pub const ENV_STATE: &[&str] = &["bottle_x", "bottle_y", "bottle_z", "tray_x", "tray_y"];
pub const BOTTLE_RADIUS: f64 = 0.02;
pub const BOTTLE_HEIGHT: f64 = 0.075;
/// Tip height above the table for a grasp (the jaws around the bottle's upper half).
pub const GRASP_HEIGHT: f64 = 0.05;
/// Gripper opening at which the jaws touch the bottle.
const BOTTLE_WIDTH_GRIP: f64 = 38.0;
const TRAY_HALF: f64 = 0.05;
const TRAY_FLOOR: f64 = 0.004;
const TRAY_RIM: f64 = 0.014;
/// Gripper tilt for grasping and carrying (tool axis below the horizontal), degrees.
const GRASP_PITCH: f64 = 82.0;
const CAP: Rgb = [240, 240, 235];

/// Where the bottle is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Bottle {
    /// Standing upright on a surface at `z` (table 0 or the tray floor).
    Standing { xy: [f64; 2], z: f64 },
    /// In the gripper: centre and axis in the tool frame.
    Held { centre: Vec3, axis: Vec3 },
    /// Knocked over / dropped, lying along `dir` at `xy`.
    Lying { xy: [f64; 2], z: f64, dir: [f64; 2] },
}

/// The fetching scene.
pub struct Fetching {
    stages: Stages,
    bottle: Bottle,
    start: [f64; 2],
    tray: [f64; 2],
    body: Rgb,
    tray_colour: Rgb,
    table: Rgb,
    /// The gripper was open inside the grasp zone.
    armed: bool,
}

impl Fetching {
    pub fn new(rng: &mut Pcg64, table: Rgb) -> Fetching {
        let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let start = [
            rng.random_range(0.16..0.23),
            side * rng.random_range(0.06..0.14),
        ];
        let tray = [
            rng.random_range(0.17..0.22),
            -side * rng.random_range(0.09..0.13),
        ];
        let [body, tray_colour] = pick_colours::<2>(rng);
        Fetching {
            stages: Stages::new(STAGES),
            bottle: Bottle::Standing { xy: start, z: 0.0 },
            start,
            tray,
            body,
            tray_colour,
            table,
            armed: false,
        }
    }

    fn in_tray(&self, xy: [f64; 2]) -> bool {
        (xy[0] - self.tray[0]).abs() < TRAY_HALF - BOTTLE_RADIUS
            && (xy[1] - self.tray[1]).abs() < TRAY_HALF - BOTTLE_RADIUS
    }

    /// The bottle stands upright inside the tray.
    pub fn placed(&self) -> bool {
        matches!(self.bottle, Bottle::Standing { xy, z } if z > 0.0 && self.in_tray(xy))
    }

    fn world_bottle(&self, tool: &ToolState) -> (Vec3, Vec3) {
        match self.bottle {
            Bottle::Standing { xy, z } => {
                ([xy[0], xy[1], z + BOTTLE_HEIGHT / 2.0], [0.0, 0.0, 1.0])
            }
            Bottle::Held { centre, axis } => {
                let c = tool.tool.apply(centre);
                let r = &tool.tool.rot;
                let a = [
                    r[0][0] * axis[0] + r[0][1] * axis[1] + r[0][2] * axis[2],
                    r[1][0] * axis[0] + r[1][1] * axis[1] + r[1][2] * axis[2],
                    r[2][0] * axis[0] + r[2][1] * axis[1] + r[2][2] * axis[2],
                ];
                (c, a)
            }
            Bottle::Lying { xy, z, dir } => {
                ([xy[0], xy[1], z + BOTTLE_RADIUS], [dir[0], dir[1], 0.0])
            }
        }
    }
}

/// Express a world point / direction in the tool frame.
fn to_tool(tool: &ToolState, p: Vec3, is_dir: bool) -> Vec3 {
    let r = &tool.tool.rot;
    let d = if is_dir {
        p
    } else {
        [
            p[0] - tool.tool.pos[0],
            p[1] - tool.tool.pos[1],
            p[2] - tool.tool.pos[2],
        ]
    };
    [
        r[0][0] * d[0] + r[1][0] * d[1] + r[2][0] * d[2],
        r[0][1] * d[0] + r[1][1] * d[1] + r[2][1] * d[2],
        r[0][2] * d[0] + r[1][2] * d[1] + r[2][2] * d[2],
    ]
}

impl Task for Fetching {
    fn kind(&self) -> TaskKind {
        TaskKind::Fetching
    }
    fn stages(&self) -> &Stages {
        &self.stages
    }
    fn stages_mut(&mut self) -> &mut Stages {
        &mut self.stages
    }
    fn progress(&self) -> f32 {
        self.stages.current().min(STAGES.len() - 1) as f32 / (STAGES.len() - 1) as f32
    }

    fn update(&mut self, tool: &ToolState, _dt: f64) {
        let tip = tool.tool.pos;
        match self.bottle {
            Bottle::Standing { xy, z } => {
                let near = dist_xy(tip, xy) < 0.016
                    && (tip[2] - z - GRASP_HEIGHT).abs() < 0.02
                    && tool.pitch_deg > 60.0;
                if near && tool.gripper > 55.0 {
                    self.armed = true;
                    self.stages.reach("reach");
                } else if !near {
                    self.armed = false;
                }
                if near && self.armed && tool.gripper < BOTTLE_WIDTH_GRIP + 4.0 {
                    let (c, a) = self.world_bottle(tool);
                    self.bottle = Bottle::Held {
                        centre: to_tool(tool, c, false),
                        axis: to_tool(tool, a, true),
                    };
                    self.armed = false;
                    self.stages.reach("grasp");
                } else if !near
                    && tool.gripper < BOTTLE_WIDTH_GRIP + 4.0
                    && dist_xy(tip, xy) < BOTTLE_RADIUS
                    && tip[2] < z + BOTTLE_HEIGHT
                {
                    // Closed jaws pushed into the bottle: it falls over, away from the arm.
                    let n = (xy[0] * xy[0] + xy[1] * xy[1]).sqrt().max(1e-6);
                    self.bottle = Bottle::Lying {
                        xy,
                        z,
                        dir: [xy[0] / n, xy[1] / n],
                    };
                }
            }
            Bottle::Held { .. } => {
                let (c, a) = self.world_bottle(tool);
                let bottom = c[2] - a[2].abs() * BOTTLE_HEIGHT / 2.0;
                if bottom > 0.03 {
                    self.stages.reach("lift");
                }
                if tool.gripper > BOTTLE_WIDTH_GRIP + 8.0 {
                    // Released: it stands if it is upright and close above the surface below.
                    let xy = [c[0], c[1]];
                    let support = if self.in_tray(xy) { TRAY_FLOOR } else { 0.0 };
                    let drop = bottom - support;
                    let upright = a[2].abs() > 0.94;
                    self.bottle = if upright && drop < 0.035 {
                        Bottle::Standing { xy, z: support }
                    } else {
                        let n = (a[0] * a[0] + a[1] * a[1]).sqrt().max(1e-6);
                        Bottle::Lying {
                            xy,
                            z: support,
                            dir: [a[0] / n, a[1] / n],
                        }
                    };
                    if self.placed() {
                        self.stages.reach("place");
                    }
                }
            }
            Bottle::Lying { .. } => {}
        }
    }

    fn gripper_block(&self) -> Option<f64> {
        matches!(self.bottle, Bottle::Held { .. }).then_some(BOTTLE_WIDTH_GRIP)
    }

    fn script(&self, rng: &mut Pcg64) -> Vec<Move> {
        let (b, t) = (self.start, self.tray);
        let carry = rng.random_range(0.10..0.115);
        let release = TRAY_FLOOR + GRASP_HEIGHT + rng.random_range(0.004..0.01);
        vec![
            Move::Free {
                target: [b[0], b[1], 0.11],
                pitch: GRASP_PITCH,
                gripper: 85.0,
                duration: 1.7,
            },
            Move::Line {
                target: [b[0], b[1], GRASP_HEIGHT],
                pitch: GRASP_PITCH,
                gripper: 85.0,
                duration: 1.0,
            },
            Move::Pause { duration: 0.2 },
            Move::Line {
                target: [b[0], b[1], GRASP_HEIGHT],
                pitch: GRASP_PITCH,
                gripper: 0.0,
                duration: 0.6,
            },
            Move::Pause { duration: 0.25 },
            Move::Line {
                target: [b[0], b[1], carry],
                pitch: GRASP_PITCH,
                gripper: 0.0,
                duration: 0.9,
            },
            Move::Line {
                target: [t[0], t[1], carry],
                pitch: GRASP_PITCH,
                gripper: 0.0,
                duration: 1.5,
            },
            Move::Line {
                target: [t[0], t[1], release],
                pitch: GRASP_PITCH,
                gripper: 0.0,
                duration: 0.9,
            },
            Move::Pause { duration: 0.2 },
            Move::Line {
                target: [t[0], t[1], release],
                pitch: GRASP_PITCH,
                gripper: 85.0,
                duration: 0.5,
            },
            Move::Line {
                target: [t[0], t[1], 0.11],
                pitch: GRASP_PITCH,
                gripper: 85.0,
                duration: 0.8,
            },
            Move::Rest { duration: 2.0 },
        ]
    }

    fn tool_offset(&self) -> f64 {
        0.0
    }

    fn draw_static(&self, c: &mut Canvas, v: &View) {
        let (tx, ty) = (self.tray[0] as f32, self.tray[1] as f32);
        let h = TRAY_HALF as f32;
        let col = self.tray_colour;
        let floor = [
            (col[0] as f32 * 0.8 + 40.0) as u8,
            (col[1] as f32 * 0.8 + 40.0) as u8,
            (col[2] as f32 * 0.8 + 40.0) as u8,
        ];
        c.plane(
            v,
            TRAY_FLOOR as f32,
            tx - h,
            tx + h,
            ty - h,
            ty + h,
            Label::Object,
            |_, _| Some(floor),
        );
        let z = TRAY_RIM as f32 - 0.005;
        let corners = [
            [tx - h, ty - h],
            [tx + h, ty - h],
            [tx + h, ty + h],
            [tx - h, ty + h],
        ];
        for k in 0..4 {
            let (a, b) = (corners[k], corners[(k + 1) % 4]);
            c.capsule(
                v,
                [a[0], a[1], z],
                [b[0], b[1], z],
                0.006,
                col,
                Label::Object,
            );
        }
    }

    fn draw_dynamic(&self, c: &mut Canvas, v: &View, tool: &ToolState) {
        let (centre, axis) = self.world_bottle(tool);
        let half = BOTTLE_HEIGHT / 2.0 - BOTTLE_RADIUS;
        let p = |k: f64| {
            to_f32([
                centre[0] + k * axis[0],
                centre[1] + k * axis[1],
                centre[2] + k * axis[2],
            ])
        };
        // The coloured body, then a narrower white cap on the upper end (seen from above as
        // a white disc inside a coloured ring).
        c.capsule(
            v,
            p(-half),
            p(half),
            BOTTLE_RADIUS as f32,
            self.body,
            Label::Object,
        );
        c.capsule(
            v,
            p(half + 0.006),
            p(half + 0.012),
            (BOTTLE_RADIUS * 0.6) as f32,
            CAP,
            Label::Object,
        );
    }

    fn table_colour(&self) -> Rgb {
        self.table
    }
    fn environment_state(&self, tool: &ToolState) -> Vec<f32> {
        let (c, _) = self.world_bottle(tool);
        [c[0], c[1], c[2], self.tray[0], self.tray[1]]
            .iter()
            .map(|v| *v as f32)
            .collect()
    }
}
