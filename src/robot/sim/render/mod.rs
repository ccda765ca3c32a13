//! Software rendering of the bench for the simulated cameras: a pinhole view per camera, a
//! background (table, base and the task's static objects) rendered once per episode, and per
//! frame only the moving parts (arm links, gripper jaws, held and changing objects), depth
//! tested against the background.

pub mod arm;
pub mod canvas;
pub mod view;

use canvas::{Canvas, Label, Rgb};
use view::View;

use super::kinematics::ArmFrames;
use super::tasks::{Task, ToolState};

const WALL: Rgb = [92, 98, 110];
/// Table extent in the world, metres.
const TABLE: [f32; 4] = [-0.20, 0.62, -0.45, 0.45];

/// One camera's renderer: its view, the episode background and a scratch canvas.
pub struct Renderer {
    pub name: String,
    pub view: View,
    background: Canvas,
    canvas: Canvas,
}

impl Renderer {
    /// None for an unknown viewpoint name (see [`view::VIEWPOINT_NAMES`]).
    pub fn new(name: &str, width: usize, height: usize) -> Option<Renderer> {
        let view = View::named(name, width, height)?;
        Some(Renderer {
            name: name.to_string(),
            view,
            background: Canvas::new(width, height, WALL),
            canvas: Canvas::new(width, height, WALL),
        })
    }

    /// Redraw the background for a new scene.
    pub fn prepare(&mut self, task: &dyn Task) {
        let v = self.view;
        let bg = &mut self.background;
        *bg = Canvas::new(v.width, v.height, WALL);
        let table = task.table_colour();
        bg.plane(
            &v,
            0.0,
            TABLE[0],
            TABLE[1],
            TABLE[2],
            TABLE[3],
            Label::Background,
            |x, y| {
                // A faint board pattern gives the table texture and a sense of scale.
                let board = ((x * 10.0).floor() as i32 + (y * 10.0).floor() as i32) & 1;
                let k = if board == 0 { 1.0 } else { 0.95 };
                Some([
                    (table[0] as f32 * k) as u8,
                    (table[1] as f32 * k) as u8,
                    (table[2] as f32 * k) as u8,
                ])
            },
        );
        arm::draw_base(bg, &v);
        task.draw_static(bg, &v);
    }

    /// Render the current state: background, then the arm and the task's moving objects.
    pub fn render(
        &mut self,
        frames: &ArmFrames,
        gripper: f64,
        task: &dyn Task,
        tool: &ToolState,
    ) -> &Canvas {
        self.canvas.copy_from(&self.background);
        arm::draw_arm(&mut self.canvas, &self.view, frames, gripper);
        task.draw_dynamic(&mut self.canvas, &self.view, tool);
        &self.canvas
    }
}
