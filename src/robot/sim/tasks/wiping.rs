//! Wiping: a sponge held in the gripper wipes a spill on the table with back-and-forth strokes
//! until at least 90 % of it is clean, then the arm returns to rest. The spill is a grid of
//! dirt cells that fade as the pressed sponge slides over them, so it visibly shrinks; a
//! forward stroke and the backward stroke over the same lane look alike.

use rand::Rng;
use rand_pcg::Pcg64;

use super::{mix, Stages, Task, ToolState, REST_STAGE};
use crate::robot::sim::demonstrator::Move;
use crate::robot::sim::render::canvas::{Canvas, Label, Rgb};
use crate::robot::sim::render::view::{to_f32, View};
use crate::robot::sim::TaskKind;

/// Stage names, in order.
pub const STAGES: &[&str] = &["contact", "half_clean", "clean", REST_STAGE];
/// The `observation.environment_state` layout (metres, `base_link`).
pub const ENV_STATE: &[&str] = &["dirt_x_min", "dirt_x_max", "dirt_y_min", "dirt_y_max"];
/// Share of the spill that must be clean.
pub const CLEAN_TARGET: f32 = 0.9;
/// Tool tip to the sponge's wiping face along the tool axis, metres.
pub const SPONGE_REACH: f64 = 0.045;
/// Sponge: a rounded bar `2 × SPONGE_HALF` long along the tool's x axis, `2 × SPONGE_RADIUS`
/// thick; its footprint on the table is that bar's shadow.
const SPONGE_RADIUS: f64 = 0.017;
const SPONGE_HALF: f64 = 0.026;
/// Dirt removed per metre the pressed sponge slides over a cell.
const WIPE_RATE: f64 = 13.0;
/// A cell with less dirt than this counts as clean.
const CLEAN_LEVEL: f32 = 0.25;
const CELL: f64 = 0.004;
/// Sponge tilt while wiping (tool axis below the horizontal), degrees.
const WIPE_PITCH: f64 = 78.0;
const SPONGE: Rgb = [235, 215, 40];
const SPONGE_BACK: Rgb = [40, 140, 70];

/// The wiping scene.
pub struct Wiping {
    stages: Stages,
    /// Lower-left corner of the dirt grid.
    origin: [f64; 2],
    cols: usize,
    rows: usize,
    dirt: Vec<f32>,
    dirty_cells: usize,
    colour: Rgb,
    table: Rgb,
    last_contact: Option<[f64; 2]>,
    clean_fraction: f32,
}

impl Wiping {
    pub fn new(rng: &mut Pcg64, table: Rgb) -> Wiping {
        let centre = [
            rng.random_range(0.235..0.265),
            rng.random_range(-0.07..0.07),
        ];
        let blobs: Vec<(f64, f64, f64)> = (0..rng.random_range(3..=5))
            .map(|_| {
                (
                    centre[0] + rng.random_range(-0.035..0.035),
                    centre[1] + rng.random_range(-0.028..0.028),
                    rng.random_range(0.022..0.034),
                )
            })
            .collect();
        let (cols, rows) = (44, 36);
        let origin = [
            centre[0] - cols as f64 * CELL / 2.0,
            centre[1] - rows as f64 * CELL / 2.0,
        ];
        let mut dirt = vec![0.0f32; cols * rows];
        for r in 0..rows {
            for c in 0..cols {
                let (x, y) = (
                    origin[0] + (c as f64 + 0.5) * CELL,
                    origin[1] + (r as f64 + 0.5) * CELL,
                );
                if blobs
                    .iter()
                    .any(|(bx, by, br)| (x - bx).powi(2) + (y - by).powi(2) < br * br)
                {
                    dirt[r * cols + c] = 1.0;
                }
            }
        }
        let dirty_cells = dirt.iter().filter(|d| **d > 0.0).count().max(1);
        let colours = [[110u8, 60, 20], [60, 30, 90], [150, 20, 30], [30, 60, 120]];
        let colour = colours[rng.random_range(0..colours.len())];
        Wiping {
            stages: Stages::new(STAGES),
            origin,
            cols,
            rows,
            dirt,
            dirty_cells,
            colour,
            table,
            last_contact: None,
            clean_fraction: 0.0,
        }
    }

    /// Share of the spill's cells that are clean.
    pub fn clean_fraction(&self) -> f32 {
        self.clean_fraction
    }

    /// The box around the cells not yet clean, (x0, x1, y0, y1); the spill's centre as a
    /// point once every cell is clean.
    fn unclean_bounds(&self) -> [f64; 4] {
        let mut b = [
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ];
        for r in 0..self.rows {
            for c in 0..self.cols {
                if self.dirt[r * self.cols + c] >= CLEAN_LEVEL {
                    let x = self.origin[0] + c as f64 * CELL;
                    let y = self.origin[1] + r as f64 * CELL;
                    b = [
                        b[0].min(x),
                        b[1].max(x + CELL),
                        b[2].min(y),
                        b[3].max(y + CELL),
                    ];
                }
            }
        }
        if b[0].is_finite() {
            return b;
        }
        let cx = self.origin[0] + self.cols as f64 * CELL / 2.0;
        let cy = self.origin[1] + self.rows as f64 * CELL / 2.0;
        [cx, cx, cy, cy]
    }

    /// World bounding box of the remaining (not clean) dirt: (x0, x1, y0, y1).
    fn dirt_bounds(&self) -> (f64, f64, f64, f64) {
        let mut b = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        for r in 0..self.rows {
            for c in 0..self.cols {
                if self.dirt[r * self.cols + c] > 0.0 {
                    let x = self.origin[0] + c as f64 * CELL;
                    let y = self.origin[1] + r as f64 * CELL;
                    b = (b.0.min(x), b.1.max(x + CELL), b.2.min(y), b.3.max(y + CELL));
                }
            }
        }
        b
    }

    /// The pressed sponge moved from `from` to `to`; `bar` is half its footprint's long axis.
    fn wipe(&mut self, from: [f64; 2], to: [f64; 2], bar: [f64; 2]) {
        let travel = ((to[0] - from[0]).powi(2) + (to[1] - from[1]).powi(2)).sqrt();
        if travel <= 0.0 {
            return;
        }
        let amount = (WIPE_RATE * travel) as f32;
        let r2 = SPONGE_RADIUS * SPONGE_RADIUS;
        let reach = SPONGE_RADIUS + bar[0].abs().max(bar[1].abs());
        let c0 = (((to[0] - reach - self.origin[0]) / CELL).floor().max(0.0)) as usize;
        let c1 =
            (((to[0] + reach - self.origin[0]) / CELL).ceil().max(0.0) as usize).min(self.cols);
        let r0 = (((to[1] - reach - self.origin[1]) / CELL).floor().max(0.0)) as usize;
        let r1 =
            (((to[1] + reach - self.origin[1]) / CELL).ceil().max(0.0) as usize).min(self.rows);
        let len2 = (bar[0] * bar[0] + bar[1] * bar[1]).max(1e-12);
        for r in r0..r1 {
            for c in c0..c1 {
                let x = self.origin[0] + (c as f64 + 0.5) * CELL - to[0];
                let y = self.origin[1] + (r as f64 + 0.5) * CELL - to[1];
                // distance from the cell centre to the footprint's axis segment
                let t = ((x * bar[0] + y * bar[1]) / len2).clamp(-1.0, 1.0);
                let (dx, dy) = (x - t * bar[0], y - t * bar[1]);
                if dx * dx + dy * dy < r2 {
                    let d = &mut self.dirt[r * self.cols + c];
                    *d = (*d - amount).max(0.0);
                }
            }
        }
        let clean = self
            .dirt
            .iter()
            .filter(|d| **d < CLEAN_LEVEL)
            .count()
            .saturating_sub(self.dirt.len() - self.dirty_cells);
        self.clean_fraction = clean as f32 / self.dirty_cells as f32;
    }
}

impl Task for Wiping {
    fn kind(&self) -> TaskKind {
        TaskKind::Wiping
    }
    fn stages(&self) -> &Stages {
        &self.stages
    }
    fn stages_mut(&mut self) -> &mut Stages {
        &mut self.stages
    }
    fn progress(&self) -> f32 {
        self.clean_fraction
    }

    fn update(&mut self, tool: &ToolState, _dt: f64) {
        let face = tool.along(SPONGE_REACH);
        // The face touches the table when it is within 3 mm of it (the table stops the arm's
        // pressing from going deeper; the sponge deforms).
        if face[2] <= 0.003 && tool.pitch_deg > 60.0 {
            let p = [face[0], face[1]];
            let x = tool.tool.axis(0);
            let bar = [SPONGE_HALF * x[0], SPONGE_HALF * x[1]];
            if let Some(prev) = self.last_contact {
                let before = self.clean_fraction;
                self.wipe(prev, p, bar);
                if self.clean_fraction > before || self.over_dirt(p) {
                    self.stages.reach("contact");
                }
            }
            self.last_contact = Some(p);
        } else {
            self.last_contact = None;
        }
        if self.clean_fraction >= 0.5 {
            self.stages.reach("half_clean");
        }
        if self.clean_fraction >= CLEAN_TARGET {
            self.stages.reach("clean");
        }
    }

    fn script(&self, rng: &mut Pcg64) -> Vec<Move> {
        let (x0, x1, y0, y1) = self.dirt_bounds();
        let lane = 0.019;
        let lanes = (((y1 - y0) - 0.02) / lane).ceil().max(0.0) as usize + 1;
        let span = (lanes - 1) as f64 * lane;
        let ys: Vec<f64> = (0..lanes)
            .map(|k| (y0 + y1) / 2.0 - span / 2.0 + k as f64 * lane)
            .collect();
        let (near, far) = (x0 - 0.012, x1 + 0.012);
        let press = -0.004;
        let stroke = (far - near) / rng.random_range(0.11..0.14);
        let mut s = vec![Move::Free {
            target: [near, ys[0], 0.05],
            pitch: WIPE_PITCH,
            gripper: 10.0,
            duration: 1.8,
        }];
        s.push(Move::Line {
            target: [near, ys[0], press],
            pitch: WIPE_PITCH,
            gripper: 10.0,
            duration: 0.7,
        });
        for (k, y) in ys.iter().enumerate() {
            if k > 0 {
                s.push(Move::Line {
                    target: [near, *y, press],
                    pitch: WIPE_PITCH,
                    gripper: 10.0,
                    duration: 0.35,
                });
            }
            s.push(Move::Line {
                target: [far, *y, press],
                pitch: WIPE_PITCH,
                gripper: 10.0,
                duration: stroke,
            });
            s.push(Move::Line {
                target: [near, *y, press],
                pitch: WIPE_PITCH,
                gripper: 10.0,
                duration: stroke,
            });
        }
        s.push(Move::Line {
            target: [near + 0.02, ys[lanes - 1], 0.035],
            pitch: WIPE_PITCH,
            gripper: 10.0,
            duration: 0.6,
        });
        s.push(Move::Rest { duration: 2.0 });
        s
    }

    fn tool_offset(&self) -> f64 {
        SPONGE_REACH
    }

    fn draw_static(&self, _c: &mut Canvas, _v: &View) {}

    fn draw_dynamic(&self, c: &mut Canvas, v: &View, tool: &ToolState) {
        let (x0, y0) = (self.origin[0] as f32, self.origin[1] as f32);
        let (w, h) = (
            (self.cols as f64 * CELL) as f32,
            (self.rows as f64 * CELL) as f32,
        );
        let (cols, rows) = (self.cols, self.rows);
        let cell = CELL as f32;
        let dirt = &self.dirt;
        let (table, colour) = (self.table, self.colour);
        c.plane(v, 0.0008, x0, x0 + w, y0, y0 + h, Label::Object, |x, y| {
            let ci = (((x - x0) / cell) as usize).min(cols - 1);
            let ri = (((y - y0) / cell) as usize).min(rows - 1);
            let d = dirt[ri * cols + ci];
            (d > 0.02).then(|| mix(table, colour, 0.25 + 0.75 * d))
        });
        // Sponge: a yellow bar with a green scouring back, held across the jaws.
        let x = tool.tool.axis(0);
        let end = |k: f64, lift: f64| {
            let p = tool.along(SPONGE_REACH - SPONGE_RADIUS - lift);
            to_f32([p[0] + k * x[0], p[1] + k * x[1], p[2] + k * x[2]])
        };
        c.capsule(
            v,
            end(-SPONGE_HALF, 0.0),
            end(SPONGE_HALF, 0.0),
            SPONGE_RADIUS as f32,
            SPONGE,
            Label::Object,
        );
        c.capsule(
            v,
            end(-SPONGE_HALF, 0.012),
            end(SPONGE_HALF, 0.012),
            (SPONGE_RADIUS * 0.8) as f32,
            SPONGE_BACK,
            Label::Object,
        );
    }

    fn table_colour(&self) -> Rgb {
        self.table
    }
    fn environment_state(&self, _tool: &ToolState) -> Vec<f32> {
        self.unclean_bounds().iter().map(|v| *v as f32).collect()
    }
}

impl Wiping {
    fn over_dirt(&self, p: [f64; 2]) -> bool {
        let c = ((p[0] - self.origin[0]) / CELL).floor();
        let r = ((p[1] - self.origin[1]) / CELL).floor();
        if c < 0.0 || r < 0.0 || c as usize >= self.cols || r as usize >= self.rows {
            return false;
        }
        self.dirt[r as usize * self.cols + c as usize] > 0.0
    }
}
