//! The one image resize of the policy's input path: the training loader (`pact train
//! --image-size`) and the runtime (camera frames to the checkpoint's input size) both call
//! [`resize_frame`], so a model sees at run time the pixels it was trained on.

use std::sync::Arc;

use image::imageops::{resize, FilterType};
use image::RgbImage;

use super::Frame;

/// Relative difference of aspect ratios above which a resize would distort the scene.
const MAX_ASPECT_MISMATCH: f64 = 0.02;

/// `frame` resized to `width × height` with a triangle (bilinear, antialiased when shrinking)
/// filter; the same frame when the size already matches. Capture time and sequence number are
/// kept.
pub fn resize_frame(frame: &Frame, width: u32, height: u32) -> Result<Frame, String> {
    if frame.width == width && frame.height == height {
        return Ok(frame.clone());
    }
    if width == 0 || height == 0 || frame.width == 0 || frame.height == 0 {
        return Err(format!(
            "cannot resize a {}x{} frame to {width}x{height}",
            frame.width, frame.height
        ));
    }
    let from = frame.width as f64 / frame.height as f64;
    let to = width as f64 / height as f64;
    if (from / to - 1.0).abs() > MAX_ASPECT_MISMATCH {
        return Err(format!(
            "a {}x{} frame has another aspect ratio than {width}x{height}; resizing would distort it (crop the camera or train at a matching --image-size)",
            frame.width, frame.height
        ));
    }
    let n = 3 * frame.width as usize * frame.height as usize;
    let pixels = frame.rgb.get(..n).ok_or_else(|| {
        format!(
            "a {}x{} frame buffer is too short",
            frame.width, frame.height
        )
    })?;
    let img = RgbImage::from_raw(frame.width, frame.height, pixels.to_vec())
        .ok_or_else(|| "frame buffer does not match its size".to_string())?;
    let out = resize(&img, width, height, FilterType::Triangle);
    Ok(Frame {
        width,
        height,
        rgb: Arc::new(out.into_raw()),
        captured_at: frame.captured_at,
        seq: frame.seq,
    })
}

/// `HxW` (e.g. `96x128`) as (height, width).
pub fn parse_image_size(s: &str) -> Result<(u32, u32), String> {
    let bad = || format!("{s:?}: expected HEIGHTxWIDTH, e.g. 96x128");
    let (h, w) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let h: u32 = h.trim().parse().map_err(|_| bad())?;
    let w: u32 = w.trim().parse().map_err(|_| bad())?;
    if h < 8 || w < 8 || h > 4096 || w > 4096 {
        return Err(format!(
            "{s:?}: each side must be between 8 and 4096 pixels"
        ));
    }
    Ok((h, w))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(w: u32, h: u32) -> Frame {
        let rgb = (0..h)
            .flat_map(|y| (0..w).flat_map(move |x| [(x * 255 / w) as u8, (y * 255 / h) as u8, 77]))
            .collect();
        Frame {
            width: w,
            height: h,
            rgb: Arc::new(rgb),
            captured_at: 1.5,
            seq: 9,
        }
    }

    #[test]
    fn shrinks_keeping_content_and_metadata() {
        let f = gradient(128, 96);
        let r = resize_frame(&f, 64, 48).unwrap();
        assert_eq!((r.width, r.height, r.rgb.len()), (64, 48, 64 * 48 * 3));
        assert_eq!((r.captured_at, r.seq), (1.5, 9));
        // The horizontal ramp survives: left dark, right bright, blue constant.
        let px = |x: u32, y: u32| r.pixel(x, y);
        assert!(
            px(2, 24)[0] < 20 && px(61, 24)[0] > 230,
            "{:?} {:?}",
            px(2, 24),
            px(61, 24)
        );
        assert_eq!(px(30, 30)[2], 77);
        // Same size: the same frame.
        assert_eq!(resize_frame(&f, 128, 96).unwrap(), f);
    }

    #[test]
    fn refuses_distortion_and_parses_sizes() {
        let f = gradient(128, 96);
        let e = resize_frame(&f, 64, 64).unwrap_err();
        assert!(e.contains("aspect ratio"), "{e}");
        assert_eq!(parse_image_size("96x128"), Ok((96, 128)));
        assert_eq!(parse_image_size("480X640"), Ok((480, 640)));
        assert!(parse_image_size("96").is_err());
        assert!(parse_image_size("4x4").is_err());
    }
}
