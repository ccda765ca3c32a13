//! Background camera encoders: one worker thread per camera takes frames from a bounded queue,
//! encodes them (PNG, or raw RGB into an ffmpeg child for video) and accumulates image stats,
//! so the recorder's thread never waits on compression or disk.

use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::thread::JoinHandle;

use super::png::encode_rgb;
use super::stats::{FeatureStats, ImageStatsAcc};
use super::video::VideoEncoder;
use crate::camera::Frame;

/// What a camera's episode turned into: `frame-NNNNNN.png` files or `episode.mp4` in the
/// episode's staging directory.
#[derive(Debug, Default)]
pub struct CameraOutput {
    pub stats: Option<FeatureStats>,
    pub frames: u64,
}

/// Staged PNG of frame `i`.
pub fn png_path(dir: &Path, i: u64) -> PathBuf {
    dir.join(format!("frame-{i:06}.png"))
}

/// Staged mp4 of the episode.
pub fn mp4_path(dir: &Path) -> PathBuf {
    dir.join("episode.mp4")
}

enum Msg {
    Begin { dir: PathBuf, video: bool },
    Frame(Frame),
    End(mpsc::Sender<Result<CameraOutput, String>>),
    Abort,
}

/// Handle to one camera's encoder thread.
pub struct CameraWorker {
    name: String,
    tx: Option<SyncSender<Msg>>,
    handle: Option<JoinHandle<()>>,
}

struct Episode {
    dir: PathBuf,
    acc: ImageStatsAcc,
    video: Option<VideoEncoder>,
    frames: u64,
    error: Option<String>,
}

impl CameraWorker {
    /// Start the worker for a camera of `width`×`height`; `capacity` frames may queue up.
    pub fn spawn(name: &str, width: u32, height: u32, fps: u32, capacity: usize) -> CameraWorker {
        let (tx, rx) = mpsc::sync_channel(capacity.max(1));
        let label = name.to_string();
        let handle = std::thread::Builder::new()
            .name(format!("enc-{name}"))
            .spawn(move || run(rx, width, height, fps, label))
            .ok();
        CameraWorker {
            name: name.to_string(),
            tx: Some(tx),
            handle,
        }
    }

    fn send(&self, m: Msg) -> Result<(), String> {
        self.tx
            .as_ref()
            .ok_or("encoder stopped")?
            .send(m)
            .map_err(|_| format!("encoder thread of camera {} died", self.name))
    }

    /// Start an episode whose output goes to `dir` (created by the worker).
    pub fn begin(&self, dir: PathBuf, video: bool) -> Result<(), String> {
        self.send(Msg::Begin { dir, video })
    }

    /// Queue a frame. Returns `true` if the queue was full and the caller had to wait.
    pub fn push(&self, frame: Frame) -> Result<bool, String> {
        let tx = self.tx.as_ref().ok_or("encoder stopped")?;
        match tx.try_send(Msg::Frame(frame)) {
            Ok(()) => Ok(false),
            Err(TrySendError::Full(m)) => {
                self.send(m)?;
                Ok(true)
            }
            Err(TrySendError::Disconnected(_)) => {
                Err(format!("encoder thread of camera {} died", self.name))
            }
        }
    }

    /// Wait until every queued frame of the episode is encoded.
    pub fn end(&self) -> Result<CameraOutput, String> {
        let (tx, rx) = mpsc::channel();
        self.send(Msg::End(tx))?;
        rx.recv()
            .map_err(|_| format!("encoder thread of camera {} died", self.name))?
    }

    pub fn abort(&self) {
        let _ = self.send(Msg::Abort);
    }
}

impl Drop for CameraWorker {
    fn drop(&mut self) {
        if let Some(tx) = self.tx.take() {
            let _ = tx.send(Msg::Abort);
        }
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn run(rx: Receiver<Msg>, width: u32, height: u32, fps: u32, name: String) {
    let mut ep: Option<Episode> = None;
    while let Ok(msg) = rx.recv() {
        match msg {
            Msg::Begin { dir, video } => {
                if let Some(old) = ep.take().and_then(|e| e.video) {
                    old.abort();
                }
                let mut e = Episode {
                    dir: dir.clone(),
                    acc: ImageStatsAcc::default(),
                    video: None,
                    frames: 0,
                    error: None,
                };
                if let Err(err) = std::fs::create_dir_all(&dir) {
                    e.error = Some(format!("cannot create {}: {err}", dir.display()));
                } else if video {
                    match VideoEncoder::start(&mp4_path(&dir), width, height, fps) {
                        Ok(v) => e.video = Some(v),
                        Err(err) => e.error = Some(err),
                    }
                }
                ep = Some(e);
            }
            Msg::Frame(f) => {
                let Some(e) = ep.as_mut() else { continue };
                if e.error.is_some() {
                    continue;
                }
                if f.width != width
                    || f.height != height
                    || f.rgb.len() != (width * height * 3) as usize
                {
                    e.error = Some(format!(
                        "camera {name} delivered a {}x{} frame, the dataset expects {width}x{height}",
                        f.width, f.height
                    ));
                    continue;
                }
                e.acc.add_frame(&f.rgb, width, height);
                let r = match e.video.as_mut() {
                    Some(v) => v.write_frame(&f.rgb),
                    None => encode_rgb(&f.rgb, width, height).and_then(|p| {
                        let path = png_path(&e.dir, e.frames);
                        std::fs::write(&path, p)
                            .map_err(|err| format!("cannot write {}: {err}", path.display()))
                    }),
                };
                match r {
                    Ok(()) => e.frames += 1,
                    Err(err) => e.error = Some(format!("camera {name}: {err}")),
                }
            }
            Msg::End(reply) => {
                let out = match ep.take() {
                    None => Ok(CameraOutput::default()),
                    Some(e) => finish(e),
                };
                let _ = reply.send(out);
            }
            Msg::Abort => {
                if let Some(v) = ep.take().and_then(|e| e.video) {
                    v.abort();
                }
            }
        }
    }
    if let Some(v) = ep.take().and_then(|e| e.video) {
        v.abort();
    }
}

fn finish(e: Episode) -> Result<CameraOutput, String> {
    if let Some(err) = e.error {
        if let Some(v) = e.video {
            v.abort();
        }
        return Err(err);
    }
    if let Some(v) = e.video {
        v.finish()?;
    }
    Ok(CameraOutput {
        stats: e.acc.finish(),
        frames: e.frames,
    })
}
