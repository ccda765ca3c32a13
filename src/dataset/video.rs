//! Video through the ffmpeg command line: encode one episode's frames per camera (raw RGB
//! piped to stdin, the codec settings LeRobot uses) and decode an episode's frame range.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::OnceLock;

/// The ffmpeg binary (`PACT_FFMPEG` overrides `ffmpeg` on PATH).
pub fn ffmpeg_bin() -> PathBuf {
    std::env::var_os("PACT_FFMPEG")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("ffmpeg"))
}

fn encoders() -> &'static Option<String> {
    static ENCODERS: OnceLock<Option<String>> = OnceLock::new();
    ENCODERS.get_or_init(|| {
        let out = Command::new(ffmpeg_bin())
            .args(["-hide_banner", "-encoders"])
            .stdin(Stdio::null())
            .stderr(Stdio::null())
            .output()
            .ok()?;
        out.status
            .success()
            .then(|| String::from_utf8_lossy(&out.stdout).into_owned())
    })
}

/// Whether an ffmpeg that can encode video is installed.
pub fn ffmpeg_available() -> bool {
    video_codec(64, 64).is_some()
}

/// (ffmpeg encoder, codec name stored in info.json) for frames of `width`×`height`: libsvtav1
/// like LeRobot (it needs at least 64×64), else libx264. `PACT_VIDEO_CODEC=libx264` forces H.264.
pub fn video_codec(width: u32, height: u32) -> Option<(&'static str, &'static str)> {
    let enc = encoders().as_ref()?;
    let forced = std::env::var("PACT_VIDEO_CODEC").ok();
    let has = |n: &str| enc.lines().any(|l| l.split_whitespace().nth(1) == Some(n));
    let want_x264 = forced.as_deref() == Some("libx264") || width < 64 || height < 64;
    if !want_x264 && has("libsvtav1") {
        Some(("libsvtav1", "av1"))
    } else if has("libx264") {
        Some(("libx264", "h264"))
    } else {
        None
    }
}

/// An ffmpeg child turning raw RGB frames into one mp4.
pub struct VideoEncoder {
    child: Child,
    stdin: Option<ChildStdin>,
    frame_bytes: usize,
    pub frames: u64,
    pub path: PathBuf,
}

impl VideoEncoder {
    pub fn start(path: &Path, width: u32, height: u32, fps: u32) -> Result<VideoEncoder, String> {
        let (encoder, _) = video_codec(width, height)
            .ok_or("ffmpeg with libsvtav1 or libx264 is not installed")?;
        let mut cmd = Command::new(ffmpeg_bin());
        cmd.args([
            "-hide_banner",
            "-loglevel",
            "error",
            "-y",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
        ])
        .args([
            "-s",
            &format!("{width}x{height}"),
            "-r",
            &fps.to_string(),
            "-i",
            "-",
        ])
        .args([
            "-c:v", encoder, "-pix_fmt", "yuv420p", "-g", "2", "-crf", "30",
        ]);
        if encoder == "libsvtav1" {
            cmd.args(["-preset", "12"]);
        } else {
            cmd.args(["-preset", "veryfast"]);
        }
        cmd.args(["-f", "mp4"]).arg(path);
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|e| format!("cannot start {}: {e}", ffmpeg_bin().display()))?;
        let stdin = child.stdin.take();
        Ok(VideoEncoder {
            child,
            stdin,
            frame_bytes: (width * height * 3) as usize,
            frames: 0,
            path: path.to_path_buf(),
        })
    }

    pub fn write_frame(&mut self, rgb: &[u8]) -> Result<(), String> {
        if rgb.len() != self.frame_bytes {
            return Err(format!(
                "frame has {} bytes, expected {}",
                rgb.len(),
                self.frame_bytes
            ));
        }
        let stdin = self.stdin.as_mut().ok_or("encoder already closed")?;
        stdin
            .write_all(rgb)
            .map_err(|e| format!("ffmpeg stopped accepting frames: {e}"))?;
        self.frames += 1;
        Ok(())
    }

    /// Close the stream and wait for ffmpeg to write the file.
    pub fn finish(mut self) -> Result<u64, String> {
        drop(self.stdin.take());
        let out = self
            .child
            .wait_with_output()
            .map_err(|e| format!("waiting for ffmpeg failed: {e}"))?;
        if !out.status.success() {
            return Err(format!(
                "ffmpeg failed ({}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            ));
        }
        Ok(self.frames)
    }

    /// Kill ffmpeg and remove the partial file.
    pub fn abort(mut self) {
        drop(self.stdin.take());
        let _ = self.child.kill();
        let _ = self.child.wait();
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Decode `count` RGB frames of size `width`×`height` starting at `from_s` seconds.
pub fn decode_frames(
    path: &Path,
    from_s: f64,
    count: usize,
    width: u32,
    height: u32,
) -> Result<Vec<Vec<u8>>, String> {
    if count == 0 {
        return Ok(Vec::new());
    }
    let out = Command::new(ffmpeg_bin())
        .args([
            "-hide_banner",
            "-loglevel",
            "error",
            "-ss",
            &format!("{from_s:.6}"),
            "-i",
        ])
        .arg(path)
        .args([
            "-frames:v",
            &count.to_string(),
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
        ])
        .args(["-s", &format!("{width}x{height}"), "-"])
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot run {}: {e}", ffmpeg_bin().display()))?;
    if !out.status.success() {
        return Err(format!(
            "ffmpeg could not decode: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let fb = (width * height * 3) as usize;
    let got = out.stdout.len() / fb.max(1);
    if got < count {
        return Err(format!(
            "video holds {got} frames from {from_s:.3}s, the episode needs {count}"
        ));
    }
    Ok(out
        .stdout
        .chunks_exact(fb)
        .take(count)
        .map(<[u8]>::to_vec)
        .collect())
}
