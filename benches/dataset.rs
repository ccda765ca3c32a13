//! Sustained recording benchmark: a 30 fps control loop pushes frames from two 480×640
//! cameras into `DatasetWriter` in real time. Reports push_frame latency (p50/p99/max),
//! control ticks over 1.5× the period, encoder-queue stalls, and save time, for image
//! (PNG) and video (ffmpeg) datasets.
//!
//! `cargo bench --bench dataset` (PACT_BENCH_SECONDS=60 for the full minute;
//! default 20 s per mode).

use std::sync::Arc;
use std::time::{Duration, Instant};

use pact::camera::Frame;
use pact::dataset::{DatasetSpec, DatasetWriter, EpisodeSink, FrameRecord};

const W: u32 = 640;
const H: u32 = 480;

/// Camera-like content: gradient, a moving bright square and sensor noise.
fn camera_frame(cam: usize, i: usize, noise: &mut u32) -> Frame {
    let mut rgb = vec![0u8; (W * H * 3) as usize];
    let (sx, sy) = ((i * 7) % (W as usize - 60), (i * 3) % (H as usize - 60));
    for y in 0..H as usize {
        for x in 0..W as usize {
            *noise = noise.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let n = (*noise >> 28) as u8;
            let p = (y * W as usize + x) * 3;
            let inside = x >= sx && x < sx + 60 && y >= sy && y < sy + 60;
            rgb[p] = if inside {
                250
            } else {
                (x * 200 / W as usize) as u8 + n
            };
            rgb[p + 1] = if inside {
                240
            } else {
                (y * 200 / H as usize) as u8 + n
            };
            rgb[p + 2] = (60 + cam * 80) as u8 + n;
        }
    }
    Frame {
        width: W,
        height: H,
        rgb: Arc::new(rgb),
        captured_at: i as f64 / 30.0,
        seq: i as u64,
    }
}

/// CPU time of the calling thread (separates work done in push_frame from time the thread
/// spent preempted on a busy machine).
fn thread_cpu_ms() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the valid timespec we pass.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 / 1e6
}

fn pct(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn run(video: bool, seconds: u64) {
    let dir = tempfile::tempdir().expect("tempdir");
    let root = dir.path().join("bench");
    let fps = 30u32;
    let spec = DatasetSpec {
        fps,
        robot_type: "so101_follower".into(),
        joint_names: (0..6).map(|j| format!("j{j}.pos")).collect(),
        cameras: vec![("top".into(), H, W), ("wrist".into(), H, W)],
        video,
        record_stage: false,
    };
    let mut w = DatasetWriter::create(&root, "local/bench", spec).expect("create");
    // pre-rendered frames (a camera delivers them; rendering is not the writer's cost)
    let mut noise = 1u32;
    let frames: Vec<[Frame; 2]> = (0..60)
        .map(|i| {
            [
                camera_frame(0, i, &mut noise),
                camera_frame(1, i, &mut noise),
            ]
        })
        .collect();
    let period = Duration::from_secs_f64(1.0 / fps as f64);
    let n = seconds as usize * fps as usize;
    let mut push_ms = Vec::with_capacity(n);
    let mut push_cpu_ms = Vec::with_capacity(n);
    let mut late_ticks = 0;
    w.begin_episode("bench").expect("begin");
    let start = Instant::now();
    for i in 0..n {
        let deadline = start + period * i as u32;
        if let Some(d) = deadline.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
        let tick = Instant::now();
        let [a, b] = &frames[i % frames.len()];
        let v = vec![i as f32; 6];
        let rec = FrameRecord {
            state: v.clone(),
            action: v.clone(),
            leader_action: v,
            images: vec![("top".into(), a.clone()), ("wrist".into(), b.clone())],
            wall_time: i as f64,
            stage: None,
        };
        let (t, c) = (Instant::now(), thread_cpu_ms());
        w.push_frame(rec).expect("push");
        let dt = t.elapsed();
        push_cpu_ms.push(thread_cpu_ms() - c);
        push_ms.push(dt.as_secs_f64() * 1e3);
        if tick.elapsed() > period.mul_f64(1.5) {
            late_ticks += 1;
        }
    }
    let loop_s = start.elapsed().as_secs_f64();
    let t = Instant::now();
    w.save_episode().expect("save");
    let save_s = t.elapsed().as_secs_f64();
    let stalls = w.encoder_stalls();
    drop(w);
    let bytes: u64 = walk_size(&root);
    push_ms.sort_by(f64::total_cmp);
    push_cpu_ms.sort_by(f64::total_cmp);
    println!(
        "{:<6} {:>4}s {:>6} frames x2 cams | push p50 {:.3} ms p99 {:.3} ms max {:.3} ms (thread CPU p99 {:.3} ms) | ticks >1.5x period: {} | encoder stalls: {} | loop {:.1}s | save_episode {:.2}s | {:.1} MB",
        if video { "video" } else { "image" },
        seconds,
        n,
        pct(&push_ms, 0.5),
        pct(&push_ms, 0.99),
        push_ms[push_ms.len() - 1],
        pct(&push_cpu_ms, 0.99),
        late_ticks,
        stalls,
        loop_s,
        save_s,
        bytes as f64 / 1e6
    );
}

fn walk_size(p: &std::path::Path) -> u64 {
    std::fs::read_dir(p)
        .map(|rd| {
            rd.flatten()
                .map(|e| {
                    let p = e.path();
                    if p.is_dir() {
                        walk_size(&p)
                    } else {
                        e.metadata().map(|m| m.len()).unwrap_or(0)
                    }
                })
                .sum()
        })
        .unwrap_or(0)
}

fn main() {
    let seconds: u64 = std::env::var("PACT_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    run(false, seconds);
    if pact::dataset::video::ffmpeg_available() {
        run(true, seconds);
    } else {
        println!("video: skipped (ffmpeg not installed)");
    }
}
