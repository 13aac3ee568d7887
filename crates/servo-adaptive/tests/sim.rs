//! Servoing the simulated Panda: convergence, and every safety stop.

use hal_panda::{SimConfig, SimPanda};
use kspace_types::{DeviceError, ImageState, KeypointCamera, Observation, VelocityRobot};
use proptest::prelude::*;
use servo_adaptive::{ServoConfig, ServoError, follow_path, saturate, score};

/// Wraps a rig and records what it was told.
struct Recorder {
    sim: SimPanda,
    max_ratio: f64,
    stops: usize,
    last: Vec<f64>,
}

impl Recorder {
    fn new(cfg: SimConfig) -> Self {
        Self {
            sim: SimPanda::new(cfg).expect("valid"),
            max_ratio: 0.0,
            stops: 0,
            last: vec![],
        }
    }
}

impl VelocityRobot for Recorder {
    fn n_joints(&self) -> usize {
        self.sim.n_joints()
    }
    fn velocity_limits_rad_s(&self) -> Vec<f64> {
        self.sim.velocity_limits_rad_s()
    }
    fn command_velocity(&mut self, q: &[f64], dt: f64) -> Result<(), DeviceError> {
        let lim = self.sim.velocity_limits_rad_s();
        for (v, l) in q.iter().zip(&lim) {
            self.max_ratio = self.max_ratio.max(v.abs() / l.min(0.6));
        }
        self.last = q.to_vec();
        self.sim.command_velocity(q, dt)
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        self.stops += 1;
        self.last = vec![0.0; self.sim.n_joints()];
        self.sim.stop()
    }
}

impl KeypointCamera for Recorder {
    fn n_keypoints(&self) -> usize {
        self.sim.n_keypoints()
    }
    fn capture(&mut self) -> Result<Observation, DeviceError> {
        self.sim.capture()
    }
}

fn target(sim: &SimPanda, q: &[f64]) -> ImageState {
    sim.image_state_at(q).expect("target in view")
}

#[test]
fn reaches_a_goal_through_waypoints_with_noise() {
    let mut rig = Recorder::new(SimConfig {
        noise_px: 0.5,
        seed: 1,
        ..SimConfig::default()
    });
    let start = rig.sim.ground_truth().moving_q_rad;
    let path: Vec<ImageState> = (0..=4)
        .map(|i| {
            let t = f64::from(i) / 4.0;
            target(
                &rig.sim,
                &[start[0] + 0.4 * t, start[1] + 0.5 * t, start[2] - 0.4 * t],
            )
        })
        .collect();
    let log =
        follow_path(&mut rig, &path, &ServoConfig::default(), |_, _| Ok(())).expect("converges");
    assert!(log.succeeded());
    let last = log.steps.last().expect("steps");
    assert!(last.error_px < 10.0, "final error {}", last.error_px);
    let truth = rig.sim.ground_truth().moving_q_rad;
    let goal = [start[0] + 0.4, start[1] + 0.5, start[2] - 0.4];
    for (a, b) in truth.iter().zip(goal) {
        // 10 px of feature error can leave about 0.1 rad: in some poses
        // joints 2, 4 and 6 together move the features very little.
        assert!(
            (a - b).abs() < 0.15,
            "joint error {} (truth {truth:?}, goal {goal:?}, final error {} px)",
            (a - b).abs(),
            last.error_px
        );
    }
    assert!(
        rig.max_ratio <= 1.0 + 1e-12,
        "speed limit exceeded: {}",
        rig.max_ratio
    );
    assert_eq!(rig.stops, 1, "the run ends with a stop");
    let m = score::score(&log, 10.0);
    assert!(
        m.execution_secs > 0.0 && m.system.rise_secs.is_some(),
        "{m:?}"
    );
}

#[test]
fn lost_keypoints_stop_the_robot() {
    let mut rig = Recorder::new(SimConfig {
        dropout_prob: 0.2,
        seed: 4,
        ..SimConfig::default()
    });
    let start = rig.sim.ground_truth().moving_q_rad;
    let goal = target(&rig.sim, &[start[0] + 0.3, start[1], start[2]]);
    let err = follow_path(&mut rig, &[goal], &ServoConfig::default(), |_, _| Ok(()))
        .expect_err("must fail");
    assert!(
        matches!(err.error, ServoError::LostTracking { .. }),
        "{err}"
    );
    assert_eq!(rig.stops, 1);
    assert!(rig.last.iter().all(|v| *v == 0.0));
}

#[test]
fn wrong_gain_sign_diverges_and_stops() {
    let mut rig = Recorder::new(SimConfig::default());
    let start = rig.sim.ground_truth().moving_q_rad;
    let goal = target(&rig.sim, &[start[0] + 0.3, start[1] - 0.3, start[2]]);
    let cfg = ServoConfig {
        gains: vec![2.0],
        divergence_secs: 3.0,
        waypoint_timeout_secs: 20.0,
        ..ServoConfig::default()
    };
    let err = follow_path(&mut rig, &[goal], &cfg, |_, _| Ok(())).expect_err("must fail");
    assert!(
        matches!(
            err.error,
            ServoError::Diverged { .. } | ServoError::Timeout { .. } | ServoError::Device(_)
        ),
        "{err}"
    );
    assert_eq!(rig.stops, 1);
}

#[test]
fn without_exploration_the_jacobian_is_ill_conditioned() {
    let mut rig = Recorder::new(SimConfig::default());
    let start = rig.sim.ground_truth().moving_q_rad;
    let goal = target(&rig.sim, &[start[0] + 0.3, start[1], start[2]]);
    let cfg = ServoConfig {
        init_amplitude_rad_s: 0.0,
        ..ServoConfig::default()
    };
    let err = follow_path(&mut rig, &[goal], &cfg, |_, _| Ok(())).expect_err("must fail");
    assert!(
        matches!(err.error, ServoError::IllConditioned { .. }),
        "{err}"
    );
    assert_eq!(rig.stops, 1);
}

#[test]
fn an_observer_error_stops_the_run() {
    let mut rig = Recorder::new(SimConfig::default());
    let start = rig.sim.ground_truth().moving_q_rad;
    let goal = target(&rig.sim, &[start[0] + 0.3, start[1], start[2]]);
    let mut n = 0;
    let err = follow_path(&mut rig, &[goal], &ServoConfig::default(), |_, _| {
        n += 1;
        if n > 60 {
            Err(ServoError::Device("simulated collision".into()))
        } else {
            Ok(())
        }
    })
    .expect_err("must fail");
    assert!(err.to_string().contains("simulated collision"));
    assert_eq!(rig.stops, 1);
    assert_eq!(err.log.steps.len(), 60);
}

#[test]
fn bad_paths_are_refused() {
    let mut rig = Recorder::new(SimConfig::default());
    assert!(follow_path(&mut rig, &[], &ServoConfig::default(), |_, _| Ok(())).is_err());
    let short = ImageState::new(&[[0.0, 0.0], [1.0, 1.0]]).expect("valid");
    let err = follow_path(&mut rig, &[short], &ServoConfig::default(), |_, _| Ok(()))
        .expect_err("must fail");
    assert!(err.to_string().contains("keypoints"), "{err}");
    let cfg = ServoConfig {
        feature_keypoints: vec![12],
        ..ServoConfig::default()
    };
    let goal = target(&rig.sim, &[-0.3, -2.2, 2.0]);
    assert!(follow_path(&mut rig, &[goal], &cfg, |_, _| Ok(())).is_err());
}

proptest! {
    #[test]
    fn saturation_never_exceeds_limits_and_keeps_direction(
        q in prop::collection::vec(-100.0f64..100.0, 3),
        lim in prop::collection::vec(0.01f64..3.0, 3),
    ) {
        let s = saturate(&q, &lim).expect("finite");
        for ((v, l), orig) in s.iter().zip(&lim).zip(&q) {
            prop_assert!(v.abs() <= l * (1.0 + 1e-12));
            prop_assert!(v * orig >= 0.0);
        }
    }

    #[test]
    fn saturation_rejects_non_finite(i in 0usize..3) {
        let mut q = vec![0.1, 0.2, 0.3];
        q[i] = f64::NAN;
        prop_assert!(saturate(&q, &[1.0, 1.0, 1.0]).is_err());
    }
}
