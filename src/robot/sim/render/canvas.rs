//! The raster target: RGB, depth and object labels per pixel, and the primitives the scene is
//! made of (shaded capsules/spheres and flat patterns on horizontal planes), depth-tested.

use super::view::View;

/// What a pixel shows, for object masks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Label {
    Background = 0,
    Arm = 1,
    Object = 2,
}

/// An RGB colour.
pub type Rgb = [u8; 3];

/// Colour, depth and label buffers of one image.
#[derive(Debug, Clone, PartialEq)]
pub struct Canvas {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
    pub depth: Vec<f32>,
    pub label: Vec<u8>,
}

impl Canvas {
    pub fn new(width: usize, height: usize, fill: Rgb) -> Canvas {
        let n = width * height;
        let mut rgb = Vec::with_capacity(n * 3);
        for _ in 0..n {
            rgb.extend_from_slice(&fill);
        }
        Canvas {
            width,
            height,
            rgb,
            depth: vec![f32::INFINITY; n],
            label: vec![Label::Background as u8; n],
        }
    }

    /// Overwrite this canvas with `other` (same size), reusing the buffers.
    pub fn copy_from(&mut self, other: &Canvas) {
        self.rgb.copy_from_slice(&other.rgb);
        self.depth.copy_from_slice(&other.depth);
        self.label.copy_from_slice(&other.label);
    }

    #[inline]
    fn put(&mut self, i: usize, depth: f32, c: Rgb, label: Label) {
        if depth < self.depth[i] {
            self.depth[i] = depth;
            self.rgb[i * 3] = c[0];
            self.rgb[i * 3 + 1] = c[1];
            self.rgb[i * 3 + 2] = c[2];
            self.label[i] = label as u8;
        }
    }

    /// A capsule (cylinder with round ends) from `a` to `b` of `radius` metres, shaded as a
    /// cylinder lit from the camera. A sphere is a capsule with `a == b`.
    pub fn capsule(
        &mut self,
        view: &View,
        a: [f32; 3],
        b: [f32; 3],
        radius: f32,
        c: Rgb,
        label: Label,
    ) {
        let (Some((ax, ay, az)), Some((bx, by, bz))) = (view.project(a), view.project(b)) else {
            return;
        };
        let ra = (view.focal * radius / az).max(0.75);
        let rb = (view.focal * radius / bz).max(0.75);
        let rmax = ra.max(rb);
        let x0 = (ax.min(bx) - rmax).floor().max(0.0) as isize;
        let x1 = (ax.max(bx) + rmax).ceil().min(self.width as f32 - 1.0) as isize;
        let y0 = (ay.min(by) - rmax).floor().max(0.0) as isize;
        let y1 = (ay.max(by) + rmax).ceil().min(self.height as f32 - 1.0) as isize;
        if x1 < x0 || y1 < y0 {
            return;
        }
        let (dx, dy) = (bx - ax, by - ay);
        let len2 = dx * dx + dy * dy;
        for py in y0..=y1 {
            let fy = py as f32 + 0.5;
            for px in x0..=x1 {
                let fx = px as f32 + 0.5;
                let t = if len2 > 1e-9 {
                    (((fx - ax) * dx + (fy - ay) * dy) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (qx, qy) = (ax + t * dx - fx, ay + t * dy - fy);
                let r = ra + t * (rb - ra);
                let d2 = qx * qx + qy * qy;
                if d2 >= r * r {
                    continue;
                }
                let bulge = (1.0 - d2 / (r * r)).sqrt();
                let depth = az + t * (bz - az) - radius * bulge;
                let shade = 0.55 + 0.45 * bulge;
                let col = [
                    (c[0] as f32 * shade) as u8,
                    (c[1] as f32 * shade) as u8,
                    (c[2] as f32 * shade) as u8,
                ];
                self.put(py as usize * self.width + px as usize, depth, col, label);
            }
        }
    }

    /// Paint the horizontal plane `z` over the world rectangle `[x0,x1]×[y0,y1]`, asking
    /// `shade(x, y)` for the colour at each pixel's intersection (None = leave the pixel).
    #[allow(clippy::too_many_arguments)]
    pub fn plane<F>(
        &mut self,
        view: &View,
        z: f32,
        x0: f32,
        x1: f32,
        y0: f32,
        y1: f32,
        label: Label,
        mut shade: F,
    ) where
        F: FnMut(f32, f32) -> Option<Rgb>,
    {
        let mut bx0 = f32::INFINITY;
        let mut bx1 = f32::NEG_INFINITY;
        let mut by0 = f32::INFINITY;
        let mut by1 = f32::NEG_INFINITY;
        for (x, y) in [(x0, y0), (x0, y1), (x1, y0), (x1, y1)] {
            match view.project([x, y, z]) {
                Some((px, py, _)) => {
                    bx0 = bx0.min(px);
                    bx1 = bx1.max(px);
                    by0 = by0.min(py);
                    by1 = by1.max(py);
                }
                None => {
                    bx0 = 0.0;
                    by0 = 0.0;
                    bx1 = self.width as f32;
                    by1 = self.height as f32;
                }
            }
        }
        let px0 = bx0.floor().max(0.0) as usize;
        let py0 = by0.floor().max(0.0) as usize;
        let px1 = (bx1.ceil() as isize).min(self.width as isize - 1);
        let py1 = (by1.ceil() as isize).min(self.height as isize - 1);
        if px1 < px0 as isize || py1 < py0 as isize {
            return;
        }
        for py in py0..=py1 as usize {
            for px in px0..=px1 as usize {
                let d = view.ray(px as f32 + 0.5, py as f32 + 0.5);
                if d[2].abs() < 1e-6 {
                    continue;
                }
                let t = (z - view.eye[2]) / d[2];
                if t <= 0.0 {
                    continue;
                }
                let x = view.eye[0] + t * d[0];
                let y = view.eye[1] + t * d[1];
                if x < x0 || x > x1 || y < y0 || y > y1 {
                    continue;
                }
                if let Some(c) = shade(x, y) {
                    self.put(py * self.width + px, t, c, label);
                }
            }
        }
    }
}

impl Canvas {
    /// An upright cylinder standing on `z0` up to `z1`: shaded side wall, and a top face in
    /// `top` (inside `inner` metres) with a `rim` ring out to `radius`.
    #[allow(clippy::too_many_arguments)]
    pub fn cylinder(
        &mut self,
        view: &View,
        centre: [f32; 2],
        z0: f32,
        z1: f32,
        radius: f32,
        inner: f32,
        side: Rgb,
        top: Rgb,
        rim: Rgb,
        label: Label,
    ) {
        let (cx, cy) = (centre[0], centre[1]);
        let mut bx0 = f32::INFINITY;
        let mut bx1 = f32::NEG_INFINITY;
        let mut by0 = f32::INFINITY;
        let mut by1 = f32::NEG_INFINITY;
        for z in [z0, z1] {
            for (dx, dy) in [
                (-radius, -radius),
                (-radius, radius),
                (radius, -radius),
                (radius, radius),
            ] {
                let Some((px, py, _)) = view.project([cx + dx, cy + dy, z]) else {
                    return;
                };
                bx0 = bx0.min(px);
                bx1 = bx1.max(px);
                by0 = by0.min(py);
                by1 = by1.max(py);
            }
        }
        let px0 = bx0.floor().max(0.0) as isize;
        let py0 = by0.floor().max(0.0) as isize;
        let px1 = (bx1.ceil() as isize).min(self.width as isize - 1);
        let py1 = (by1.ceil() as isize).min(self.height as isize - 1);
        let (ox, oy, oz) = (view.eye[0] - cx, view.eye[1] - cy, view.eye[2]);
        for py in py0..=py1 {
            for px in px0..=px1 {
                let d = view.ray(px as f32 + 0.5, py as f32 + 0.5);
                // Top face first (nearest when seen from above).
                let mut hit: Option<(f32, Rgb)> = None;
                if d[2].abs() > 1e-6 {
                    let t = (z1 - oz) / d[2];
                    if t > 0.0 {
                        let (x, y) = (ox + t * d[0], oy + t * d[1]);
                        let r2 = x * x + y * y;
                        if r2 <= radius * radius {
                            let c = if r2 <= inner * inner { top } else { rim };
                            hit = Some((t, c));
                        }
                    }
                }
                // Side wall: |o + t d|_xy = radius, nearest root with z in range.
                let a = d[0] * d[0] + d[1] * d[1];
                if a > 1e-9 {
                    let b = 2.0 * (ox * d[0] + oy * d[1]);
                    let c = ox * ox + oy * oy - radius * radius;
                    let disc = b * b - 4.0 * a * c;
                    if disc >= 0.0 {
                        let t = (-b - disc.sqrt()) / (2.0 * a);
                        let z = oz + t * d[2];
                        if t > 0.0 && z >= z0 && z <= z1 && hit.is_none_or(|(th, _)| t < th) {
                            let (nx, ny) = ((ox + t * d[0]) / radius, (oy + t * d[1]) / radius);
                            let inv = 1.0 / a.sqrt();
                            let facing = -(nx * d[0] + ny * d[1]) * inv;
                            let shade = 0.5 + 0.5 * facing.clamp(0.0, 1.0);
                            let col = [
                                (side[0] as f32 * shade) as u8,
                                (side[1] as f32 * shade) as u8,
                                (side[2] as f32 * shade) as u8,
                            ];
                            hit = Some((t, col));
                        }
                    }
                }
                if let Some((t, col)) = hit {
                    self.put(py as usize * self.width + px as usize, t, col, label);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearer_capsule_wins_the_depth_test() {
        let v = View::named("top", 64, 48).unwrap();
        let mut c = Canvas::new(64, 48, [0, 0, 0]);
        c.capsule(
            &v,
            [0.19, 0.0, 0.2],
            [0.19, 0.0, 0.2],
            0.03,
            [255, 0, 0],
            Label::Object,
        );
        c.capsule(
            &v,
            [0.19, 0.0, 0.1],
            [0.19, 0.0, 0.1],
            0.05,
            [0, 0, 255],
            Label::Arm,
        );
        let centre = (24 * 64 + 32) * 3;
        assert!(
            c.rgb[centre] > 100 && c.rgb[centre + 2] == 0,
            "{:?}",
            &c.rgb[centre..centre + 3]
        );
        assert_eq!(c.label[24 * 64 + 32], Label::Object as u8);
    }
}
