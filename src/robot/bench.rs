//! The bench: the hardware one session drives (follower, optional leader, cameras), the clock
//! that paces it, and — in the simulator — the task oracle that knows the scene.

use super::{Follower, Joints, Leader};
use crate::camera::Camera;

/// Paces the control loop. On hardware it sleeps on the wall clock; in the simulator it
/// advances the physics (and, when `realtime`, also sleeps so the console moves at 1×).
pub trait BenchClock: Send {
    /// Current time on this clock, seconds since the bench was built.
    fn now(&self) -> f64;
    /// Return once the clock has reached `t` (sleeping or simulating as needed).
    fn advance_to(&mut self, t: f64);
    /// True for a simulated clock (time is not wall time).
    fn is_simulated(&self) -> bool;
}

/// What the simulator's task detector says about the episode in progress.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TaskStatus {
    /// Task name ("feeding", "wiping", "fetching").
    pub task: String,
    /// All stage names of the task, in order.
    pub stages: Vec<String>,
    /// Index into `stages` of the stage in progress.
    pub stage_index: usize,
    /// Stages completed so far, in the order they were reached.
    pub stages_reached: Vec<String>,
    /// The success detector fired.
    pub success: bool,
    /// Task-specific progress in [0, 1] (e.g. share of the spill cleaned).
    pub progress: f32,
    /// Simulated seconds since the episode started.
    pub elapsed_s: f64,
    /// The task's time limit in seconds.
    pub time_limit_s: f64,
}

impl TaskStatus {
    pub fn stage(&self) -> &str {
        self.stages
            .get(self.stage_index)
            .map(String::as_str)
            .unwrap_or("done")
    }
    pub fn timed_out(&self) -> bool {
        self.elapsed_s >= self.time_limit_s
    }
}

/// Scene knowledge only a simulator has: scoring and episode resets.
pub trait TaskOracle: Send {
    /// Current task status.
    fn status(&self) -> TaskStatus;
    /// Start a new episode: new scene from `seed`, arm back at rest. The caller runs the
    /// episodes from then on (the sim's operator demonstrates this one, then waits).
    fn reset_episode(&mut self, seed: u64);
    /// The bench's own operator demonstrates back to back: a new scene and demonstration now,
    /// then another after each one ends, until the next `reset_episode`. The arm is not moved.
    fn demonstrate_continuously(&mut self) {}
    /// The rest pose the arm parks at.
    fn rest_pose(&self) -> Joints;
    /// Pixel masks of the task objects per camera (for saliency statistics), row-major,
    /// `true` where a task object is visible.
    fn object_masks(&self) -> Vec<(String, Vec<bool>)> {
        Vec::new()
    }
}

/// Everything a session drives.
pub struct Bench {
    pub follower: Box<dyn Follower>,
    pub leader: Option<Box<dyn Leader>>,
    pub cameras: Vec<Box<dyn Camera>>,
    pub clock: Box<dyn BenchClock>,
    pub oracle: Option<Box<dyn TaskOracle>>,
    /// Short backend label for the status line ("sim", "so101", "koch").
    pub backend: String,
}

/// Wall-clock pacing for real hardware.
pub struct WallClock {
    start: std::time::Instant,
}

impl WallClock {
    pub fn new() -> Self {
        WallClock {
            start: std::time::Instant::now(),
        }
    }
}

impl Default for WallClock {
    fn default() -> Self {
        Self::new()
    }
}

impl BenchClock for WallClock {
    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }
    fn advance_to(&mut self, t: f64) {
        let now = self.now();
        if t > now {
            std::thread::sleep(std::time::Duration::from_secs_f64(t - now));
        }
    }
    fn is_simulated(&self) -> bool {
        false
    }
}
