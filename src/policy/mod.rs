//! Policies: LeRobot's ACT and the phase-token PACT in candle, the temporal ensembler, the
//! trainer and the checkpoint registry. The control loop sees only [`Policy`].

pub mod act;
pub mod checkpoint;
pub mod device;
pub mod ensemble;
pub(crate) mod kernels;
pub mod phase;
pub mod registry;
pub mod runtime;
pub mod saliency;
pub mod train;

use crate::camera::Frame;
pub use device::PolicyDevice;

/// What a policy needs at one control tick.
#[derive(Debug, Clone)]
pub struct PolicyInput {
    /// `observation.state`: follower joint positions in dataset units.
    pub state: Vec<f32>,
    /// Camera frames by feature name (`top`, `side`), in the order of the model's input features.
    pub images: Vec<(String, Frame)>,
    /// PACT phase: frame index / maximum episode length, clamped to [0, 1]. Ignored by ACT.
    pub phase: f32,
    /// `observation.environment_state` (the sim's object positions with `[sim]
    /// environment_state = true`); None where the bench publishes none. Models without an
    /// environment-state input ignore it.
    pub env_state: Option<Vec<f32>>,
}

/// Static facts about a loaded policy (for pre-flight checks and the UI).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PolicySpec {
    /// "act" or "pact".
    pub arch: String,
    pub dim: usize,
    pub chunk_size: usize,
    pub n_action_steps: usize,
    /// Temporal-ensemble coefficient; None = chunked execution.
    pub temporal_ensemble_coeff: Option<f32>,
    pub state_dim: usize,
    pub action_dim: usize,
    /// Length of the `observation.environment_state` input; 0 = the model has none.
    #[serde(default)]
    pub env_state_dim: usize,
    /// Camera feature names with (channels, height, width), in input order.
    pub cameras: Vec<(String, [usize; 3])>,
    pub fps: Option<u32>,
    pub num_parameters: usize,
    /// PACT: the maximum episode length (frames) the phase was divided by in training;
    /// None when the checkpoint does not say (the session's maximum is used).
    #[serde(default)]
    pub max_episode_length: Option<usize>,
}

/// Policy failures.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    #[error("{0}")]
    Checkpoint(String),
    #[error("input does not match the model: {0}")]
    Input(String),
    #[error("tensor error: {0}")]
    Tensor(String),
    /// The requested device cannot run here (one line naming the fix).
    #[error("{0}")]
    Device(String),
}

impl From<candle_core::Error> for PolicyError {
    fn from(e: candle_core::Error) -> PolicyError {
        PolicyError::Tensor(e.to_string())
    }
}

/// A policy predicts a chunk of future actions (unnormalised, dataset units) from one input.
pub trait Policy: Send {
    fn spec(&self) -> &PolicySpec;
    /// Predict `chunk_size` actions starting at the current tick.
    fn predict_chunk(&mut self, input: &PolicyInput) -> Result<Vec<Vec<f32>>, PolicyError>;
}

/// Load a checkpoint directory (LeRobot layout, ACT or PACT) as a ready-to-run policy.
pub fn load_policy(dir: &std::path::Path) -> Result<Box<dyn Policy>, PolicyError> {
    load_policy_on(dir, PolicyDevice::Cpu)
}

/// [`load_policy`] on `device` (`--device`, the session's `[policy] device`).
pub fn load_policy_on(
    dir: &std::path::Path,
    device: PolicyDevice,
) -> Result<Box<dyn Policy>, PolicyError> {
    Ok(Box::new(runtime::ActPolicy::from_dir_on(dir, device)?))
}

/// The kernels the benchmarks (`benches/conv.rs`, `benches/policy.rs`) time one by one; not
/// an interface (the model reaches them through [`kernels::Kernels`]).
#[doc(hidden)]
pub mod bench_kernels {
    pub use super::kernels::pool::max_pool_3x3_s2;
    pub use super::kernels::{ConvGeometry, FrozenConv, Kernels, Linear};
}
