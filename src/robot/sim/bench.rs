//! The simulated bench's devices: follower, leader, cameras, clock and task oracle, all views
//! onto one shared [`World`].

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

use super::world::{joint_limits, World};
use crate::camera::{Camera, Frame};
use crate::robot::bench::{BenchClock, TaskOracle, TaskStatus};
use crate::robot::{
    clamp_to_limits, Follower, JointLimit, Joints, Leader, Observation, RobotError, NUM_JOINTS,
};

/// The world handle every device holds.
pub type SharedWorld = Arc<Mutex<World>>;

/// Lock the world; a panic elsewhere must not take the bench down with it.
pub fn lock(world: &SharedWorld) -> MutexGuard<'_, World> {
    world.lock().unwrap_or_else(|e| e.into_inner())
}

/// The simulated SO-101 follower.
pub struct SimFollower {
    world: SharedWorld,
    connected: bool,
}

impl SimFollower {
    pub fn new(world: SharedWorld) -> Self {
        SimFollower {
            world,
            connected: false,
        }
    }
}

impl Follower for SimFollower {
    fn describe(&self) -> String {
        "sim so101".to_string()
    }
    fn connect(&mut self) -> Result<(), RobotError> {
        self.connected = true;
        Ok(())
    }
    fn read(&mut self) -> Result<Observation, RobotError> {
        if !self.connected {
            return Err(RobotError::Disconnected(
                "sim follower: call connect() first".into(),
            ));
        }
        let (latency, obs) = {
            let mut w = lock(&self.world);
            let latency = w.faults_mut().config().read_latency_ms;
            let dropped = w.faults_mut().drop_read();
            (latency, dropped.map(|_| w.observe()))
        };
        if latency > 0.0 {
            std::thread::sleep(std::time::Duration::from_secs_f64(latency / 1000.0));
        }
        obs
    }
    fn send_action(&mut self, goal: &Joints) -> Result<Joints, RobotError> {
        if !self.connected {
            return Err(RobotError::Disconnected(
                "sim follower: call connect() first".into(),
            ));
        }
        if goal.iter().any(|v| !v.is_finite()) {
            return Err(RobotError::Config(format!(
                "goal contains a non-finite value: {goal:?}"
            )));
        }
        let sent = clamp_to_limits(goal, &joint_limits());
        lock(&self.world).set_goals(&sent);
        Ok(sent)
    }
    fn set_torque(&mut self, enabled: bool) -> Result<(), RobotError> {
        lock(&self.world).set_torque(enabled);
        Ok(())
    }
    fn torque_enabled(&self) -> bool {
        lock(&self.world).torque()
    }
    fn limits(&self) -> [JointLimit; NUM_JOINTS] {
        joint_limits()
    }
    fn disconnect(&mut self) -> Result<(), RobotError> {
        lock(&self.world).set_torque(false);
        self.connected = false;
        Ok(())
    }
}

/// The leader arm, moved by the scripted demonstrator.
pub struct SimLeader {
    world: SharedWorld,
}

impl SimLeader {
    pub fn new(world: SharedWorld) -> Self {
        SimLeader { world }
    }
}

impl Leader for SimLeader {
    fn describe(&self) -> String {
        "sim demonstrator".to_string()
    }
    fn connect(&mut self) -> Result<(), RobotError> {
        Ok(())
    }
    fn read(&mut self) -> Result<Joints, RobotError> {
        Ok(lock(&self.world).leader_joints())
    }
    fn disconnect(&mut self) -> Result<(), RobotError> {
        Ok(())
    }
}

/// One rendered camera.
pub struct SimCamera {
    world: SharedWorld,
    index: usize,
    name: String,
    shape: (u32, u32),
}

impl SimCamera {
    pub fn new(world: SharedWorld, index: usize) -> Self {
        let (name, shape) = {
            let w = lock(&world);
            (
                w.camera_names().get(index).cloned().unwrap_or_default(),
                w.camera_shape(index),
            )
        };
        SimCamera {
            world,
            index,
            name,
            shape,
        }
    }
}

impl Camera for SimCamera {
    fn name(&self) -> &str {
        &self.name
    }
    fn shape(&self) -> (u32, u32) {
        self.shape
    }
    fn latest(&mut self) -> Option<Frame> {
        lock(&self.world).frame(self.index)
    }
}

/// The simulated clock: `advance_to` steps physics; with `realtime` it also keeps 1× wall time.
pub struct SimClock {
    world: SharedWorld,
    realtime: bool,
    /// Wall instant and bench time when pacing (re)started.
    anchor: Option<(Instant, f64)>,
}

impl SimClock {
    pub fn new(world: SharedWorld, realtime: bool) -> Self {
        SimClock {
            world,
            realtime,
            anchor: None,
        }
    }
}

impl BenchClock for SimClock {
    fn now(&self) -> f64 {
        lock(&self.world).time()
    }
    fn advance_to(&mut self, t: f64) {
        let now = {
            let mut w = lock(&self.world);
            w.advance_to(t);
            w.time()
        };
        if self.realtime {
            let (wall0, sim0) = *self.anchor.get_or_insert((Instant::now(), now));
            let due = (now - sim0) - wall0.elapsed().as_secs_f64();
            if due > 0.0 {
                std::thread::sleep(std::time::Duration::from_secs_f64(due));
            } else if due < -0.5 {
                // Far behind (the caller stalled): restart pacing rather than racing to catch up.
                self.anchor = Some((Instant::now(), now));
            }
        }
    }
    fn is_simulated(&self) -> bool {
        true
    }
}

/// Scene knowledge: task status, episode resets, object masks.
pub struct SimOracle {
    world: SharedWorld,
}

impl SimOracle {
    pub fn new(world: SharedWorld) -> Self {
        SimOracle { world }
    }
}

impl TaskOracle for SimOracle {
    fn status(&self) -> TaskStatus {
        lock(&self.world).status()
    }
    fn reset_episode(&mut self, seed: u64) {
        let mut w = lock(&self.world);
        if let Err(e) = w.reset_episode(seed) {
            // Every scene generator keeps its objects in reach; should one not, the arm holds
            // at rest for this episode (the demonstrator cannot plan it) and we say why.
            tracing::warn!("sim: demonstrator cannot plan seed {seed}: {e}");
        }
    }
    fn demonstrate_continuously(&mut self) {
        let mut w = lock(&self.world);
        if let Err(e) = w.demonstrate_continuously() {
            tracing::warn!(
                "sim: demonstrator cannot plan seed {}: {e}; it tries the next scene",
                w.seed()
            );
        }
    }
    fn rest_pose(&self) -> Joints {
        lock(&self.world).rest()
    }
    fn object_masks(&self) -> Vec<(String, Vec<bool>)> {
        lock(&self.world).object_masks()
    }
}
