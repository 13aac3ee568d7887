//! The Panda's default keypoints: named points on its links.

use kspace_types::KeypointSpec;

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
