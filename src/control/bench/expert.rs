//! One headless expert episode: the demonstrator moves the leader, the follower copies it at
//! the session rate (as teleoperation does), the cameras render every tick, until the task
//! succeeds or its time limit runs out. Used by `pact sim --expert`, the tests and benches.

use std::time::Instant;

use super::sim::{build_sim_bench, SimError};
use crate::robot::bench::{Bench, TaskStatus};
use crate::robot::sim::TaskKind;
use crate::session::Session;

/// What one expert episode did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EpisodeReport {
    pub task: String,
    pub seed: u64,
    pub success: bool,
    /// Control ticks run (at the session fps).
    pub steps: usize,
    pub stages_reached: Vec<String>,
    /// Control ticks per wall-clock second (physics + both renders); the only field that is
    /// not determined by the seed.
    pub steps_per_s: f64,
    pub progress: f32,
    /// Simulated seconds the episode took.
    pub sim_time_s: f64,
    pub time_limit_s: f64,
}

/// Run one expert episode of `task` for `seed` on a bench built from `session` (its `[sim]`
/// task and seed are replaced, and it runs as fast as possible). `on_tick(step, bench)` is
/// called after every tick, e.g. to save frames.
pub fn run_expert_episode<E>(
    session: &Session,
    task: TaskKind,
    seed: u64,
    mut on_tick: impl FnMut(usize, &mut Bench) -> Result<(), E>,
) -> Result<Result<EpisodeReport, E>, SimError> {
    let mut s = session.clone();
    if let Some(sim) = s.sim.as_mut() {
        sim.task = task;
        sim.seed = seed;
        sim.realtime = false;
    }
    let mut bench = build_sim_bench(&s)?;
    let fps = s.session.fps as f64;
    let start = Instant::now();
    let _ = bench.follower.connect();
    let t0 = bench.clock.now();
    let limit = s.session.episode_time_s;
    let max_steps = (limit * fps).ceil() as usize;
    let mut steps = 0;
    let mut status = oracle_status(&bench);
    for step in 0..max_steps {
        if let Some(leader) = bench.leader.as_mut() {
            if let Ok(goal) = leader.read() {
                let _ = bench.follower.send_action(&goal);
            }
        }
        bench.clock.advance_to(t0 + (step + 1) as f64 / fps);
        let _ = bench.follower.read();
        for cam in bench.cameras.iter_mut() {
            let _ = cam.latest();
        }
        steps = step + 1;
        if let Err(e) = on_tick(step, &mut bench) {
            return Ok(Err(e));
        }
        status = oracle_status(&bench);
        if status.success {
            break;
        }
    }
    let wall = start.elapsed().as_secs_f64().max(1e-9);
    Ok(Ok(EpisodeReport {
        task: task.name().to_string(),
        seed,
        success: status.success,
        steps,
        stages_reached: status.stages_reached,
        steps_per_s: steps as f64 / wall,
        progress: status.progress,
        sim_time_s: status.elapsed_s,
        time_limit_s: status.time_limit_s,
    }))
}

fn oracle_status(bench: &Bench) -> TaskStatus {
    match &bench.oracle {
        Some(o) => o.status(),
        None => TaskStatus {
            task: String::new(),
            stages: Vec::new(),
            stage_index: 0,
            stages_reached: Vec::new(),
            success: false,
            progress: 0.0,
            elapsed_s: 0.0,
            time_limit_s: 0.0,
        },
    }
}

/// The built-in session of a task (the repository's `sessions/sim-<task>.toml`).
pub fn builtin_session(task: TaskKind) -> Session {
    let (name, text) = match task {
        TaskKind::Feeding => (
            "sessions/sim-feeding.toml",
            include_str!("../../../sessions/sim-feeding.toml"),
        ),
        TaskKind::Wiping => (
            "sessions/sim-wiping.toml",
            include_str!("../../../sessions/sim-wiping.toml"),
        ),
        TaskKind::Fetching => (
            "sessions/sim-fetching.toml",
            include_str!("../../../sessions/sim-fetching.toml"),
        ),
    };
    // The built-in files are part of the crate and covered by tests; a parse failure here is a
    // build defect, reported loudly rather than hidden.
    match Session::parse(text, std::path::Path::new(name)) {
        Ok(s) => s,
        Err(e) => panic!("built-in session {name} is invalid: {e}"),
    }
}
