//! Cameras: the frame type and the non-blocking camera trait shared by the simulated renderer
//! and real V4L2 devices.

pub mod resize;
pub mod v4l;

use std::sync::Arc;

/// An RGB8 image (row-major, 3 bytes per pixel) with its capture time.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    pub rgb: Arc<Vec<u8>>,
    /// Capture time, seconds on the bench clock.
    pub captured_at: f64,
    /// Monotonic frame counter of this camera.
    pub seq: u64,
}

impl Frame {
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = ((y * self.width + x) * 3) as usize;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}

/// Camera failures.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    #[error("camera {0} could not be opened: {1}")]
    Open(String, String),
    #[error("camera {0} is disconnected")]
    Disconnected(String),
}

/// A camera: `latest` returns the newest frame without ever blocking the caller.
pub trait Camera: Send {
    /// Feature name ("top", "side"): the dataset key is `observation.images.<name>`.
    fn name(&self) -> &str;
    /// (height, width) of the frames this camera delivers.
    fn shape(&self) -> (u32, u32);
    /// Newest frame, or None if none has arrived yet. Never blocks.
    fn latest(&mut self) -> Option<Frame>;
}
