//! Pinhole camera views of the bench: the named viewpoints ("top", "side") and the projection
//! from world points to pixels at any image size.

use crate::robot::sim::kinematics::Vec3;

/// Names of the viewpoints a simulated camera may use.
pub const VIEWPOINT_NAMES: [&str; 2] = ["top", "side"];

/// A pinhole camera: eye position, orthonormal axes and intrinsics for one image size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    pub eye: [f32; 3],
    pub forward: [f32; 3],
    pub right: [f32; 3],
    pub up: [f32; 3],
    /// Focal length in pixels.
    pub focal: f32,
    pub cx: f32,
    pub cy: f32,
    pub width: usize,
    pub height: usize,
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn normalize(a: [f32; 3]) -> [f32; 3] {
    let n = dot(a, a).sqrt().max(1e-9);
    [a[0] / n, a[1] / n, a[2] / n]
}

impl View {
    /// A camera at `eye` looking at `target`; `up_hint` fixes the roll; `hfov_deg` is the
    /// horizontal field of view, kept for every image size.
    pub fn look_at(
        eye: [f32; 3],
        target: [f32; 3],
        up_hint: [f32; 3],
        hfov_deg: f32,
        width: usize,
        height: usize,
    ) -> View {
        let forward = normalize(sub(target, eye));
        let right = normalize(cross(forward, up_hint));
        let up = cross(right, forward);
        let focal = (width as f32 / 2.0) / (hfov_deg.to_radians() / 2.0).tan();
        View {
            eye,
            forward,
            right,
            up,
            focal,
            cx: width as f32 / 2.0,
            cy: height as f32 / 2.0,
            width,
            height,
        }
    }

    /// The named viewpoint at an image size; None for an unknown name.
    pub fn named(name: &str, width: usize, height: usize) -> Option<View> {
        match name {
            // Above the workspace looking down; the far edge of the table is at the top.
            "top" => Some(View::look_at(
                [0.19, 0.0, 0.95],
                [0.19, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                40.0,
                width,
                height,
            )),
            // From the arm's right and above the table, looking down across the workspace.
            "side" => Some(View::look_at(
                [0.22, -0.70, 0.50],
                [0.19, 0.0, 0.06],
                [0.0, 0.0, 1.0],
                46.0,
                width,
                height,
            )),
            _ => None,
        }
    }

    /// Pixel coordinates (x right, y down) and depth along the view axis of a world point;
    /// None behind the camera.
    #[inline]
    pub fn project(&self, p: [f32; 3]) -> Option<(f32, f32, f32)> {
        let d = sub(p, self.eye);
        let z = dot(d, self.forward);
        if z < 0.02 {
            return None;
        }
        let x = self.cx + self.focal * dot(d, self.right) / z;
        let y = self.cy - self.focal * dot(d, self.up) / z;
        Some((x, y, z))
    }

    /// Ray direction through a pixel centre, scaled so its component along `forward` is 1.
    #[inline]
    pub fn ray(&self, px: f32, py: f32) -> [f32; 3] {
        let a = (px - self.cx) / self.focal;
        let b = -(py - self.cy) / self.focal;
        [
            self.forward[0] + a * self.right[0] + b * self.up[0],
            self.forward[1] + a * self.right[1] + b * self.up[1],
            self.forward[2] + a * self.right[2] + b * self.up[2],
        ]
    }
}

/// Convert a kinematics vector to the renderer's f32 points.
pub fn to_f32(p: Vec3) -> [f32; 3] {
    [p[0] as f32, p[1] as f32, p[2] as f32]
}
