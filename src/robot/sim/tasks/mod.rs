//! The assistive tasks of the simulated bench. Each task owns its randomized scene (placement
//! and colours from the episode seed), the interaction rules between the tool and the objects,
//! its named stages and success detector, how it is drawn, and the demonstrator's script.
//!
//! With `[sim] environment_state = true` the follower's readings also carry
//! `observation.environment_state`: the task's object positions, a fixed-length vector in
//! metres in `base_link` (z up, the arm reaches along +x), laid out per task as
//! [`environment_state_names`] lists:
//!
//! | task | values |
//! |---|---|
//! | feeding | `bowl_x, bowl_y, mouth_x, mouth_y, mouth_z` (the bowl stands on the table) |
//! | wiping | `dirt_x_min, dirt_x_max, dirt_y_min, dirt_y_max`: the box around the spill still to clean (cells not yet clean); a point at the spill's centre once it is all clean |
//! | fetching | `bottle_x, bottle_y, bottle_z, tray_x, tray_y`: the bottle's centre (it moves with the gripper while held), the tray's centre |

pub mod feeding;
pub mod fetching;
pub mod wiping;

use rand_pcg::Pcg64;

use super::demonstrator::Move;
use super::kinematics::{Pose, Vec3};
use super::render::canvas::{Canvas, Rgb};
use super::render::view::View;
use serde::{Deserialize, Serialize};

/// Simulated tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Hash)]
#[serde(rename_all = "kebab-case")]
pub enum TaskKind {
    Feeding,
    Wiping,
    Fetching,
}

impl TaskKind {
    pub const ALL: [TaskKind; 3] = [TaskKind::Feeding, TaskKind::Wiping, TaskKind::Fetching];
    pub fn name(&self) -> &'static str {
        match self {
            TaskKind::Feeding => "feeding",
            TaskKind::Wiping => "wiping",
            TaskKind::Fetching => "fetching",
        }
    }
    /// The dataset task string recorded for this task.
    pub fn instruction(&self) -> &'static str {
        match self {
            TaskKind::Feeding => "Scoop food from the bowl and bring it to the mouth, twice.",
            TaskKind::Wiping => "Wipe the spill with the sponge until it is clean.",
            TaskKind::Fetching => "Pick up the pill bottle and place it upright in the tray.",
        }
    }
}

impl std::str::FromStr for TaskKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "feeding" => Ok(TaskKind::Feeding),
            "wiping" => Ok(TaskKind::Wiping),
            "fetching" => Ok(TaskKind::Fetching),
            other => Err(format!(
                "unknown task `{other}`; allowed: feeding, wiping, fetching"
            )),
        }
    }
}

/// Where the tool is this substep (true, unquantised state of the follower).
#[derive(Debug, Clone, Copy)]
pub struct ToolState {
    /// `gripper_frame_link` in the world; its z axis points out of the gripper.
    pub tool: Pose,
    /// True gripper opening, 0 = closed … 100 = open.
    pub gripper: f64,
    /// Tool axis below the horizontal, degrees.
    pub pitch_deg: f64,
}

impl ToolState {
    /// The point `d` metres along the tool axis from the tip.
    pub fn along(&self, d: f64) -> Vec3 {
        let z = self.tool.axis(2);
        let p = self.tool.pos;
        [p[0] + d * z[0], p[1] + d * z[1], p[2] + d * z[2]]
    }
}

/// Ordered stage bookkeeping shared by the tasks: a stage is reached only after the previous one.
#[derive(Debug, Clone, PartialEq)]
pub struct Stages {
    names: &'static [&'static str],
    reached: usize,
}

impl Stages {
    pub fn new(names: &'static [&'static str]) -> Self {
        Stages { names, reached: 0 }
    }
    pub fn names(&self) -> &'static [&'static str] {
        self.names
    }
    /// Index of the stage in progress (== len when all are done).
    pub fn current(&self) -> usize {
        self.reached
    }
    pub fn current_name(&self) -> Option<&'static str> {
        self.names.get(self.reached).copied()
    }
    /// Mark stage `name` reached if it is the one in progress; true if it was.
    pub fn reach(&mut self, name: &str) -> bool {
        if self.current_name() == Some(name) {
            self.reached += 1;
            true
        } else {
            false
        }
    }
    pub fn reached_names(&self) -> Vec<String> {
        self.names[..self.reached]
            .iter()
            .map(|s| s.to_string())
            .collect()
    }
    pub fn all_done(&self) -> bool {
        self.reached == self.names.len()
    }
}

/// Name of the final stage every task ends with: the arm parked at its rest pose.
pub const REST_STAGE: &str = "rest";

/// One task's scene and rules.
pub trait Task: Send {
    fn kind(&self) -> TaskKind;
    fn stages(&self) -> &Stages;
    fn stages_mut(&mut self) -> &mut Stages;
    /// Task-specific progress in [0, 1].
    fn progress(&self) -> f32;
    /// Interact with the scene for one physics substep.
    fn update(&mut self, tool: &ToolState, dt: f64);
    /// A lower bound on the gripper opening imposed by a held object.
    fn gripper_block(&self) -> Option<f64> {
        None
    }
    /// The demonstrator's script for this scene.
    fn script(&self, rng: &mut Pcg64) -> Vec<Move>;
    /// Distance along the tool axis from the tip to the point the script positions.
    fn tool_offset(&self) -> f64;
    /// Objects that never move during the episode (drawn once into the background).
    fn draw_static(&self, canvas: &mut Canvas, view: &View);
    /// Objects that move or change, including what the gripper holds.
    fn draw_dynamic(&self, canvas: &mut Canvas, view: &View, tool: &ToolState);
    /// Table colour of this scene (the background behind flat objects).
    fn table_colour(&self) -> Rgb;
    /// `observation.environment_state` now, laid out as [`environment_state_names`] says.
    fn environment_state(&self, tool: &ToolState) -> Vec<f32>;
}

/// The names of a task's `observation.environment_state` values, in order (the module doc
/// gives their meaning).
pub fn environment_state_names(kind: TaskKind) -> &'static [&'static str] {
    match kind {
        TaskKind::Feeding => feeding::ENV_STATE,
        TaskKind::Wiping => wiping::ENV_STATE,
        TaskKind::Fetching => fetching::ENV_STATE,
    }
}

/// Build a task's scene for an episode seed.
pub fn build(kind: TaskKind, rng: &mut Pcg64) -> Box<dyn Task> {
    let table = table_colour(rng);
    match kind {
        TaskKind::Feeding => Box::new(feeding::Feeding::new(rng, table)),
        TaskKind::Wiping => Box::new(wiping::Wiping::new(rng, table)),
        TaskKind::Fetching => Box::new(fetching::Fetching::new(rng, table)),
    }
}

/// A light, slightly varied table top (always far from the object palette and the arm).
fn table_colour(rng: &mut Pcg64) -> Rgb {
    use rand::Rng;
    let d: i32 = rng.random_range(-12..=12);
    let w: i32 = rng.random_range(-8..=8);
    [
        (196 + d + w).clamp(0, 255) as u8,
        (186 + d).clamp(0, 255) as u8,
        (166 + d - w).clamp(0, 255) as u8,
    ]
}

/// Saturated object colours, distinct from the table, the arm (charcoal/orange) and each other.
pub const PALETTE: [Rgb; 6] = [
    [200, 30, 40],
    [30, 150, 60],
    [30, 80, 210],
    [150, 40, 170],
    [0, 160, 170],
    [220, 40, 140],
];

/// Pick `n` distinct palette colours.
pub fn pick_colours<const N: usize>(rng: &mut Pcg64) -> [Rgb; N] {
    use rand::seq::SliceRandom;
    let mut idx: Vec<usize> = (0..PALETTE.len()).collect();
    idx.shuffle(rng);
    let mut out = [[0u8; 3]; N];
    for (o, i) in out.iter_mut().zip(idx) {
        *o = PALETTE[i];
    }
    out
}

/// Horizontal distance between two points.
pub fn dist_xy(a: Vec3, b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Blend two colours, `t` = 0 → `a`, 1 → `b`.
pub fn mix(a: Rgb, b: Rgb, t: f32) -> Rgb {
    let t = t.clamp(0.0, 1.0);
    [
        (a[0] as f32 + (b[0] as f32 - a[0] as f32) * t) as u8,
        (a[1] as f32 + (b[1] as f32 - a[1] as f32) * t) as u8,
        (a[2] as f32 + (b[2] as f32 - a[2] as f32) * t) as u8,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stages_are_reached_in_order_only() {
        let mut s = Stages::new(&["a", "b", "rest"]);
        assert!(!s.reach("b"));
        assert!(s.reach("a"));
        assert!(s.reach("b"));
        assert_eq!(s.reached_names(), vec!["a", "b"]);
        assert!(!s.all_done());
        assert!(s.reach("rest"));
        assert!(s.all_done());
    }
}
