//! The robot and camera the planner runs on: a simulated Franka Panda
//! watched by a simulated RealSense-like camera (the embedded default), and
//! the real-hardware backends behind cargo features.
//!
//! * [`kinematics`]: Franka's published kinematic chain and joint limits.
//! * [`KeypointSpec`]: named points on the links, tracked as keypoints.
//! * [`SimPanda`]: implements [`kspace_types::VelocityRobot`] and
//!   [`kspace_types::KeypointCamera`]; only joints 2, 4 and 6 move. Its
//!   robot-side loop runs at 1 kHz through [`kspace_types::VelocityStream`]
//!   (Franka's rate limits, a watchdog), like the real arm's.
//! * [`SimCollect`]: the paper's collection on the simulator, through the
//!   same hardware-neutral code a real arm uses.
//!
//! The planner and the servo see the simulator only through those two
//! traits. Its ground truth (joint angles, limit violations) comes out of
//! [`SimPanda::ground_truth`], whose [`GroundTruth`] type exists for
//! benchmarks and scoring alone.

mod camera_spec;
#[cfg(feature = "franka")]
mod franka_backend;
#[cfg(feature = "franka")]
mod franka_sim;
pub mod judge;
mod keypoints;
pub mod kinematics;
#[cfg(feature = "recorded")]
pub mod labels;
#[cfg(feature = "realsense")]
mod realsense_backend;
#[cfg(feature = "recorded")]
mod recorded;
pub mod render;
mod robot_spec;
mod sim;
mod sim_collect;

pub use camera_spec::CameraSpec;
#[cfg(feature = "franka")]
pub use franka_backend::{FrankaConfig, FrankaRobot};
#[cfg(feature = "franka")]
pub use franka_sim::{FRANKA_SIM_PYTHON, FrankaSim};
pub use keypoints::default_keypoints;
pub use kspace_types::KeypointSpec;
#[cfg(feature = "realsense")]
pub use realsense_backend::{RealSenseCamera, RealSenseConfig};
#[cfg(feature = "recorded")]
pub use recorded::{
    RecordedCamera, encode_image, frame_to_bgr, load_image, write_image, write_video,
};
pub use robot_spec::{MotionCheck, RobotSpec, check_motion};
pub use sim::{Dynamics, GroundTruth, SimConfig, SimError, SimPanda, SimProfile, default_camera};
pub use sim_collect::{LABEL_MARGIN_RAD, SWEEP_MARGIN_RAD, SimCollect, label_ranges, sweep_ranges};

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
