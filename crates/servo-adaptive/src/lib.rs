//! Model-free visual servoing: the robot follows a path of image states
//! using only what the camera sees.
//!
//! * [`JacobianEstimator`]: the image Jacobian (feature change per joint
//!   displacement), estimated online by regularised least squares over a
//!   moving window of commanded joint displacements and observed feature
//!   changes. No joint angles anywhere.
//! * [`follow_path`]: the adaptive controller of the paper and its
//!   authors' code: a short exploratory initialisation, then for each
//!   waypoint `qdot = pinv(J) diag(K) clip(s - s*, +-sat)`, the window
//!   flushed at every new waypoint, waypoint and goal thresholds in pixels.
//! * [`follow_apf`]: the artificial potential field baseline in image space.
//! * [`score`]: the paper's rise/settling/overshoot/execution metrics.
//!
//! # Safety
//! Anything here that commands a robot stops it (zero velocity) on every
//! exit path, panics included: lost keypoints, divergence, timeout, an
//! ill-conditioned Jacobian, a device fault. An arm moving away from its
//! target (its error over `runaway_ratio` = 3 times its best for
//! `runaway_secs` = 1 s) is stopped within that second, not after the
//! 15 s divergence rule. Short keypoint dropouts and
//! stale frames (up to `max_dropout_frames` in a row) hold the robot
//! still instead of ending the run. Commands never exceed the configured speed
//! or the robot's own limits (property-tested).

mod apf;
mod config;
mod control;
mod jacobian;
pub mod score;

pub use apf::{ApfConfig, ObstacleField, desired_change, follow_apf};
pub use config::{JointEnvelope, ServoConfig};
pub use control::{RunLog, ServoFailure, StepLog, follow_path, saturate};
pub use jacobian::JacobianEstimator;

/// Why servoing stopped early. The robot has been commanded to stop.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ServoError {
    /// Keypoints were missing (or frames stale) for more frames in a row
    /// than the configuration allows.
    #[error(
        "lost tracking of keypoints {missing:?} for {frames} frames in a row at t = {t_secs:.1} s"
    )]
    LostTracking {
        /// Missing keypoint indices in the last frame (empty: stale frames).
        missing: Vec<usize>,
        /// Consecutive frames without a usable observation.
        frames: usize,
        /// When.
        t_secs: f64,
    },
    /// The error kept growing.
    #[error(
        "diverged at waypoint {waypoint}: error {error_px:.1} px, best {best_px:.1} px, not improving for {secs:.1} s"
    )]
    Diverged {
        /// Waypoint index.
        waypoint: usize,
        /// Current error.
        error_px: f64,
        /// Best error on this waypoint.
        best_px: f64,
        /// How long without improvement.
        secs: f64,
    },
    /// The error rose far above its best on the target and stayed there
    /// (the configuration's `runaway_ratio` and `runaway_secs`): the arm
    /// was moving away from its target.
    #[error(
        "ran away from waypoint {waypoint}: error {error_px:.1} px against a best of {best_px:.1} px, for {secs:.1} s"
    )]
    RanAway {
        /// Waypoint index.
        waypoint: usize,
        /// Current error.
        error_px: f64,
        /// Best error on this waypoint.
        best_px: f64,
        /// How long the error has been past the bound.
        secs: f64,
    },
    /// A waypoint or the whole path took too long.
    #[error("timed out at waypoint {waypoint} after {secs:.1} s (error {error_px:.1} px)")]
    Timeout {
        /// Waypoint index.
        waypoint: usize,
        /// Elapsed time.
        secs: f64,
        /// Error then.
        error_px: f64,
    },
    /// The Jacobian estimate cannot be inverted reliably.
    #[error("ill-conditioned Jacobian (condition number {condition:.3e}) at t = {t_secs:.1} s")]
    IllConditioned {
        /// Its condition number.
        condition: f64,
        /// When.
        t_secs: f64,
    },
    /// The robot or camera failed.
    #[error("device: {0}")]
    Device(String),
    /// The user asked to stop (Ctrl-C, a stop button): the robot's or
    /// camera's [`kspace_types::DeviceError::Interrupted`].
    #[error("interrupted by the user")]
    Interrupted,
    /// The camera's recording has no more frames (its end, not a fault).
    #[error("the recording has ended")]
    RecordingEnded,
    /// The caller's step callback stopped the run (a judge that saw a
    /// collision, a rehearsal whose time was up); the caller knows why.
    #[error("halted: {0}")]
    Halted(String),
    /// A bad configuration or path.
    #[error("invalid input: {0}")]
    Invalid(String),
}

impl ServoError {
    /// A robot's or camera's error: [`ServoError::Interrupted`] for a
    /// user's stop, [`ServoError::Device`] with its words otherwise.
    pub fn from_device(e: kspace_types::DeviceError) -> Self {
        match e {
            kspace_types::DeviceError::Interrupted => Self::Interrupted,
            kspace_types::DeviceError::Ended => Self::RecordingEnded,
            e => Self::Device(e.to_string()),
        }
    }
}

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
