//! Named points on the Panda's links, tracked as image keypoints.

use serde::{Deserialize, Serialize};

use crate::kinematics::N_FRAMES;

/// A point fixed on one link of the chain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeypointSpec {
    /// A human-readable name.
    pub name: String,
    /// Frame of Franka's chain: 0 = base, 1..=7 = joint frames, 8 = flange.
    pub link: usize,
    /// The point in that frame, metres.
    pub offset_m: [f64; 3],
}

impl KeypointSpec {
    /// A keypoint on `link` at `offset_m`.
    pub fn new(name: &str, link: usize, offset_m: [f64; 3]) -> Self {
        Self {
            name: name.to_owned(),
            link,
            offset_m,
        }
    }

    /// Whether the link index exists and the offset is finite.
    pub fn is_valid(&self) -> bool {
        self.link < N_FRAMES && self.offset_m.iter().all(|v| v.is_finite())
    }
}

/// Nine keypoints from the base to the tool tip, like the authors' data:
/// base column, shoulder (joint 2), mid upper arm, elbow (joint 4), mid
/// forearm, wrist (joint 6), joint 7, flange and tool tip.
pub fn default_keypoints() -> Vec<KeypointSpec> {
    vec![
        KeypointSpec::new("base", 0, [0.0, 0.0, 0.14]),
        KeypointSpec::new("shoulder", 2, [0.0, 0.0, 0.0]),
        KeypointSpec::new("upper_arm", 2, [0.0, -0.158, 0.0]),
        KeypointSpec::new("elbow", 4, [0.0, 0.0, 0.0]),
        KeypointSpec::new("forearm", 4, [-0.041_25, 0.192, 0.0]),
        KeypointSpec::new("wrist", 6, [0.0, 0.0, 0.0]),
        KeypointSpec::new("joint7", 7, [0.0, 0.0, 0.0]),
        KeypointSpec::new("flange", 8, [0.0, 0.0, 0.0]),
        KeypointSpec::new("tool_tip", 8, [0.0, 0.0, 0.1034]),
    ]
}
