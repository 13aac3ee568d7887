//! The error type of `kspace-types`.

/// What can go wrong while constructing or validating the shared types.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TypesError {
    /// A value that must be finite is NaN or infinite.
    #[error("{what} has a non-finite value {value} at index {index}")]
    NonFinite {
        /// Which quantity held the value.
        what: &'static str,
        /// Position of the bad value.
        index: usize,
        /// The bad value.
        value: f64,
    },
    /// A keypoint coordinate lies farther from the image origin than
    /// [`crate::MAX_ABS_PX`]: no camera sees it, and squared distances of
    /// such states overflow.
    #[error(
        "{what} has a coordinate {value:e} px at index {index}, beyond the +/-{limit:e} px any image state may hold"
    )]
    OutOfRange {
        /// Which quantity held the value.
        what: &'static str,
        /// Position of the bad value.
        index: usize,
        /// The bad value.
        value: f64,
        /// The bound it exceeds.
        limit: f64,
    },
    /// An image state needs at least two keypoints (one body segment) and
    /// at most [`crate::MAX_KEYPOINTS`].
    #[error(
        "an image state needs 2 to {} keypoints, got {found}",
        crate::MAX_KEYPOINTS
    )]
    TooFewKeypoints {
        /// Number of keypoints given.
        found: usize,
    },
    /// Two things that must agree on the number of keypoints do not.
    #[error("expected {expected} keypoints, got {found}")]
    KeypointCountMismatch {
        /// The count required.
        expected: usize,
        /// The count found.
        found: usize,
    },
    /// A flat coordinate list must have an even length.
    #[error("a flat keypoint list needs an even number of values, got {found}")]
    OddCoordinateCount {
        /// Number of values given.
        found: usize,
    },
    /// Two joint vectors that must agree in length do not.
    #[error("expected {expected} joints, got {found}")]
    JointCountMismatch {
        /// The count required.
        expected: usize,
        /// The count found.
        found: usize,
    },
    /// A frame's pixels do not match its size, or its time is not finite.
    #[error("invalid frame: {reason}")]
    InvalidFrame {
        /// What is wrong with it.
        reason: String,
    },
    /// A camera model is not usable.
    #[error("invalid camera model: {reason}")]
    InvalidCamera {
        /// What is wrong with it.
        reason: String,
    },
}
