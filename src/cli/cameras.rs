//! `pact cameras`: list V4L2 cameras and measure the frame rate each achieves at the requested
//! mode. On a machine without cameras it says so and exits successfully.

use std::time::{Duration, Instant};

use pact::camera::v4l::{list, measure_fps, V4lCamera, V4lConfig};
use pact::camera::Camera;

/// Arguments of `pact cameras`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Requested width.
    #[arg(long, default_value_t = 640)]
    pub width: u32,
    /// Requested height.
    #[arg(long, default_value_t = 480)]
    pub height: u32,
    /// Requested frame rate.
    #[arg(long, default_value_t = 30)]
    pub fps: u32,
    /// Seconds to measure each camera.
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
    /// Only list, do not open the devices.
    #[arg(long)]
    pub list_only: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let devices = list()?;
    if devices.is_empty() {
        println!("no V4L2 cameras found (no /dev/video* devices): plug a USB camera in, or use the simulated bench");
        return Ok(());
    }
    for d in devices {
        println!("camera {}: {} ({})", d.index, d.name, d.description);
        if args.list_only {
            continue;
        }
        let cfg = V4lConfig {
            name: format!("cam{}", d.index),
            device: d.index.clone(),
            width: args.width,
            height: args.height,
            fps: args.fps,
        };
        match V4lCamera::open(cfg, Instant::now()) {
            Err(e) => println!("    cannot open: {e}"),
            Ok(mut cam) => {
                let (h, w) = cam.shape();
                let fps = measure_fps(
                    &mut cam,
                    Duration::from_secs_f64(args.seconds.clamp(0.5, 60.0)),
                );
                println!(
                    "    requested {}x{} @ {} fps, got {w}x{h} @ {fps:.1} fps{}",
                    args.width,
                    args.height,
                    args.fps,
                    cam.error()
                        .map(|e| format!(" (stopped: {e})"))
                        .unwrap_or_default()
                );
            }
        }
    }
    Ok(())
}
