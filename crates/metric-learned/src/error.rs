//! The error type of `metric-learned`.

use std::path::PathBuf;

/// What can go wrong while training, loading or running a learned metric.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LearnedError {
    /// The model file does not exist or cannot be read.
    #[error("{path}: cannot read model: {reason}")]
    Load {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The model does not take or give what the dataset needs.
    #[error("{path}: {reason}")]
    Signature {
        /// The file.
        path: PathBuf,
        /// What does not fit.
        reason: String,
    },
    /// Inference failed.
    #[error("model inference failed: {0}")]
    Inference(String),
    /// States with the wrong number of keypoints.
    #[error("the model takes {expected} keypoints per state, got {found}")]
    KeypointCountMismatch {
        /// Keypoints the model takes.
        expected: usize,
        /// Keypoints given.
        found: usize,
    },
    /// Bad training data or configuration.
    #[error("cannot train: {0}")]
    Training(String),
    /// The caller stopped training (Ctrl-C) after this epoch; nothing
    /// was written.
    #[error("training interrupted after epoch {epoch}: no model written")]
    Interrupted {
        /// The last epoch run.
        epoch: usize,
    },
    /// Writing an output failed.
    #[error("{path}: {reason}")]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
}

impl From<tch::TchError> for LearnedError {
    fn from(e: tch::TchError) -> Self {
        Self::Inference(e.to_string())
    }
}
