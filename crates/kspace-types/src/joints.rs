//! [`JointVector`] and [`Sample`]: joint quantities and image states that
//! carry their (benchmark-only) ground truth.

use serde::{Deserialize, Serialize};

use crate::{AsImageState, ImageState, TypesError};

/// Joint angles (rad) or joint velocities (rad/s), all finite.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(try_from = "Vec<f64>", into = "Vec<f64>")]
pub struct JointVector(Vec<f64>);

impl JointVector {
    /// Validates and wraps the values.
    ///
    /// # Errors
    /// [`TypesError::NonFinite`] for NaN or infinite values.
    pub fn new(values: Vec<f64>) -> Result<Self, TypesError> {
        if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(TypesError::NonFinite {
                what: "joint vector",
                index,
                value,
            });
        }
        Ok(Self(values))
    }

    /// A vector of zeros.
    pub fn zeros(n_joints: usize) -> Self {
        Self(vec![0.0; n_joints])
    }

    /// The values.
    pub fn as_slice(&self) -> &[f64] {
        &self.0
    }

    /// Number of joints.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// True when there are no joints.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Euclidean distance, or `None` when the lengths differ.
    pub fn distance(&self, other: &JointVector) -> Option<f64> {
        (self.0.len() == other.0.len()).then(|| crate::squared_distance(&self.0, &other.0).sqrt())
    }
}

impl TryFrom<Vec<f64>> for JointVector {
    type Error = TypesError;

    fn try_from(values: Vec<f64>) -> Result<Self, Self::Error> {
        Self::new(values)
    }
}

impl From<JointVector> for Vec<f64> {
    fn from(v: JointVector) -> Self {
        v.0
    }
}

/// Something that may know the joint angles it was recorded at.
///
/// Only benchmarks and scoring (the joint-space metric, path statistics) may
/// use this; the planner and the servo never do.
pub trait HasJoints {
    /// The recorded joint angles of the moving joints, if known.
    fn joints_rad(&self) -> Option<&JointVector>;
}

/// A roadmap node: an image state and, for data recorded in simulation or
/// with encoders, the moving joints' angles (benchmark only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// The keypoints.
    pub image: ImageState,
    /// Ground-truth angles of the moving joints, when recorded.
    pub joints_rad: Option<JointVector>,
}

impl AsImageState for Sample {
    fn image_state(&self) -> &ImageState {
        &self.image
    }
}

impl HasJoints for Sample {
    fn joints_rad(&self) -> Option<&JointVector> {
        self.joints_rad.as_ref()
    }
}

impl From<ImageState> for Sample {
    fn from(image: ImageState) -> Self {
        Self {
            image,
            joints_rad: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_non_finite() {
        assert!(JointVector::new(vec![0.0, f64::INFINITY]).is_err());
        assert!(serde_json::from_str::<JointVector>("[1.0, 2.0]").is_ok());
    }

    #[test]
    fn distance_requires_equal_lengths() {
        let a = JointVector::new(vec![0.0, 0.0]).expect("valid");
        let b = JointVector::new(vec![3.0, 4.0]).expect("valid");
        assert_eq!(a.distance(&b), Some(5.0));
        assert_eq!(a.distance(&JointVector::zeros(3)), None);
    }
}
