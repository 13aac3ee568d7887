//! The error type of `kspace-vision`.

use std::path::PathBuf;

/// What can go wrong while loading, running or training a keypoint
/// detector, or setting up a tracker.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VisionError {
    /// The model file does not exist or cannot be read.
    #[error("{path}: cannot read model: {reason}")]
    Load {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The model breaks the detector contract.
    #[error("{path}: {reason}")]
    Signature {
        /// The file.
        path: PathBuf,
        /// What does not fit.
        reason: String,
    },
    /// Running the model failed.
    #[error("detection failed: {0}")]
    Inference(String),
    /// Bad training data or configuration.
    #[error("cannot train: {0}")]
    Training(String),
    /// Writing an output failed.
    #[error("{path}: {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A tracker without dataset states to fill from.
    #[error("the tracker needs at least one dataset state to fill from")]
    EmptyManifold,
    /// Dataset states of different keypoint counts.
    #[error("dataset state {index} has {found} keypoints, the first has {expected}")]
    KeypointCountMismatch {
        /// Which state.
        index: usize,
        /// The first state's count.
        expected: usize,
        /// This one's.
        found: usize,
    },
    /// A tracker setting out of range.
    #[error("tracker setting {0}")]
    Config(String),
    /// A marker detector setting out of range.
    #[error("marker detector: {0}")]
    Markers(String),
}

impl From<tch::TchError> for VisionError {
    fn from(e: tch::TchError) -> Self {
        Self::Inference(e.to_string())
    }
}

impl From<metric_learned::LearnedError> for VisionError {
    fn from(e: metric_learned::LearnedError) -> Self {
        match e {
            metric_learned::LearnedError::Write { path, reason } => Self::Write { path, reason },
            other => Self::Training(other.to_string()),
        }
    }
}
