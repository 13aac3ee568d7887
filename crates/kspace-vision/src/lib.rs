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

/// Whether `path` names a marker detector's settings (`.json`) rather
/// than a TorchScript model.
pub fn is_marker_settings(path: &std::path::Path) -> bool {
    path.extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("json"))
}

/// Opens the detector `path` names for `n_keypoints` keypoints on
/// `image_size_px` frames: a marker detector from its settings (`.json`,
/// one colour a keypoint), else a TorchScript heatmap model.
///
/// # Errors
/// As [`TorchDetector::load`] and [`markers::MarkerConfig::load`], and
/// [`VisionError::Markers`] when the settings describe another number of
/// markers than `n_keypoints`.
pub fn open_detector(
    path: &std::path::Path,
    n_keypoints: usize,
    image_size_px: [u32; 2],
) -> Result<Box<dyn kspace_types::KeypointDetector + Send>, VisionError> {
    if !is_marker_settings(path) {
        return Ok(Box::new(TorchDetector::load(
            path,
            n_keypoints,
            image_size_px,
        )?));
    }
    open_markers(path, n_keypoints)
}

#[cfg(feature = "markers")]
fn open_markers(
    path: &std::path::Path,
    n_keypoints: usize,
) -> Result<Box<dyn kspace_types::KeypointDetector + Send>, VisionError> {
    let cfg = markers::MarkerConfig::load(path)?;
    if cfg.keypoints.len() != n_keypoints {
        return Err(VisionError::Markers(format!(
            "{} describes {} markers, but the arm has {n_keypoints} keypoints: give one colour a keypoint, in order from the base",
            path.display(),
            cfg.keypoints.len()
        )));
    }
    Ok(Box::new(markers::MarkerDetector::new(cfg)?))
}

#[cfg(not(feature = "markers"))]
fn open_markers(
    path: &std::path::Path,
    _n_keypoints: usize,
) -> Result<Box<dyn kspace_types::KeypointDetector + Send>, VisionError> {
    Err(VisionError::Markers(format!(
        "{} names marker settings, and this build lacks kspace-vision's feature markers",
        path.display()
    )))
}

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
