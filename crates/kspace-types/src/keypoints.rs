//! [`KeypointSpec`]: a named point fixed on one link of a robot, tracked as
//! an image keypoint. Hardware-neutral: the link index means whatever the
//! robot's kinematic chain says it means.

use serde::{Deserialize, Serialize};

/// A point fixed on one link of the chain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct KeypointSpec {
    /// A human-readable name.
    pub name: String,
    /// Frame of the robot's chain the point is fixed in (for a serial
    /// arm: 0 = base, then one frame a joint, then the flange).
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

    /// Whether the link index is below `n_frames` and the offset is finite.
    pub fn is_valid(&self, n_frames: usize) -> bool {
        self.link < n_frames && self.offset_m.iter().all(|v| v.is_finite())
    }
}
