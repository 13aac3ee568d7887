//! Shared vocabulary of the kspace planner: image states, joint vectors, the
//! camera model, and the traits the algorithm and hardware crates implement.
//!
//! This crate sits at the bottom of the crate graph. It has no native
//! dependencies (no libtorch, no OpenCV) so every other crate, and users'
//! own projects, can depend on it cheaply.
//!
//! * [`ImageState`]: the N keypoints along the robot body, in pixels.
//! * [`JointVector`]: joint angles or velocities (ground truth or commands).
//! * [`CameraModel`]: pinhole intrinsics and `camera_from_world`.
//! * [`Metric`], [`EdgeChecker`]: what roadmaps are built and queried with.
//! * [`VelocityRobot`], [`KeypointCamera`]: what a robot and a keypoint
//!   tracker offer at run time. Neither exposes joint angles;
//!   [`JointReadout`] does, for data collection only.
//! * [`safety`]: the robot side of the streaming velocity interface
//!   (rate limiter, watchdog) and [`StopGuard`], which brings a robot to
//!   rest on every exit path.
//! * [`FrameSource`], [`KeypointDetector`], [`DetectingCamera`]: cameras
//!   that give pictures, and what turns pictures into keypoints.
//! * [`KeypointSpec`]: named points on a robot's links.
//! * [`KdTree`], [`TopK`], [`squared_distance`]: the exact nearest-row
//!   searches the k-nearest builds and a query's joins share.
//! * [`input`]: reading input files: regular files only, bounded in size.

mod camera;
mod checksum;
pub mod container;
mod dry_run;
mod error;
mod frames;
mod image_state;
pub mod input;
mod interrupt;
mod joints;
mod kdtree;
mod keypoints;
pub mod safety;
mod traits;

pub use camera::{CameraModel, Intrinsics, LensDistortion};
pub use checksum::{Fnv1a64, fnv1a64};
pub use dry_run::{DryRun, HeldCommand};
pub use error::TypesError;
pub use frames::{
    DetectingCamera, Detection, Distortion, Frame, FrameDrops, FrameSource, FrameSourceInfo,
    KeypointDetector, Labelled, LatestFrame, TeeFrames,
};
pub use image_state::{
    AsImageState, ImageState, MAX_ABS_PX, MAX_KEYPOINTS, squared_distance, squared_distance_exceeds,
};
pub use interrupt::{Interrupt, Interruptible};
pub use joints::{HasJoints, JointVector, Sample};
pub use kdtree::KdTree;
pub use keypoints::KeypointSpec;
pub use safety::{JointLimits, StreamConfig, VelocityStream};
pub use traits::{
    BoxError, DeviceError, EdgeChecker, JointReadout, KNearest, KeypointCamera, Metric,
    MetricError, Observation, Rig, StopGuard, TopK, VelocityRobot, pair_of, select_k_smallest,
};

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
