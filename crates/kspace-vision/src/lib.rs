//! Seeing the arm: keypoints from pictures, and keeping track of them.
//!
//! * [`TorchDetector`]: a [`kspace_types::KeypointDetector`] that is a
//!   TorchScript heatmap network (the contract is in [`detector`]),
//!   choosing among each heatmap's peaks along the keypoint chain its
//!   training labels measured ([`KeypointChain`]); [`measure_detector`]
//!   on labelled images.
//! * [`train_detector`]: the project's heatmap networks ([`DetectorNet`])
//!   and their training on labelled images, with the [`Recipe`] and
//!   [`DetectorReport`] files beside a trained model.
//! * [`markers::MarkerDetector`] (feature `markers`, on by default): a
//!   [`kspace_types::KeypointDetector`] for an arm wearing coloured markers,
//!   with OpenCV's colour thresholds and connected components; no model and
//!   no training.
//! * [`Tracker`], [`TrackedCamera`]: keypoint tracking with outlier
//!   rejection, occluded keypoints filled from the dataset's states.
//!
//! libtorch comes from `cargo xtask setup` (the PyPI wheel, CPU).

pub mod chain;
pub mod detector;
pub mod detector_train;
mod error;
#[cfg(feature = "markers")]
pub mod markers;
pub mod track;

pub use chain::KeypointChain;
pub use detector::{DetectedImage, DetectorMeasure, TorchDetector, measure_detector};
pub use detector_train::{
    DetectorNet, DetectorReport, DetectorTrainConfig, LrSchedule, Recipe, detector_split,
    train_detector,
};
pub use error::VisionError;
pub use track::{TrackQuality, TrackedCamera, Tracker, TrackerConfig};

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
