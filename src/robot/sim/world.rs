//! The simulated world every part of the sim bench shares: six servos driving the SO-101, the
//! task scene, the demonstrator's trajectory (the leader), the fault injector and one renderer
//! per camera. Physics advances in fixed substeps; everything is seeded per episode, so the
//! same seed and the same sequence of calls give the same readings and frames.
//!
//! The demonstrator is the operator at the leader arm. Whoever runs episodes (a recording, a
//! policy trial) starts each with [`World::reset_episode`]; the operator demonstrates it once
//! and then waits at rest. In teleoperation there is nobody to start episodes, so the operator
//! works on its own ([`World::demonstrate_continuously`]): a new scene and demonstration
//! [`OPERATOR_PAUSE_S`] after each one ends.

use std::sync::Arc;

use rand::SeedableRng;
use rand_pcg::Pcg64;

use super::demonstrator::Trajectory;
use super::faults::Faults;
use super::kinematics::{self, ArmFrames, IkError};
use super::render::Renderer;
use super::servo::{ServoModel, ServoParams};
use super::tasks::{self, Task, ToolState, REST_STAGE};
use crate::camera::Frame;
use crate::robot::bench::TaskStatus;
use crate::robot::sim::FaultConfig;
use crate::robot::sim::TaskKind;
use crate::robot::{JointLimit, Joints, MotorHealth, Observation, NUM_JOINTS};

/// Physics substep, seconds (8 substeps per 30 fps control tick).
pub const SUBSTEP: f64 = 1.0 / 240.0;

/// A continuous operator waits this long at rest between two demonstrations (the follower
/// catches up and the task detector sees it parked).
pub const OPERATOR_PAUSE_S: f64 = 1.5;

/// Arm joints within this many degrees of the rest pose count as parked.
const REST_TOLERANCE_DEG: f32 = 4.0;
/// ... for this long.
const REST_HOLD_S: f64 = 0.3;

/// The rest pose: folded back over the base, clear of the table and of the cameras' views of
/// the workspace. The gripper value depends on the task (closed on a tool, or empty).
pub fn rest_pose(kind: TaskKind) -> Joints {
    let gripper = match kind {
        TaskKind::Fetching => 20.0,
        TaskKind::Feeding | TaskKind::Wiping => 10.0,
    };
    [0.0, -90.0, 85.0, 10.0, 0.0, gripper]
}

/// Joint limits of the simulated follower in LeRobot units.
pub fn joint_limits() -> [JointLimit; NUM_JOINTS] {
    let mut out = [JointLimit {
        min: 0.0,
        max: 100.0,
    }; NUM_JOINTS];
    for (o, (lo, hi)) in out.iter_mut().zip(kinematics::ARM_LIMITS_DEG.iter()) {
        *o = JointLimit {
            min: *lo as f32,
            max: *hi as f32,
        };
    }
    out
}

/// A camera's render cache.
struct CameraSlot {
    renderer: Renderer,
    seq: u64,
    last: Option<Frame>,
}

/// The shared simulated world.
pub struct World {
    kind: TaskKind,
    seed: u64,
    servos: Vec<ServoModel>,
    time: f64,
    episode_start: f64,
    task: Box<dyn Task>,
    demo: Trajectory,
    faults: Faults,
    cameras: Vec<CameraSlot>,
    rest: Joints,
    time_limit: f64,
    parked_since: Option<f64>,
    success_at: Option<f64>,
    torque: bool,
    /// The operator starts the next demonstration itself (see the module doc).
    continuous: bool,
    /// Readings carry the task's object positions (`[sim] environment_state`).
    publish_env_state: bool,
}

impl World {
    /// A world for `kind` with cameras `(name, width, height)`; unknown camera names are
    /// rejected by the caller (see [`Renderer::new`]).
    pub fn new(
        kind: TaskKind,
        cameras: Vec<Renderer>,
        faults: &FaultConfig,
        time_limit: f64,
        seed: u64,
    ) -> Result<World, IkError> {
        let mut servos = Vec::with_capacity(NUM_JOINTS);
        for j in 0..NUM_JOINTS {
            let p = if j == 5 {
                ServoParams::sts3215_gripper(seed.wrapping_add(j as u64))
            } else {
                ServoParams::sts3215_degrees(seed.wrapping_add(j as u64))
            };
            servos.push(ServoModel::new(p));
        }
        let mut rng = scene_rng(kind, seed);
        let task = tasks::build(kind, &mut rng);
        let rest = rest_pose(kind);
        let mut w = World {
            kind,
            seed,
            servos,
            time: 0.0,
            episode_start: 0.0,
            task,
            demo: Trajectory::hold(&rest),
            faults: Faults::new(faults, seed),
            cameras: cameras
                .into_iter()
                .map(|renderer| CameraSlot {
                    renderer,
                    seq: 0,
                    last: None,
                })
                .collect(),
            rest,
            time_limit,
            parked_since: None,
            success_at: None,
            torque: true,
            continuous: false,
            publish_env_state: false,
        };
        w.reset_episode(seed)?;
        Ok(w)
    }

    /// New randomized scene for `seed`; arm and demonstrator at rest. The caller runs the
    /// episodes from now on: the operator demonstrates this one, then waits at rest.
    pub fn reset_episode(&mut self, seed: u64) -> Result<(), IkError> {
        self.continuous = false;
        for (j, s) in self.servos.iter_mut().enumerate() {
            s.reset(self.rest[j] as f64);
            s.reseed(seed.wrapping_mul(0x9e37_79b9).wrapping_add(j as u64));
            s.set_torque(self.torque);
        }
        self.start_scene(seed)
    }

    /// The operator demonstrates back to back from now on: a new scene (the next seed) and
    /// its demonstration now, and again [`OPERATOR_PAUSE_S`] after each one ends, until the
    /// next [`World::reset_episode`]. The follower stays where it is.
    pub fn demonstrate_continuously(&mut self) -> Result<(), IkError> {
        self.continuous = true;
        self.start_scene(self.seed.wrapping_add(1))
    }

    /// The operator starts demonstrations itself.
    pub fn is_continuous(&self) -> bool {
        self.continuous
    }

    /// Scene, demonstration, faults and the task clock for `seed`, from now (servos untouched).
    fn start_scene(&mut self, seed: u64) -> Result<(), IkError> {
        self.seed = seed;
        let mut rng = scene_rng(self.kind, seed);
        self.task = tasks::build(self.kind, &mut rng);
        let script = self.task.script(&mut rng);
        let roll = 0.0;
        let plan = Trajectory::plan(&script, &self.rest, self.task.tool_offset(), roll, &mut rng);
        self.demo = match &plan {
            Ok(t) => t.clone(),
            Err(_) => Trajectory::hold(&self.rest),
        };
        self.faults = Faults::new(self.faults.config(), seed);
        self.episode_start = self.time;
        self.parked_since = None;
        self.success_at = None;
        let task: &dyn Task = self.task.as_ref();
        for c in self.cameras.iter_mut() {
            c.renderer.prepare(task);
            c.last = None;
        }
        plan.map(|_| ())
    }

    pub fn task_kind(&self) -> TaskKind {
        self.kind
    }

    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Bench time, seconds since the world was built.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Seconds since the episode started.
    pub fn elapsed(&self) -> f64 {
        self.time - self.episode_start
    }

    pub fn rest(&self) -> Joints {
        self.rest
    }

    /// Duration of the demonstrator's planned episode, seconds.
    pub fn demo_duration(&self) -> f64 {
        self.demo.duration()
    }

    /// Step physics in fixed substeps until the bench time reaches `t`.
    pub fn advance_to(&mut self, t: f64) {
        while self.time < t - 1e-9 {
            let h = (t - self.time).min(SUBSTEP);
            self.step(h);
        }
    }

    /// One physics substep of `dt` seconds.
    pub fn step(&mut self, dt: f64) {
        let block = self.task.gripper_block();
        self.servos[5].block_below(block);
        for s in self.servos.iter_mut() {
            s.step(dt);
        }
        self.time += dt;
        let (_, tool) = self.tool_state();
        self.task.update(&tool, dt);
        if self.task.stages().current_name() == Some(REST_STAGE) {
            let parked = (0..5).all(|j| {
                (self.servos[j].true_position() as f32 - self.rest[j]).abs() < REST_TOLERANCE_DEG
            });
            if parked {
                let since = *self.parked_since.get_or_insert(self.time);
                if self.time - since >= REST_HOLD_S {
                    self.task.stages_mut().reach(REST_STAGE);
                }
            } else {
                self.parked_since = None;
            }
        }
        if self.success_at.is_none() && self.task.stages().all_done() {
            self.success_at = Some(self.elapsed());
        }
        if self.continuous && self.elapsed() >= self.demo.duration() + OPERATOR_PAUSE_S {
            let next = self.seed.wrapping_add(1);
            if let Err(e) = self.start_scene(next) {
                // The operator holds at rest through this scene and tries the next one.
                tracing::warn!("sim: demonstrator cannot plan seed {next}: {e}");
            }
        }
    }

    /// True joint positions (degrees, gripper 0–100).
    pub fn true_joints(&self) -> Joints {
        let mut j = [0.0; NUM_JOINTS];
        for (o, s) in j.iter_mut().zip(self.servos.iter()) {
            *o = s.true_position() as f32;
        }
        j
    }

    /// Link frames and tool state of the follower now.
    pub fn tool_state(&self) -> (ArmFrames, ToolState) {
        let mut q = [0.0; 5];
        for (o, s) in q.iter_mut().zip(self.servos.iter()) {
            *o = s.true_position();
        }
        let gripper = self.servos[5].true_position();
        let frames = kinematics::forward(&q, gripper);
        let tool = ToolState {
            tool: frames.tool,
            gripper,
            pitch_deg: kinematics::tool_pitch_deg(&frames.tool),
        };
        (frames, tool)
    }

    /// Command goals (already clamped by the caller).
    pub fn set_goals(&mut self, goal: &Joints) {
        if !self.torque {
            return;
        }
        for (s, g) in self.servos.iter_mut().zip(goal.iter()) {
            s.set_goal(*g as f64);
        }
    }

    pub fn set_torque(&mut self, on: bool) {
        self.torque = on;
        for s in self.servos.iter_mut() {
            s.set_torque(on);
            if on {
                let p = s.true_position();
                s.set_goal(p);
            }
        }
    }

    pub fn torque(&self) -> bool {
        self.torque
    }

    /// Faults (mutable: dropped reads draw from the fault generator).
    pub fn faults_mut(&mut self) -> &mut Faults {
        &mut self.faults
    }

    /// Readings carry `observation.environment_state` from now on (off by default).
    pub fn publish_environment_state(&mut self, on: bool) {
        self.publish_env_state = on;
    }

    /// The task's object positions now (the layout of [`tasks::environment_state_names`]).
    pub fn environment_state(&self) -> Vec<f32> {
        let (_, tool) = self.tool_state();
        self.task.environment_state(&tool)
    }

    /// A follower reading: quantised, noisy positions, velocities and health with faults.
    pub fn observe(&mut self) -> Observation {
        let t = self.elapsed();
        let mut position = [0.0; NUM_JOINTS];
        let mut velocity = [0.0; NUM_JOINTS];
        let mut health = [MotorHealth::default(); NUM_JOINTS];
        for j in 0..NUM_JOINTS {
            let s = &mut self.servos[j];
            position[j] = s.position() as f32;
            velocity[j] = s.velocity() as f32;
            let mut h = MotorHealth {
                temperature_c: s.temperature_c() as f32,
                load_pct: s.load_pct() as f32,
                voltage_v: 12.1,
                error_bits: self.faults.error_bits(j, t),
            };
            if let Some(temp) = self.faults.temperature(j, t) {
                h.temperature_c = temp;
            }
            if self.faults.overloaded(j, t) {
                h.load_pct = 100.0;
            }
            health[j] = h;
        }
        Observation {
            position,
            velocity,
            health,
            timestamp: self.time,
            env_state: self.publish_env_state.then(|| self.environment_state()),
        }
    }

    /// Where the demonstrator has the leader arm now.
    pub fn leader_joints(&self) -> Joints {
        self.demo.at(self.elapsed())
    }

    /// Names of the cameras, in session order.
    pub fn camera_names(&self) -> Vec<String> {
        self.cameras
            .iter()
            .map(|c| c.renderer.name.clone())
            .collect()
    }

    /// (height, width) of camera `i`.
    pub fn camera_shape(&self, i: usize) -> (u32, u32) {
        self.cameras
            .get(i)
            .map(|c| (c.renderer.view.height as u32, c.renderer.view.width as u32))
            .unwrap_or((0, 0))
    }

    /// The newest frame of camera `i`: rendered on demand once per bench time, repeated while
    /// the camera is stalled by a fault.
    pub fn frame(&mut self, i: usize) -> Option<Frame> {
        let t = self.elapsed();
        let now = self.time;
        let (frames, tool) = self.tool_state();
        let gripper = tool.gripper;
        let task: &dyn Task = self.task.as_ref();
        let slot = self.cameras.get_mut(i)?;
        if let Some(last) = &slot.last {
            if last.captured_at == now || self.faults.camera_stalled(&slot.renderer.name, t) {
                return Some(last.clone());
            }
        }
        let canvas = slot.renderer.render(&frames, gripper, task, &tool);
        slot.seq += 1;
        let frame = Frame {
            width: canvas.width as u32,
            height: canvas.height as u32,
            rgb: Arc::new(canvas.rgb.clone()),
            captured_at: now,
            seq: slot.seq,
        };
        slot.last = Some(frame.clone());
        Some(frame)
    }

    /// Per camera, `true` where a task object is drawn in the current state.
    pub fn object_masks(&mut self) -> Vec<(String, Vec<bool>)> {
        let (frames, tool) = self.tool_state();
        let task: &dyn Task = self.task.as_ref();
        let mut out = Vec::with_capacity(self.cameras.len());
        for slot in self.cameras.iter_mut() {
            let canvas = slot.renderer.render(&frames, tool.gripper, task, &tool);
            let mask = canvas
                .label
                .iter()
                .map(|l| *l == super::render::canvas::Label::Object as u8)
                .collect();
            out.push((slot.renderer.name.clone(), mask));
        }
        out
    }

    /// The task detector's view of the episode.
    pub fn status(&self) -> TaskStatus {
        let st = self.task.stages();
        let success = self.success_at.is_some_and(|t| t <= self.time_limit);
        TaskStatus {
            task: self.kind.name().to_string(),
            stages: st.names().iter().map(|s| s.to_string()).collect(),
            stage_index: st.current(),
            stages_reached: st.reached_names(),
            success,
            progress: self.task.progress(),
            elapsed_s: self.elapsed(),
            time_limit_s: self.time_limit,
        }
    }
}

/// The scene generator of one task and seed.
fn scene_rng(kind: TaskKind, seed: u64) -> Pcg64 {
    let salt = match kind {
        TaskKind::Feeding => 0x0f33_d1e5,
        TaskKind::Wiping => 0x0017_e5a7,
        TaskKind::Fetching => 0x00fe_7c4e,
    };
    Pcg64::seed_from_u64(seed ^ (salt << 20))
}
