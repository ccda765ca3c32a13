//! Shared test set-up. Here: a recording mock bench for control-loop tests — every follower
//! call is logged with its time, faults are switched on through shared state, and the clock
//! is manual. [`emulated`]: calibrations, emulated servo chains and SO-101 drivers on them.
//! [`sim_demos`]: sim demonstrations recorded through the control loop and a tiny policy trained on them.
//! [`pty`]: the real console on a pseudo-terminal. [`ui_fixture`]: deterministic console
//! snapshots for the screen tests and the UI benchmark.
#![allow(dead_code)]

pub mod cli;
pub mod emulated;
pub mod pty;
pub mod sim_demos;
pub mod ui_fixture;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use pact::camera::{Camera, Frame};
use pact::dataset::{DatasetError, EpisodeSink, FrameRecord};
use pact::policy::{Policy, PolicyError, PolicyInput, PolicySpec};
use pact::robot::bench::{Bench, BenchClock};
use pact::robot::{
    Follower, JointLimit, Joints, Leader, MotorHealth, Observation, RobotError, NUM_JOINTS,
};
use pact::session::Session;

#[derive(Debug, Clone, PartialEq)]
pub enum Call {
    Read,
    Send(Joints),
    Torque(bool),
    Disconnect,
}

#[derive(Debug)]
pub struct MockState {
    pub position: Joints,
    pub torque: bool,
    pub calls: Vec<(Instant, Call)>,
    /// Remaining reads that fail with a timeout (u32::MAX = all).
    pub fail_reads: u32,
    pub read_delay: Duration,
    pub health: [MotorHealth; NUM_JOINTS],
    pub leader: Joints,
    pub time: f64,
    pub camera_stall_after: Option<f64>,
}

pub type Shared = Arc<Mutex<MockState>>;

pub struct MockFollower(pub Shared);

impl Follower for MockFollower {
    fn describe(&self) -> String {
        "mock".into()
    }
    fn connect(&mut self) -> Result<(), RobotError> {
        Ok(())
    }
    fn read(&mut self) -> Result<Observation, RobotError> {
        let delay = self.0.lock().unwrap().read_delay;
        if !delay.is_zero() {
            std::thread::sleep(delay);
        }
        let mut s = self.0.lock().unwrap();
        s.calls.push((Instant::now(), Call::Read));
        if s.fail_reads > 0 {
            if s.fail_reads != u32::MAX {
                s.fail_reads -= 1;
            }
            return Err(RobotError::Timeout {
                id: 3,
                waited: Duration::from_millis(50),
            });
        }
        Ok(Observation {
            position: s.position,
            velocity: [0.0; NUM_JOINTS],
            health: s.health,
            timestamp: s.time,
            env_state: None,
        })
    }
    fn send_action(&mut self, goal: &Joints) -> Result<Joints, RobotError> {
        let mut s = self.0.lock().unwrap();
        s.calls.push((Instant::now(), Call::Send(*goal)));
        if s.torque {
            s.position = *goal;
        }
        Ok(*goal)
    }
    fn set_torque(&mut self, enabled: bool) -> Result<(), RobotError> {
        let mut s = self.0.lock().unwrap();
        s.calls.push((Instant::now(), Call::Torque(enabled)));
        s.torque = enabled;
        Ok(())
    }
    fn torque_enabled(&self) -> bool {
        self.0.lock().unwrap().torque
    }
    fn limits(&self) -> [JointLimit; NUM_JOINTS] {
        let mut l = [JointLimit {
            min: -150.0,
            max: 150.0,
        }; NUM_JOINTS];
        l[5] = JointLimit {
            min: 0.0,
            max: 100.0,
        };
        l
    }
    fn disconnect(&mut self) -> Result<(), RobotError> {
        let mut s = self.0.lock().unwrap();
        s.calls.push((Instant::now(), Call::Disconnect));
        s.torque = false;
        Ok(())
    }
}

pub struct MockLeader(pub Shared);

impl Leader for MockLeader {
    fn describe(&self) -> String {
        "mock leader".into()
    }
    fn connect(&mut self) -> Result<(), RobotError> {
        Ok(())
    }
    fn read(&mut self) -> Result<Joints, RobotError> {
        Ok(self.0.lock().unwrap().leader)
    }
    fn disconnect(&mut self) -> Result<(), RobotError> {
        Ok(())
    }
}

/// A manual clock: `advance_to` jumps; `simulated` decides the loop's inference timing.
pub struct MockClock {
    pub state: Shared,
    pub simulated: bool,
}

impl BenchClock for MockClock {
    fn now(&self) -> f64 {
        self.state.lock().unwrap().time
    }
    fn advance_to(&mut self, t: f64) {
        let mut s = self.state.lock().unwrap();
        if t > s.time {
            s.time = t;
        }
    }
    fn is_simulated(&self) -> bool {
        self.simulated
    }
}

/// Wall clock for threaded tests (not simulated: the loop waits on its command channel).
pub struct Wall(pub Instant);
impl BenchClock for Wall {
    fn now(&self) -> f64 {
        self.0.elapsed().as_secs_f64()
    }
    fn advance_to(&mut self, t: f64) {
        let now = self.now();
        if t > now {
            std::thread::sleep(Duration::from_secs_f64(t - now));
        }
    }
    fn is_simulated(&self) -> bool {
        false
    }
}

pub struct MockCamera {
    pub name: String,
    pub state: Shared,
    pub seq: u64,
}

impl Camera for MockCamera {
    fn name(&self) -> &str {
        &self.name
    }
    fn shape(&self) -> (u32, u32) {
        (4, 6)
    }
    fn latest(&mut self) -> Option<Frame> {
        let s = self.state.lock().unwrap();
        let t = match s.camera_stall_after {
            Some(stall) if s.time > stall => stall,
            _ => s.time,
        };
        self.seq += 1;
        Some(Frame {
            width: 6,
            height: 4,
            rgb: Arc::new(vec![0; 72]),
            captured_at: t,
            seq: self.seq,
        })
    }
}

pub fn shared() -> Shared {
    Arc::new(Mutex::new(MockState {
        position: [0.0; NUM_JOINTS],
        torque: false,
        calls: Vec::new(),
        fail_reads: 0,
        read_delay: Duration::ZERO,
        health: [MotorHealth {
            temperature_c: 30.0,
            load_pct: 5.0,
            voltage_v: 12.0,
            error_bits: 0,
        }; NUM_JOINTS],
        leader: [0.0; NUM_JOINTS],
        time: 0.0,
        camera_stall_after: None,
    }))
}

/// A bench of mock parts: leader, two cameras (`top`, `side`), manual clock.
pub fn bench(state: &Shared, simulated: bool) -> Bench {
    Bench {
        follower: Box::new(MockFollower(state.clone())),
        leader: Some(Box::new(MockLeader(state.clone()))),
        cameras: ["top", "side"]
            .iter()
            .map(|n| {
                Box::new(MockCamera {
                    name: n.to_string(),
                    state: state.clone(),
                    seq: 0,
                }) as Box<dyn Camera>
            })
            .collect(),
        clock: Box::new(MockClock {
            state: state.clone(),
            simulated,
        }),
        oracle: None,
        backend: "mock".into(),
    }
}

pub fn session(extra: &str) -> Session {
    let text = format!(
        "[session]\nname = \"test\"\nbackend = \"sim\"\nfps = 30\nepisode_time_s = 1.0\nreset_time_s = 0.2\nepisodes = 2\n[sim]\ntask = \"feeding\"\nseed = 7\nrealtime = false\n{extra}"
    );
    Session::parse(&text, std::path::Path::new("test.toml")).expect("test session")
}

/// Calls recorded after index `from`.
pub fn calls(state: &Shared) -> Vec<(Instant, Call)> {
    state.lock().unwrap().calls.clone()
}

/// An in-memory dataset sink.
#[derive(Default)]
pub struct MemorySink {
    pub open: Option<Vec<FrameRecord>>,
    pub saved: Arc<Mutex<Vec<Vec<FrameRecord>>>>,
    pub discarded: Arc<Mutex<usize>>,
    /// Indices of the episodes saved as failed demonstrations.
    pub failed: Arc<Mutex<Vec<usize>>>,
}

impl EpisodeSink for MemorySink {
    fn begin_episode(&mut self, _task: &str) -> Result<(), DatasetError> {
        self.open = Some(Vec::new());
        Ok(())
    }
    fn push_frame(&mut self, frame: FrameRecord) -> Result<(), DatasetError> {
        self.open.as_mut().expect("episode open").push(frame);
        Ok(())
    }
    fn save_episode(&mut self) -> Result<usize, DatasetError> {
        let ep = self.open.take().expect("episode open");
        let mut s = self.saved.lock().unwrap();
        s.push(ep);
        Ok(s.len() - 1)
    }
    fn save_failed_episode(&mut self) -> Result<usize, DatasetError> {
        let k = self.save_episode()?;
        self.failed.lock().unwrap().push(k);
        Ok(k)
    }
    fn discard_episode(&mut self) -> Result<(), DatasetError> {
        self.open = None;
        *self.discarded.lock().unwrap() += 1;
        Ok(())
    }
    fn totals(&self) -> (usize, usize) {
        let s = self.saved.lock().unwrap();
        (s.len(), s.iter().map(Vec::len).sum())
    }
    fn finish(&mut self) -> Result<(), DatasetError> {
        Ok(())
    }
}

/// A policy that returns a constant chunk moving joint 0 to `target`, after `delay`.
pub struct ConstPolicy {
    pub spec: PolicySpec,
    pub target: f32,
    pub delay: Duration,
    pub phases: Arc<Mutex<Vec<f32>>>,
}

impl ConstPolicy {
    pub fn new(target: f32, delay: Duration) -> Self {
        ConstPolicy {
            spec: PolicySpec {
                arch: "pact".into(),
                dim: 32,
                chunk_size: 5,
                n_action_steps: 5,
                temporal_ensemble_coeff: Some(0.01),
                state_dim: 6,
                action_dim: 6,
                cameras: vec![("top".into(), [3, 4, 6]), ("side".into(), [3, 4, 6])],
                fps: Some(30),
                num_parameters: 10,
                max_episode_length: None,
                env_state_dim: 0,
            },
            target,
            delay,
            phases: Arc::default(),
        }
    }
}

impl Policy for ConstPolicy {
    fn spec(&self) -> &PolicySpec {
        &self.spec
    }
    fn predict_chunk(&mut self, input: &PolicyInput) -> Result<Vec<Vec<f32>>, PolicyError> {
        std::thread::sleep(self.delay);
        self.phases.lock().unwrap().push(input.phase);
        let mut a = vec![0.0; 6];
        a[0] = self.target;
        Ok(vec![a; self.spec.chunk_size])
    }
}
