//! Camera previews in half-block pixels: each cell shows two image rows as `▀` with the upper
//! pixel as foreground and the lower as background, scaled (nearest neighbour, aspect kept)
//! to the area.

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::Color;
use ratatui::Frame;

use crate::camera::Frame as CameraFrame;
use crate::ui::theme::{Role, Theme};

use super::panel::panel;

/// The sub-area (in cells) an image of `w`×`h` pixels fills inside `area`, centred, with
/// square pixels (one cell = one pixel wide, two pixels high).
pub fn fit(area: Rect, w: u32, h: u32) -> Rect {
    if w == 0 || h == 0 || area.width == 0 || area.height == 0 {
        return Rect::new(area.x, area.y, 0, 0);
    }
    let px_h = area.height as f64 * 2.0;
    let scale = (area.width as f64 / w as f64).min(px_h / h as f64);
    let cols = ((w as f64 * scale).floor() as u16).clamp(1, area.width);
    let rows = (((h as f64 * scale) / 2.0).floor() as u16).clamp(1, area.height);
    Rect::new(
        area.x + (area.width - cols) / 2,
        area.y + (area.height - rows) / 2,
        cols,
        rows,
    )
}

/// Paint `frame` into `target` (already fitted) of `buf`.
pub fn paint(buf: &mut Buffer, target: Rect, frame: &CameraFrame) {
    let (w, h) = (frame.width, frame.height);
    if target.width == 0 || target.height == 0 || frame.rgb.len() < (w * h * 3) as usize {
        return;
    }
    let px_rows = target.height as u32 * 2;
    let px = |x: u32, y: u32| {
        let i = ((y * w + x) * 3) as usize;
        Color::Rgb(frame.rgb[i], frame.rgb[i + 1], frame.rgb[i + 2])
    };
    for cy in 0..target.height {
        let y_top = (cy as u32 * 2) * h / px_rows;
        let y_bot = ((cy as u32 * 2 + 1) * h / px_rows).min(h - 1);
        for cx in 0..target.width {
            let x = (cx as u32 * w / target.width as u32).min(w - 1);
            if let Some(cell) = buf.cell_mut((target.x + cx, target.y + cy)) {
                cell.set_symbol("▀")
                    .set_fg(px(x, y_top))
                    .set_bg(px(x, y_bot));
            }
        }
    }
}

/// A titled preview panel with the frame's size, sequence number and age.
pub fn draw(
    f: &mut Frame,
    area: Rect,
    name: &str,
    frame: Option<&CameraFrame>,
    now: f64,
    theme: &Theme,
) {
    let title = match frame {
        Some(fr) => format!(
            "{name} {}×{} #{} {:.0} ms",
            fr.width,
            fr.height,
            fr.seq,
            ((now - fr.captured_at) * 1000.0).max(0.0)
        ),
        None => format!("{name} (no frame)"),
    };
    let block = panel(&title, theme);
    let inner = block.inner(area);
    f.render_widget(block, area);
    match frame {
        Some(fr) => {
            let target = fit(inner, fr.width, fr.height);
            paint(f.buffer_mut(), target, fr);
        }
        None => {
            f.render_widget(
                ratatui::widgets::Paragraph::new("waiting for frames")
                    .style(theme.style(Role::Muted)),
                inner,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn fit_keeps_aspect_and_centres() {
        // 128x96 into 40x12 cells = 40x24 px → height-bound: scale 0.25 → 32x24 px = 32x12
        let r = fit(Rect::new(0, 0, 40, 12), 128, 96);
        assert_eq!(r, Rect::new(4, 0, 32, 12));
    }

    #[test]
    fn half_block_pixels_carry_top_and_bottom_colours() {
        // 1x2 image: red over blue → one cell ▀ fg red bg blue
        let fr = CameraFrame {
            width: 1,
            height: 2,
            rgb: Arc::new(vec![255, 0, 0, 0, 0, 255]),
            captured_at: 0.0,
            seq: 0,
        };
        let mut buf = Buffer::empty(Rect::new(0, 0, 1, 1));
        paint(&mut buf, Rect::new(0, 0, 1, 1), &fr);
        let c = &buf[(0, 0)];
        assert_eq!(c.symbol(), "▀");
        assert_eq!(c.fg, Color::Rgb(255, 0, 0));
        assert_eq!(c.bg, Color::Rgb(0, 0, 255));
    }
}
