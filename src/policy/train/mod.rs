//! Training ACT / PACT on in-memory episodes: data (statistics, split, batches), the loss,
//! AdamW with clipping, the micro-batches a step is split into over the threads, and the
//! trainer core the `pact train` command drives.

pub mod data;
pub mod init;
pub mod loss;
mod micro;
pub mod optim;
pub mod trainer;

pub use trainer::{StepReport, TrainOptions, Trainer};
