//! The Franka Panda and the cameras that watch it, for real: the arm's
//! description, and the hardware backends behind cargo features. The
//! simulated Panda is `kspace-sim`'s.
//!
//! * [`kinematics`]: Franka's published kinematic chain and joint limits.
//! * [`KeypointSpec`]: named points on the links, tracked as keypoints
//!   ([`default_keypoints`]).
//! * [`RobotSpec`], [`CameraSpec`]: what `--robot` and `--camera` name,
//!   and [`check_motion`], a short out-and-back test motion for any
//!   [`kspace_types::VelocityRobot`].
//! * Feature `franka`: [`FrankaRobot`] on franka-rs (FCI v5 and v10), and
//!   [`FrankaSim`], the loopback franka-sim server its tests drive.
//! * Feature `realsense`: [`RealSenseCamera`] on realsense-rust.
//! * Feature `recorded`: [`RecordedCamera`] (videos and image folders
//!   through OpenCV), the image codecs, and [`labels`], the labelled-image
//!   layout a keypoint detector trains on.

mod camera_spec;
#[cfg(feature = "franka")]
mod franka_backend;
#[cfg(feature = "franka")]
mod franka_sim;
mod keypoints;
pub mod kinematics;
#[cfg(feature = "recorded")]
pub mod labels;
#[cfg(feature = "realsense")]
mod realsense_backend;
#[cfg(feature = "recorded")]
mod recorded;
mod robot_spec;

pub use camera_spec::CameraSpec;
#[cfg(feature = "franka")]
pub use franka_backend::{FrankaConfig, FrankaRobot};
#[cfg(feature = "franka")]
pub use franka_sim::{FRANKA_SIM_PYTHON, FrankaSim, REQUIRE_FRANKA_SIM};
pub use keypoints::default_keypoints;
pub use kspace_types::KeypointSpec;
#[cfg(feature = "realsense")]
pub use realsense_backend::{RealSenseCamera, RealSenseConfig};
#[cfg(feature = "recorded")]
pub use recorded::{
    RecordedCamera, encode_image, frame_to_bgr, load_image, write_image, write_video,
};
pub use robot_spec::{MotionCheck, RobotSpec, check_motion};

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
