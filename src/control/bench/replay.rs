//! Re-create a recorded sim episode to recover what only the simulator knows about its frames
//! (the task-object pixel masks used by saliency statistics). `pact record` resets the scene
//! with seed = session seed + episode index; a bench built from the same session and reset
//! with that seed has the same scene, and sending the recorded actions as goals, one per
//! frame period, drives the same servo physics through the same trajectory. The replay
//! returns the rendered frames next to the masks so the caller can measure how faithful it
//! was (rendered vs recorded pixels) instead of trusting it.

use crate::camera::Frame;
use crate::robot::Joints;
use crate::session::Session;

use super::sim::{build_sim_bench, SimError};

/// What the replay saw at one requested frame.
#[derive(Debug, Clone)]
pub struct ReplayedFrame {
    /// Frame index within the episode.
    pub index: usize,
    /// Per camera (session order): the frame the replayed scene renders.
    pub frames: Vec<(String, Frame)>,
    /// Per camera: `true` where a task object is drawn, row-major.
    pub masks: Vec<(String, Vec<bool>)>,
    /// The replayed follower position (degrees; gripper 0–100).
    pub position: Joints,
}

/// Replay failures.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Sim(#[from] SimError),
    #[error("{0}")]
    Bench(String),
}

/// Replay `actions` (one per frame at `fps`) in a scene built from `session` and reset with
/// `seed`, and return the state at each frame index in `wanted` (sorted or not; indices past
/// the end are ignored). Frame `i` is observed before action `i` is sent, as in recording.
pub fn replay_episode(
    session: &Session,
    seed: u64,
    fps: u32,
    actions: &[Joints],
    wanted: &[usize],
) -> Result<Vec<ReplayedFrame>, ReplayError> {
    let mut s = session.clone();
    if let Some(sim) = s.sim.as_mut() {
        sim.realtime = false;
    }
    let mut bench = build_sim_bench(&s)?;
    let bench_err = |e: crate::robot::RobotError| ReplayError::Bench(e.to_string());
    let oracle = bench
        .oracle
        .as_mut()
        .ok_or_else(|| ReplayError::Bench("the simulated bench has no task oracle".into()))?;
    oracle.reset_episode(seed);
    bench.follower.connect().map_err(bench_err)?;
    bench.follower.set_torque(true).map_err(bench_err)?;
    let period = 1.0 / fps.max(1) as f64;
    let t0 = bench.clock.now();
    let last = wanted.iter().copied().max().unwrap_or(0);
    let mut out = Vec::new();
    for (i, goal) in actions.iter().enumerate().take(last + 1) {
        bench.clock.advance_to(t0 + i as f64 * period);
        if wanted.contains(&i) {
            let frames = bench
                .cameras
                .iter_mut()
                .filter_map(|c| c.latest().map(|f| (c.name().to_string(), f)))
                .collect();
            let masks = bench
                .oracle
                .as_ref()
                .map(|o| o.object_masks())
                .unwrap_or_default();
            let position = bench.follower.read().map_err(bench_err)?.position;
            out.push(ReplayedFrame {
                index: i,
                frames,
                masks,
                position,
            });
        }
        bench.follower.send_action(goal).map_err(bench_err)?;
    }
    Ok(out)
}

/// Names of a task's sub-task stages, in order (the values of `observation.stage` index it).
pub fn stage_names(kind: crate::robot::sim::TaskKind) -> Vec<String> {
    use rand::SeedableRng;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0);
    crate::robot::sim::tasks::build(kind, &mut rng)
        .stages()
        .names()
        .iter()
        .map(|s| s.to_string())
        .collect()
}

/// Share of pixels whose colour differs by at most `tol` on every channel (the replay's
/// fidelity against a recorded frame; 0 when the sizes differ).
pub fn pixel_agreement(a: &Frame, b: &Frame, tol: u8) -> f64 {
    if a.width != b.width || a.height != b.height || a.rgb.len() != b.rgb.len() {
        return 0.0;
    }
    let n = a.rgb.len() / 3;
    if n == 0 {
        return 0.0;
    }
    let same = a
        .rgb
        .chunks_exact(3)
        .zip(b.rgb.chunks_exact(3))
        .filter(|(p, q)| (0..3).all(|k| p[k].abs_diff(q[k]) <= tol))
        .count();
    same as f64 / n as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn session() -> Session {
        Session::load(Path::new("sessions/sim-feeding.toml")).unwrap()
    }

    #[test]
    fn replay_is_deterministic_and_masks_match_the_frames() {
        let s = session();
        let rest = crate::robot::sim::rest_pose(crate::robot::sim::TaskKind::Feeding);
        let actions: Vec<Joints> = (0..20)
            .map(|i| {
                let mut a = rest;
                a[0] += i as f32 * 0.5;
                a
            })
            .collect();
        let a = replay_episode(&s, 7, 30, &actions, &[0, 10, 19, 99]).unwrap();
        let b = replay_episode(&s, 7, 30, &actions, &[19, 10, 0]).unwrap();
        assert_eq!(a.len(), 3, "frame 99 is past the end");
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.index, y.index);
            assert_eq!(x.position, y.position);
            for ((_, fx), (_, fy)) in x.frames.iter().zip(&y.frames) {
                assert_eq!(pixel_agreement(fx, fy, 0), 1.0);
            }
        }
        // The arm followed the goals; every camera has a mask of its frame's size with some
        // object pixels.
        assert!(
            a[2].position[0] > a[0].position[0] + 2.0,
            "{:?}",
            a[2].position
        );
        for (name, mask) in &a[0].masks {
            let (_, f) = a[0].frames.iter().find(|(n, _)| n == name).unwrap();
            assert_eq!(mask.len(), (f.width * f.height) as usize);
            assert!(mask.iter().any(|m| *m), "{name}: no object pixels");
        }
        assert!(stage_names(crate::robot::sim::TaskKind::Feeding).len() >= 2);
        // A different seed is a different scene.
        let c = replay_episode(&s, 8, 30, &actions, &[0]).unwrap();
        assert!(pixel_agreement(&a[0].frames[0].1, &c[0].frames[0].1, 0) < 1.0);
    }
}
