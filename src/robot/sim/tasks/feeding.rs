//! Feeding: a spoon held in the gripper scoops food from a bowl and brings it to a person's
//! mouth, twice, then the arm returns to rest. The second scoop looks like the first: only the
//! history tells them apart.

use rand::Rng;
use rand_pcg::Pcg64;

use super::{dist_xy, pick_colours, Stages, Task, ToolState, REST_STAGE};
use crate::robot::sim::demonstrator::Move;
use crate::robot::sim::kinematics::Vec3;
use crate::robot::sim::render::canvas::{Canvas, Label, Rgb};
use crate::robot::sim::render::view::{to_f32, View};
use crate::robot::sim::TaskKind;

/// Stage names, in order.
pub const STAGES: &[&str] = &["scoop_1", "feed_1", "scoop_2", "feed_2", REST_STAGE];
/// The `observation.environment_state` layout (metres, `base_link`).
pub const ENV_STATE: &[&str] = &["bowl_x", "bowl_y", "mouth_x", "mouth_y", "mouth_z"];
/// Scoops to deliver.
pub const SCOOPS: usize = 2;
/// Distance from the tool tip to the spoon's bowl along the tool axis, metres.
pub const SPOON_REACH: f64 = 0.075;
const BOWL_HEIGHT: f64 = 0.045;
const FOOD_LEVEL: f64 = 0.032;
/// Spoon within this distance of the mouth target delivers the food.
const MOUTH_RADIUS: f64 = 0.03;
/// Tipping the spoon further than this drops the food.
const SPILL_PITCH: f64 = 62.0;
const FOOD: Rgb = [120, 70, 30];
const SPOON: Rgb = [205, 205, 215];
const SKIN: Rgb = [235, 190, 150];

/// The feeding scene.
pub struct Feeding {
    stages: Stages,
    bowl: [f64; 2],
    bowl_radius: f64,
    bowl_colour: Rgb,
    /// The mouth target (where the spoon delivers).
    mouth: Vec3,
    /// Unit vector in the table plane from the arm base towards the person.
    facing: [f64; 2],
    shirt: Rgb,
    table: Rgb,
    /// The spoon went under the food surface since the last delivery.
    dipped: bool,
    loaded: bool,
    delivered: usize,
}

impl Feeding {
    pub fn new(rng: &mut Pcg64, table: Rgb) -> Feeding {
        let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let (br, ba): (f64, f64) = (
            rng.random_range(0.27..0.31),
            side * rng.random_range(17.0f64..28.0).to_radians(),
        );
        let bowl = [br * ba.cos(), br * ba.sin()];
        let (mr, ma): (f64, f64) = (
            rng.random_range(0.28..0.32),
            -side * rng.random_range(15.0f64..25.0).to_radians(),
        );
        let (mx, my) = (mr * ma.cos(), mr * ma.sin());
        let mz = rng.random_range(0.17..0.21);
        let n = (mx * mx + my * my).sqrt();
        let [bowl_colour, shirt] = pick_colours::<2>(rng);
        Feeding {
            stages: Stages::new(STAGES),
            bowl,
            bowl_radius: rng.random_range(0.045..0.055),
            bowl_colour,
            mouth: [mx, my, mz],
            facing: [mx / n, my / n],
            shirt,
            table,
            dipped: false,
            loaded: false,
            delivered: 0,
        }
    }

    /// Food is on the spoon.
    pub fn loaded(&self) -> bool {
        self.loaded
    }

    fn head_centre(&self) -> Vec3 {
        [
            self.mouth[0] + 0.05 * self.facing[0],
            self.mouth[1] + 0.05 * self.facing[1],
            self.mouth[2] + 0.02,
        ]
    }
}

impl Task for Feeding {
    fn kind(&self) -> TaskKind {
        TaskKind::Feeding
    }
    fn stages(&self) -> &Stages {
        &self.stages
    }
    fn stages_mut(&mut self) -> &mut Stages {
        &mut self.stages
    }
    fn progress(&self) -> f32 {
        self.delivered as f32 / SCOOPS as f32
    }

    fn update(&mut self, tool: &ToolState, _dt: f64) {
        let head = tool.along(SPOON_REACH);
        let in_bowl = dist_xy(head, self.bowl) < self.bowl_radius - 0.006;
        if self.delivered < SCOOPS && !self.loaded {
            if in_bowl && head[2] < FOOD_LEVEL + 0.004 {
                self.dipped = true;
            }
            if self.dipped && head[2] > BOWL_HEIGHT + 0.01 && tool.pitch_deg < 45.0 {
                self.loaded = true;
                self.dipped = false;
                let name = format!("scoop_{}", self.delivered + 1);
                self.stages.reach(&name);
            }
        }
        if self.loaded {
            if tool.pitch_deg > SPILL_PITCH {
                self.loaded = false;
            } else {
                let d = ((head[0] - self.mouth[0]).powi(2)
                    + (head[1] - self.mouth[1]).powi(2)
                    + (head[2] - self.mouth[2]).powi(2))
                .sqrt();
                if d < MOUTH_RADIUS {
                    self.loaded = false;
                    self.delivered += 1;
                    let name = format!("feed_{}", self.delivered);
                    self.stages.reach(&name);
                }
            }
        }
    }

    fn script(&self, rng: &mut Pcg64) -> Vec<Move> {
        let b = self.bowl;
        let r = self.bowl_radius;
        // Radial direction from the base to the bowl: the spoon enters on the near side.
        let n = (b[0] * b[0] + b[1] * b[1]).sqrt();
        let u = [b[0] / n, b[1] / n];
        let at = |k: f64, z: f64| -> Vec3 { [b[0] + k * r * u[0], b[1] + k * r * u[1], z] };
        let (fx, fy) = (self.facing[0], self.facing[1]);
        let m = self.mouth;
        let pre_mouth = [m[0] - 0.045 * fx, m[1] - 0.045 * fy, m[2] + 0.02];
        let at_mouth = [m[0] - 0.008 * fx, m[1] - 0.008 * fy, m[2]];
        let mut s = Vec::new();
        for k in 0..SCOOPS {
            let above = at(-0.3, BOWL_HEIGHT + 0.06);
            if k == 0 {
                s.push(Move::Free {
                    target: above,
                    pitch: 30.0,
                    gripper: 10.0,
                    duration: 1.6,
                });
            } else {
                s.push(Move::Line {
                    target: above,
                    pitch: 30.0,
                    gripper: 10.0,
                    duration: 1.3,
                });
            }
            let depth = FOOD_LEVEL - rng.random_range(0.006..0.010);
            s.push(Move::Line {
                target: at(-0.35, depth),
                pitch: 42.0,
                gripper: 10.0,
                duration: 0.9,
            });
            s.push(Move::Line {
                target: at(0.3, depth),
                pitch: 32.0,
                gripper: 10.0,
                duration: 0.8,
            });
            s.push(Move::Line {
                target: at(0.2, BOWL_HEIGHT + 0.07),
                pitch: 25.0,
                gripper: 10.0,
                duration: 0.8,
            });
            s.push(Move::Pause { duration: 0.2 });
            s.push(Move::Line {
                target: pre_mouth,
                pitch: 15.0,
                gripper: 10.0,
                duration: 1.5,
            });
            s.push(Move::Line {
                target: at_mouth,
                pitch: 10.0,
                gripper: 10.0,
                duration: 0.8,
            });
            s.push(Move::Pause {
                duration: rng.random_range(0.5..0.9),
            });
            s.push(Move::Line {
                target: pre_mouth,
                pitch: 15.0,
                gripper: 10.0,
                duration: 0.7,
            });
        }
        s.push(Move::Rest { duration: 2.0 });
        s
    }

    fn tool_offset(&self) -> f64 {
        SPOON_REACH
    }

    fn draw_static(&self, c: &mut Canvas, v: &View) {
        let b = [self.bowl[0] as f32, self.bowl[1] as f32];
        let r = self.bowl_radius as f32;
        c.cylinder(
            v,
            b,
            0.0,
            BOWL_HEIGHT as f32,
            r,
            r - 0.006,
            self.bowl_colour,
            FOOD,
            self.bowl_colour,
            Label::Object,
        );
        let h = to_f32(self.head_centre());
        // Person: torso, head, eyes, mouth.
        let back = [0.03 * self.facing[0] as f32, 0.03 * self.facing[1] as f32];
        c.capsule(
            v,
            [h[0] + back[0], h[1] + back[1], 0.02],
            [h[0] + back[0], h[1] + back[1], h[2] - 0.11],
            0.07,
            self.shirt,
            Label::Object,
        );
        c.capsule(v, h, h, 0.055, SKIN, Label::Object);
        let (fx, fy) = (self.facing[0] as f32, self.facing[1] as f32);
        let (lx, ly) = (-fy, fx);
        let m = to_f32(self.mouth);
        let front = [m[0] - 0.004 * fx, m[1] - 0.004 * fy, m[2]];
        let mouth_col = [170, 30, 40];
        c.capsule(
            v,
            [front[0] - 0.016 * lx, front[1] - 0.016 * ly, front[2]],
            [front[0] + 0.016 * lx, front[1] + 0.016 * ly, front[2]],
            0.008,
            mouth_col,
            Label::Object,
        );
        for s in [-1.0f32, 1.0] {
            let e = [
                h[0] - 0.045 * fx + s * 0.022 * lx,
                h[1] - 0.045 * fy + s * 0.022 * ly,
                h[2] + 0.018,
            ];
            c.capsule(v, e, e, 0.008, [40, 30, 30], Label::Object);
        }
    }

    fn draw_dynamic(&self, c: &mut Canvas, v: &View, tool: &ToolState) {
        let a = to_f32(tool.along(-0.02));
        let e = to_f32(tool.along(SPOON_REACH - 0.012));
        c.capsule(v, a, e, 0.0045, SPOON, Label::Object);
        let head = to_f32(tool.along(SPOON_REACH));
        c.capsule(v, head, head, 0.013, SPOON, Label::Object);
        if self.loaded {
            let f = [head[0], head[1], head[2] + 0.007];
            c.capsule(v, f, f, 0.010, FOOD, Label::Object);
        }
    }

    fn table_colour(&self) -> Rgb {
        self.table
    }
    fn environment_state(&self, _tool: &ToolState) -> Vec<f32> {
        let [bx, by] = self.bowl;
        let [mx, my, mz] = self.mouth;
        [bx, by, mx, my, mz].iter().map(|v| *v as f32).collect()
    }
}
