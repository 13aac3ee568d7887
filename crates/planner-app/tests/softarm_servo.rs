//! The soft arm servoed by the same adaptive controller as the Panda,
//! with no model of it: the Jacobian from the inputs to the markers is
//! estimated online, as on the Panda.
#![cfg(feature = "softarm")]

use kspace_sim::softarm::{SoftArm, SoftArmSimConfig};
use kspace_types::{ImageState, KeypointCamera};
use servo_adaptive::{ServoConfig, follow_path};

/// The markers the camera sees with the arm settled at `inputs`, and its
/// tip in the world.
fn seen_at(inputs: &[f64]) -> (ImageState, [f64; 3]) {
    let mut arm = SoftArm::new(SoftArmSimConfig::default()).expect("an arm");
    arm.place(inputs, 6.0).expect("placed");
    let seen = arm
        .capture()
        .expect("a frame")
        .complete_state()
        .expect("every marker");
    let tip = *arm.ground_truth().markers_m.last().expect("a tip");
    (seen, tip)
}

#[test]
fn the_adaptive_servo_drives_the_soft_arm_to_what_it_saw() {
    // A path of three waypoints, as a roadmap would give: the markers at
    // three poses on the way to the goal.
    let goal_inputs = [0.018, -0.012, 0.02];
    let path: Vec<ImageState> = [1.0 / 3.0, 2.0 / 3.0, 1.0]
        .iter()
        .map(|f| seen_at(&goal_inputs.map(|g| g * f)).0)
        .collect();
    let (_, goal_tip) = seen_at(&goal_inputs);
    let cfg = ServoConfig {
        // The middle to the tip markers.
        feature_keypoints: vec![2, 3, 4, 5, 6],
        // The inputs are tendon displacements in metres: the Panda's
        // exploratory amplitude and top speed, scaled to them.
        init_amplitude_rad_s: 0.003,
        max_speed_rad_s: 0.01,
        ..ServoConfig::default()
    };
    let mut arm = SoftArm::new(SoftArmSimConfig {
        noise_px: 0.5,
        seed: 3,
        ..SoftArmSimConfig::default()
    })
    .expect("an arm");
    arm.place(&[0.0; 3], 6.0).expect("placed");
    let log = follow_path(&mut arm, &path, &cfg, |_, _| Ok(()))
        .unwrap_or_else(|f| panic!("the servo failed: {f} after {} steps", f.log.steps.len()));
    assert_eq!(log.reached_secs.len(), path.len(), "every waypoint reached");
    let last = log.steps.last().expect("steps");
    assert!(
        last.error_px < cfg.goal_tolerance_px,
        "{} px",
        last.error_px
    );
    let tip = *arm.ground_truth().markers_m.last().expect("a tip");
    let miss = ((tip[0] - goal_tip[0]).powi(2) + (tip[2] - goal_tip[2]).powi(2)).sqrt();
    assert!(miss < 0.02, "the tip ended {miss} m from the goal's");
}
