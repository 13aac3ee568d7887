//! The simulated Franka Panda: [`SimPanda`] (the arm and its eye-to-hand
//! camera), [`SimCollect`] (the paper's collection on it), [`render`] (its
//! camera's pictures) and [`judge`] (its real link shapes against the
//! obstacles, the ground truth that scores a run).
//!
//! The Panda's own description (kinematics, limits, keypoints) is
//! `hal_panda`'s: the simulator moves the arm that crate describes.

mod collect;
pub mod judge;
pub mod render;
mod sim;

pub use collect::{LABEL_MARGIN_RAD, SWEEP_MARGIN_RAD, SimCollect, label_ranges, sweep_ranges};
pub use sim::{Dynamics, GroundTruth, SimConfig, SimError, SimPanda, SimProfile, default_camera};
