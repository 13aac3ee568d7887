//! The robot and camera the planner runs on: a simulated Franka Panda
//! watched by a simulated RealSense-like camera (the embedded default), and
//! the real-hardware backends behind cargo features.
//!
//! * [`kinematics`]: Franka's published kinematic chain and joint limits.
//! * [`KeypointSpec`]: named points on the links, tracked as keypoints.
//! * [`SimPanda`]: implements [`kspace_types::VelocityRobot`] and
//!   [`kspace_types::KeypointCamera`]; only joints 2, 4 and 6 move.
//!
//! The planner and the servo see the simulator only through those two
//! traits. Its ground truth (joint angles, limit violations) comes out of
//! [`SimPanda::ground_truth`], whose [`GroundTruth`] type exists for
//! benchmarks and scoring alone.

mod keypoints;
pub mod kinematics;
mod sim;

pub use keypoints::{KeypointSpec, default_keypoints};
pub use sim::{GroundTruth, SimConfig, SimError, SimPanda, default_camera};
