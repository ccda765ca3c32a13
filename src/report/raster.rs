//! Plain RGB rasters: the in-memory image type the figures exchange, PNG reading/writing with
//! errors that name the file, resizing, and the canvas helper that runs a plotters drawing
//! into a buffer and saves it.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::{BitMapBackend, DrawingArea, IntoDrawingArea, WHITE};

use super::{font, ReportError};

/// An 8-bit RGB image, row-major, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

impl RgbImage {
    /// A `width`×`height` image filled with one colour.
    pub fn filled(width: u32, height: u32, rgb: [u8; 3]) -> Self {
        let mut buf = Vec::with_capacity(width as usize * height as usize * 3);
        for _ in 0..width as usize * height as usize {
            buf.extend_from_slice(&rgb);
        }
        RgbImage {
            width,
            height,
            rgb: buf,
        }
    }

    /// Wrap a buffer, checking that its length is `width * height * 3`.
    pub fn from_raw(width: u32, height: u32, rgb: Vec<u8>) -> Option<Self> {
        (rgb.len() == width as usize * height as usize * 3).then_some(RgbImage {
            width,
            height,
            rgb,
        })
    }

    /// A camera frame as an image.
    pub fn from_frame(frame: &crate::camera::Frame) -> Option<Self> {
        Self::from_raw(frame.width, frame.height, frame.rgb.as_ref().clone())
    }

    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Resized with a triangle (bilinear) filter; smooth enough for camera frames.
    pub fn resized(&self, width: u32, height: u32) -> RgbImage {
        if (width, height) == (self.width, self.height) {
            return self.clone();
        }
        let Some(buf) = image::RgbImage::from_raw(self.width, self.height, self.rgb.clone()) else {
            return RgbImage::filled(width, height, [0, 0, 0]);
        };
        let out = image::imageops::resize(
            &buf,
            width.max(1),
            height.max(1),
            image::imageops::FilterType::Triangle,
        );
        RgbImage {
            width: out.width(),
            height: out.height(),
            rgb: out.into_raw(),
        }
    }

    /// Resized to fit in `max_w`×`max_h`, keeping the aspect ratio.
    pub fn fitted(&self, max_w: u32, max_h: u32) -> RgbImage {
        let s =
            (max_w as f64 / self.width.max(1) as f64).min(max_h as f64 / self.height.max(1) as f64);
        let w = ((self.width as f64 * s).round() as u32).max(1);
        let h = ((self.height as f64 * s).round() as u32).max(1);
        self.resized(w, h)
    }

    /// Copy `src` into `self` with its top-left corner at (x, y), clipped.
    pub fn blit(&mut self, src: &RgbImage, x: u32, y: u32) {
        for sy in 0..src.height {
            let ty = y + sy;
            if ty >= self.height {
                break;
            }
            let cols = src.width.min(self.width.saturating_sub(x)) as usize;
            if cols == 0 {
                return;
            }
            let s = (sy as usize * src.width as usize) * 3;
            let t = (ty as usize * self.width as usize + x as usize) * 3;
            self.rgb[t..t + cols * 3].copy_from_slice(&src.rgb[s..s + cols * 3]);
        }
    }

    /// Write as PNG.
    pub fn save_png(&self, path: &Path) -> Result<(), ReportError> {
        save_png(path, &self.rgb, self.width, self.height)
    }

    /// Read a PNG (or any format `image` decodes here) as RGB.
    pub fn load_png(path: &Path) -> Result<RgbImage, ReportError> {
        let img = image::open(path)
            .map_err(|source| ReportError::Image {
                path: path.to_path_buf(),
                source,
            })?
            .to_rgb8();
        Ok(RgbImage {
            width: img.width(),
            height: img.height(),
            rgb: img.into_raw(),
        })
    }
}

/// Write an RGB buffer as PNG, creating the parent directory.
pub fn save_png(path: &Path, rgb: &[u8], width: u32, height: u32) -> Result<(), ReportError> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| ReportError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
    }
    image::save_buffer_with_format(
        path,
        rgb,
        width,
        height,
        image::ColorType::Rgb8,
        image::ImageFormat::Png,
    )
    .map_err(|source| ReportError::Image {
        path: path.to_path_buf(),
        source,
    })
}

/// Run `draw` on a white `width`×`height` plotters canvas and return the pixels. Loads the
/// font first so text never silently disappears.
pub fn render<F>(path: &Path, width: u32, height: u32, draw: F) -> Result<RgbImage, ReportError>
where
    F: FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> Result<(), ReportError>,
{
    font::ensure_font()?;
    let mut buf = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| ReportError::draw(path, e))?;
        draw(&root)?;
        root.present().map_err(|e| ReportError::draw(path, e))?;
    }
    Ok(RgbImage {
        width,
        height,
        rgb: buf,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blit_clips_at_the_edges() {
        let mut dst = RgbImage::filled(4, 3, [0, 0, 0]);
        let src = RgbImage::filled(3, 3, [9, 8, 7]);
        dst.blit(&src, 2, 1);
        assert_eq!(dst.pixel(1, 1), [0, 0, 0]);
        assert_eq!(dst.pixel(2, 1), [9, 8, 7]);
        assert_eq!(dst.pixel(3, 2), [9, 8, 7]);
        assert_eq!(dst.pixel(3, 0), [0, 0, 0]);
    }

    #[test]
    fn png_round_trip_and_errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/a.png");
        let mut img = RgbImage::filled(5, 4, [10, 20, 30]);
        img.rgb[0] = 200;
        img.save_png(&p).unwrap();
        assert_eq!(RgbImage::load_png(&p).unwrap(), img);
        let missing = dir.path().join("missing.png");
        let msg = RgbImage::load_png(&missing).unwrap_err().to_string();
        assert!(msg.contains("missing.png"), "{msg}");
    }

    #[test]
    fn fitted_keeps_the_aspect_ratio() {
        let img = RgbImage::filled(128, 96, [1, 2, 3]);
        let f = img.fitted(400, 400);
        assert_eq!((f.width, f.height), (400, 300));
        assert_eq!(f.pixel(200, 150), [1, 2, 3]);
        assert!(RgbImage::from_raw(2, 2, vec![0; 11]).is_none());
    }
}
