//! V4L2 cameras through nokhwa: device listing, and a camera whose capture runs on its own
//! thread into a latest-frame slot, so [`Camera::latest`] never blocks the control loop.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nokhwa::pixel_format::RgbFormat;
use nokhwa::utils::{
    ApiBackend, CameraFormat, CameraIndex, FrameFormat, RequestedFormat, RequestedFormatType,
    Resolution,
};

use super::{Camera, CameraError, Frame};

/// A V4L2 device found by [`list`].
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceInfo {
    pub index: String,
    pub name: String,
    pub description: String,
}

/// List V4L2 capture devices. An empty list (not an error) when there are none.
pub fn list() -> Result<Vec<DeviceInfo>, CameraError> {
    if !std::path::Path::new("/dev").read_dir().is_ok_and(|mut d| {
        d.any(|e| e.is_ok_and(|e| e.file_name().to_string_lossy().starts_with("video")))
    }) {
        return Ok(Vec::new());
    }
    let found = nokhwa::query(ApiBackend::Video4Linux)
        .map_err(|e| CameraError::Open("v4l2".into(), e.to_string()))?;
    Ok(found
        .into_iter()
        .map(|c| DeviceInfo {
            index: c.index().to_string(),
            name: c.human_name(),
            description: c.description().to_string(),
        })
        .collect())
}

/// What to open.
#[derive(Debug, Clone, PartialEq)]
pub struct V4lConfig {
    /// Feature name ("top").
    pub name: String,
    /// Device index (`0`) or path (`/dev/video0`).
    pub device: String,
    pub width: u32,
    pub height: u32,
    pub fps: u32,
}

fn index_of(device: &str) -> Result<CameraIndex, CameraError> {
    let s = device.strip_prefix("/dev/video").unwrap_or(device);
    s.parse::<u32>().map(CameraIndex::Index).map_err(|_| {
        CameraError::Open(
            device.into(),
            "use a device index like 0 or a path like /dev/video0".into(),
        )
    })
}

struct Slot {
    frame: Option<Frame>,
    error: Option<String>,
}

/// A running V4L2 camera.
pub struct V4lCamera {
    config: V4lConfig,
    shape: (u32, u32),
    slot: Arc<Mutex<Slot>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl V4lCamera {
    /// Open the device and start capturing; `epoch` is time zero of the bench clock.
    pub fn open(config: V4lConfig, epoch: Instant) -> Result<V4lCamera, CameraError> {
        let index = index_of(&config.device)?;
        let slot = Arc::new(Mutex::new(Slot {
            frame: None,
            error: None,
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = mpsc::channel::<Result<(u32, u32), String>>();
        let thread = {
            let (slot, stop, cfg) = (slot.clone(), stop.clone(), config.clone());
            std::thread::Builder::new()
                .name(format!("camera-{}", config.name))
                .spawn(move || capture(index, cfg, epoch, slot, stop, tx))
                .map_err(|e| CameraError::Open(config.device.clone(), e.to_string()))?
        };
        let shape = match rx.recv_timeout(Duration::from_secs(10)) {
            Ok(Ok((w, h))) => (h, w),
            Ok(Err(e)) => return Err(CameraError::Open(config.device.clone(), e)),
            Err(_) => {
                return Err(CameraError::Open(
                    config.device.clone(),
                    "the device did not start streaming within 10 s".into(),
                ))
            }
        };
        Ok(V4lCamera {
            config,
            shape,
            slot,
            stop,
            thread: Some(thread),
        })
    }

    /// The capture thread's last error, if it stopped.
    pub fn error(&self) -> Option<String> {
        self.slot.lock().ok().and_then(|s| s.error.clone())
    }
}

fn capture(
    index: CameraIndex,
    cfg: V4lConfig,
    epoch: Instant,
    slot: Arc<Mutex<Slot>>,
    stop: Arc<AtomicBool>,
    tx: mpsc::Sender<Result<(u32, u32), String>>,
) {
    let format =
        RequestedFormat::new::<RgbFormat>(RequestedFormatType::Closest(CameraFormat::new(
            Resolution::new(cfg.width, cfg.height),
            FrameFormat::MJPEG,
            cfg.fps,
        )));
    let mut cam =
        match nokhwa::Camera::new(index, format).and_then(|mut c| c.open_stream().map(|_| c)) {
            Ok(c) => c,
            Err(e) => {
                let _ = tx.send(Err(e.to_string()));
                return;
            }
        };
    let res = cam.resolution();
    let _ = tx.send(Ok((res.width(), res.height())));
    let mut seq = 0;
    while !stop.load(Ordering::SeqCst) {
        let decoded = cam.frame().and_then(|b| b.decode_image::<RgbFormat>());
        match decoded {
            Ok(img) => {
                let frame = Frame {
                    width: img.width(),
                    height: img.height(),
                    rgb: Arc::new(img.into_raw()),
                    captured_at: epoch.elapsed().as_secs_f64(),
                    seq,
                };
                seq += 1;
                if let Ok(mut s) = slot.lock() {
                    s.frame = Some(frame);
                }
            }
            Err(e) => {
                if let Ok(mut s) = slot.lock() {
                    s.error = Some(e.to_string());
                }
                break;
            }
        }
    }
    let _ = cam.stop_stream();
}

impl Camera for V4lCamera {
    fn name(&self) -> &str {
        &self.config.name
    }
    fn shape(&self) -> (u32, u32) {
        self.shape
    }
    fn latest(&mut self) -> Option<Frame> {
        self.slot.lock().ok().and_then(|s| s.frame.clone())
    }
}

impl Drop for V4lCamera {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Capture for `duration` and return the achieved frames per second.
pub fn measure_fps(cam: &mut V4lCamera, duration: Duration) -> f64 {
    let start = Instant::now();
    let first = cam.latest().map(|f| f.seq);
    let mut last = first;
    while start.elapsed() < duration {
        std::thread::sleep(Duration::from_millis(5));
        if let Some(f) = cam.latest() {
            last = Some(f.seq);
        }
    }
    let frames = match (first, last) {
        (Some(a), Some(b)) => b - a,
        (None, Some(b)) => b + 1,
        _ => 0,
    };
    frames as f64 / start.elapsed().as_secs_f64()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_names_parse_and_bad_ones_explain() {
        assert_eq!(index_of("/dev/video2").unwrap(), CameraIndex::Index(2));
        assert_eq!(index_of("0").unwrap(), CameraIndex::Index(0));
        let e = index_of("usb-cam").unwrap_err().to_string();
        assert!(e.contains("/dev/video0"), "{e}");
    }

    #[test]
    fn opening_a_missing_device_is_an_error_not_a_panic() {
        let cfg = V4lConfig {
            name: "top".into(),
            device: "/dev/video97".into(),
            width: 640,
            height: 480,
            fps: 30,
        };
        assert!(V4lCamera::open(cfg, Instant::now()).is_err());
        assert!(list().is_ok());
    }
}
