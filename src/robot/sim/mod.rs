//! The simulated bench: SO-101 kinematics and servo dynamics, three assistive tasks, software
//! rendered cameras, a scripted demonstrator driving the leader, and fault injection.
//!
//! `control::bench::sim` turns a session into a [`crate::robot::bench::Bench`] whose follower,
//! leader, cameras, clock and oracle all share one [`world::World`]. Units are LeRobot's: arm
//! joints in degrees (URDF angle = deg2rad(value)), gripper 0 = closed … 100 = open.

pub mod bench;
pub mod demonstrator;
pub mod faults;
pub mod kinematics;
pub mod render;
pub mod servo;
pub mod tasks;
pub mod world;

pub use faults::FaultConfig;
pub use tasks::TaskKind;
pub use world::{rest_pose, World};
