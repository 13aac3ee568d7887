//! Distances between image states, and k-nearest-neighbour search under them.
//!
//! * [`ImageMetric`]: the paper's eq. 5, the Euclidean norm of the stacked
//!   keypoint differences, in pixels. Symmetric, a true metric.
//! * [`JointMetric`]: Euclidean distance of the recorded joint angles.
//!   **Benchmark only**: it needs encoders, which the planner never has.
//! * [`ExactKnn`]: exact k-nearest for any [`Metric`]; [`ImageExactKnn`] and
//!   [`JointExactKnn`]: the same answer on flat arrays with projection
//!   pruning (fast); [`HnswKnn`]: approximate,
//!   through `hnsw_rs`, with exact distances on the edges it returns.
//! * [`thin`]: a spread-out subset of a dense set of states (no two
//!   closer than a distance), for roadmaps over large collections.

mod knn;
mod thin;

pub use knn::{ExactKnn, HnswKnn, ImageExactKnn, JointExactKnn, exact_knn_flat};
pub use thin::thin;

use kspace_types::{AsImageState, HasJoints, Metric, MetricError};

/// Why a distance could not be computed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ImageMetricError {
    /// The two states have different keypoint counts.
    #[error("states of {from} and {to} keypoints")]
    KeypointCountMismatch {
        /// Keypoints of the first state.
        from: usize,
        /// Keypoints of the second state.
        to: usize,
    },
    /// The joint metric met a state without recorded joint angles.
    #[error("a state has no recorded joint angles (the joint metric needs encoder data)")]
    NoJoints,
    /// The joint metric met vectors of different lengths.
    #[error("joint vectors of {from} and {to} values")]
    JointCountMismatch {
        /// Length of the first.
        from: usize,
        /// Length of the second.
        to: usize,
    },
    /// HNSW parameters out of the range `hnsw_rs` accepts.
    #[error("invalid HNSW parameters: {0}")]
    InvalidHnsw(String),
    /// A thinning distance that is not a positive number.
    #[error("{0}")]
    InvalidThinning(String),
}

/// The image-space metric: `||K1 - K2||_2` over all keypoint coordinates,
/// pixels (the paper's eq. 5).
#[derive(Debug, Clone, Copy, Default)]
pub struct ImageMetric;

impl<S: AsImageState> Metric<S> for ImageMetric {
    fn name(&self) -> &str {
        "image"
    }

    fn is_symmetric(&self) -> bool {
        true
    }

    fn is_true_metric(&self) -> bool {
        true
    }

    fn image_lower_bound(&self) -> Option<f64> {
        Some(1.0)
    }

    fn distance(&self, from: &S, to: &S) -> Result<f64, MetricError> {
        let (a, b) = (from.image_state(), to.image_state());
        a.euclidean_px(b).ok_or_else(|| {
            MetricError::new(
                "image",
                ImageMetricError::KeypointCountMismatch {
                    from: a.n_keypoints(),
                    to: b.n_keypoints(),
                },
            )
        })
    }
}

/// The joint-space metric: Euclidean distance of the moving joints'
/// recorded angles, rad. **Benchmark only.**
#[derive(Debug, Clone, Copy, Default)]
pub struct JointMetric;

impl<S: HasJoints> Metric<S> for JointMetric {
    fn name(&self) -> &str {
        "joint"
    }

    fn is_symmetric(&self) -> bool {
        true
    }

    fn is_true_metric(&self) -> bool {
        true
    }

    fn distance(&self, from: &S, to: &S) -> Result<f64, MetricError> {
        let err = |e| MetricError::new("joint", e);
        let (a, b) = (
            from.joints_rad()
                .ok_or_else(|| err(ImageMetricError::NoJoints))?,
            to.joints_rad()
                .ok_or_else(|| err(ImageMetricError::NoJoints))?,
        );
        a.distance(b).ok_or_else(|| {
            err(ImageMetricError::JointCountMismatch {
                from: a.len(),
                to: b.len(),
            })
        })
    }

    fn distances_from(&self, from: &S, to: &[S]) -> Result<Vec<f64>, MetricError> {
        let err = |e| MetricError::new("joint", e);
        let a = from
            .joints_rad()
            .ok_or_else(|| err(ImageMetricError::NoJoints))?
            .as_slice();
        to.iter()
            .map(|t| {
                let b = t
                    .joints_rad()
                    .ok_or_else(|| err(ImageMetricError::NoJoints))?
                    .as_slice();
                if a.len() != b.len() {
                    return Err(err(ImageMetricError::JointCountMismatch {
                        from: a.len(),
                        to: b.len(),
                    }));
                }
                Ok(kspace_types::squared_distance(a, b).sqrt())
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kspace_types::{ImageState, JointVector, Sample};

    #[test]
    fn image_metric_is_eq5() {
        let a = ImageState::new(&[[0.0, 0.0], [10.0, 0.0]]).expect("valid");
        let b = ImageState::new(&[[3.0, 4.0], [10.0, 0.0]]).expect("valid");
        assert_eq!(ImageMetric.distance(&a, &b).expect("same count"), 5.0);
        let c = ImageState::new(&[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]).expect("valid");
        assert!(ImageMetric.distance(&a, &c).is_err());
    }

    #[test]
    fn joint_metric_needs_joints() {
        let img = ImageState::new(&[[0.0, 0.0], [1.0, 0.0]]).expect("valid");
        let with = Sample {
            image: img.clone(),
            joints_rad: Some(JointVector::new(vec![0.0, 3.0, 4.0]).expect("finite")),
        };
        let zero = Sample {
            image: img.clone(),
            joints_rad: Some(JointVector::zeros(3)),
        };
        assert_eq!(JointMetric.distance(&with, &zero).expect("joints"), 5.0);
        let err = JointMetric
            .distance(&with, &Sample::from(img))
            .expect_err("must fail");
        assert!(
            err.to_string().contains("no recorded joint angles"),
            "{err}"
        );
    }
}

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
