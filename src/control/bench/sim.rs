//! The simulated bench a session describes (`backend = "sim"`): the world of its `[sim]` task
//! and seed, a renderer per `[[cameras]]` entry, `[faults]`, and the follower, leader, cameras,
//! clock and oracle that share it.

use std::sync::{Arc, Mutex};

use crate::robot::bench::Bench;
use crate::robot::config::BackendKind;
use crate::robot::sim::{bench, render, World};
use crate::session::Session;

/// A session cannot be turned into a simulated bench; names the file and the key at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{path}: key `{key}`: {message}")]
pub struct SimError {
    pub path: String,
    pub key: String,
    pub message: String,
}

impl SimError {
    fn new(session: &Session, key: impl Into<String>, message: impl Into<String>) -> SimError {
        SimError {
            path: session.source.display().to_string(),
            key: key.into(),
            message: message.into(),
        }
    }
}

/// Build the simulated bench a session describes: backend "sim", the `[sim]` task and seed,
/// cameras from `[[cameras]]` (names pick the viewpoint: "top" or "side"), faults from
/// `[faults]`, the task time limit = `session.episode_time_s`; the follower's readings carry
/// the task's object positions with `[sim] environment_state = true` (see `robot::sim::tasks`).
pub fn build_sim_bench(session: &Session) -> Result<Bench, SimError> {
    if session.session.backend != BackendKind::Sim {
        return Err(SimError::new(
            session,
            "session.backend",
            format!(
                "is \"{}\"; the simulated bench needs backend = \"sim\"",
                session.session.backend.label()
            ),
        ));
    }
    let Some(sim) = &session.sim else {
        return Err(SimError::new(
            session,
            "sim",
            "backend = \"sim\" needs a [sim] section with `task = \"feeding\"|\"wiping\"|\"fetching\"`",
        ));
    };
    let mut renderers = Vec::with_capacity(session.cameras.len());
    for (i, c) in session.cameras.iter().enumerate() {
        let r = render::Renderer::new(&c.name, c.width as usize, c.height as usize).ok_or_else(
            || {
                SimError::new(
                    session,
                    format!("cameras[{i}].name"),
                    format!(
                        "`{}` is not a simulated viewpoint; the sim has: {}",
                        c.name,
                        render::view::VIEWPOINT_NAMES.join(", ")
                    ),
                )
            },
        )?;
        renderers.push(r);
    }
    let mut world = World::new(
        sim.task,
        renderers,
        &session.faults,
        session.session.episode_time_s,
        sim.seed,
    )
    .map_err(|e| {
        SimError::new(
            session,
            "sim.seed",
            format!("the demonstrator cannot plan this scene: {e}"),
        )
    })?;
    world.publish_environment_state(sim.environment_state);
    let world = Arc::new(Mutex::new(world));
    let n_cams = session.cameras.len();
    Ok(Bench {
        follower: Box::new(bench::SimFollower::new(world.clone())),
        leader: Some(Box::new(bench::SimLeader::new(world.clone()))),
        cameras: (0..n_cams)
            .map(|i| {
                Box::new(bench::SimCamera::new(world.clone(), i)) as Box<dyn crate::camera::Camera>
            })
            .collect(),
        clock: Box::new(bench::SimClock::new(world.clone(), sim.realtime)),
        oracle: Some(Box::new(bench::SimOracle::new(world))),
        backend: "sim".to_string(),
    })
}
