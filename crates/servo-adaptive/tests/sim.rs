//! Servoing the simulated Panda: convergence, and every safety stop.

use kspace_sim::panda::{SimConfig, SimPanda};
use kspace_types::{
    DeviceError, ImageState, JointLimits, KeypointCamera, Observation, VelocityRobot,
};
use proptest::prelude::*;
use servo_adaptive::{ServoConfig, ServoError, follow_path, saturate, score};

/// Wraps a rig, records what it was told, and can make its camera fail.
struct Recorder {
    sim: SimPanda,
    max_ratio: f64,
    stops: usize,
    /// Frames captured so far.
    frames: usize,
    /// Frames `[from, to)` in which no keypoint is seen.
    blackout: Option<(usize, usize)>,
    /// From this frame on, every frame repeats the previous time stamp.
    stale_from: Option<usize>,
    /// Targets set while the camera was blacked out.
    targets_in_blackout: Vec<Vec<f64>>,
    last_t: f64,
    /// The last velocity target the rig was given (zeros after a stop).
    last_target: Vec<f64>,
    /// How far the joints have moved (ground truth), summed over joints, rad.
    travel_rad: f64,
}

impl Recorder {
    fn new(cfg: SimConfig) -> Self {
        Self {
            sim: SimPanda::new(cfg).expect("valid"),
            max_ratio: 0.0,
            stops: 0,
            frames: 0,
            blackout: None,
            stale_from: None,
            targets_in_blackout: vec![],
            last_t: 0.0,
            last_target: vec![],
            travel_rad: 0.0,
        }
    }

    fn in_blackout(&self) -> bool {
        self.blackout
            .is_some_and(|(a, b)| (a..b).contains(&self.frames.saturating_sub(1)))
    }

    /// The arm was left at rest: the last thing the controller said was
    /// zero velocity (a stop, or a zero target), and the simulated arm,
    /// left alone for a second to settle (its lag and deceleration) and
    /// half a second more, does not move in that last half second.
    fn at_rest(&mut self) -> bool {
        if self.last_target.iter().any(|v| *v != 0.0) {
            return false;
        }
        let settle = |sim: &mut SimPanda, secs: f64| {
            for _ in 0..(secs * 1_000.0) as usize {
                sim.advance(1e-3).expect("advances");
            }
        };
        settle(&mut self.sim, 1.0);
        let before = self.sim.ground_truth().moving_q_rad;
        settle(&mut self.sim, 0.5);
        let after = self.sim.ground_truth();
        after.moving_q_rad == before && after.moving_qdot_rad_s.iter().all(|v| *v == 0.0)
    }
}

impl VelocityRobot for Recorder {
    fn n_joints(&self) -> usize {
        self.sim.n_joints()
    }
    fn limits(&self) -> JointLimits {
        self.sim.limits()
    }
    fn set_velocity_target(&mut self, q: &[f64]) -> Result<(), DeviceError> {
        let lim = self.sim.velocity_limits_rad_s();
        for (v, l) in q.iter().zip(&lim) {
            self.max_ratio = self.max_ratio.max(v.abs() / l.min(0.6));
        }
        if self.in_blackout() {
            self.targets_in_blackout.push(q.to_vec());
        }
        self.last_target = q.to_vec();
        self.sim.set_velocity_target(q)
    }
    fn advance(&mut self, dt: f64) -> Result<(), DeviceError> {
        let before = self.sim.ground_truth().moving_q_rad;
        self.sim.advance(dt)?;
        let after = self.sim.ground_truth().moving_q_rad;
        self.travel_rad += before
            .iter()
            .zip(&after)
            .map(|(a, b)| (b - a).abs())
            .sum::<f64>();
        Ok(())
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        self.stops += 1;
        self.last_target = vec![0.0; self.sim.n_joints()];
        self.sim.stop()
    }
}

impl KeypointCamera for Recorder {
    fn n_keypoints(&self) -> usize {
        self.sim.n_keypoints()
    }
    fn image_size_px(&self) -> [u32; 2] {
        self.sim.image_size_px()
    }
    fn capture(&mut self) -> Result<Observation, DeviceError> {
        let mut obs = self.sim.capture()?;
        self.frames += 1;
        if self.in_blackout() {
            obs.keypoints_px.iter_mut().for_each(|k| *k = None);
        }
        if self.stale_from.is_some_and(|f| self.frames > f) {
            obs.t_secs = self.last_t;
        }
        self.last_t = obs.t_secs;
        Ok(obs)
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
    assert!(rig.stops >= 1 && rig.at_rest(), "the run ends at rest");
    let m = score::score(&log, 10.0);
    assert!(
        m.execution_secs > 0.0 && m.system.rise_secs.is_some(),
        "{m:?}"
    );
}

/// The camera's delay is estimated from the exploration: near the
/// latency plus the arm's lag on a late camera, near zero on a prompt one.
#[test]
fn the_camera_delay_is_estimated_from_the_exploration() {
    for (latency, lag, lo, hi) in [(0.1, 0.02, 0.08, 0.15), (0.0, 0.0, 0.0, 0.03)] {
        let mut rig = Recorder::new(SimConfig {
            noise_px: 0.5,
            seed: 3,
            latency_secs: latency,
            lag_secs: lag,
            ..SimConfig::default()
        });
        let start = rig.sim.ground_truth().moving_q_rad;
        let path = [target(
            &rig.sim,
            &[start[0] + 0.2, start[1] + 0.2, start[2] - 0.2],
        )];
        let log = follow_path(&mut rig, &path, &ServoConfig::default(), |_, _| Ok(()))
            .expect("converges");
        assert!(
            (lo..=hi).contains(&log.camera_delay_secs),
            "latency {latency} s, lag {lag} s: estimated {} s",
            log.camera_delay_secs
        );
    }
    // A configured delay is used as it is.
    let mut rig = Recorder::new(SimConfig::default());
    let start = rig.sim.ground_truth().moving_q_rad;
    let path = [target(
        &rig.sim,
        &[start[0] + 0.2, start[1] + 0.2, start[2] - 0.2],
    )];
    let cfg = ServoConfig {
        camera_delay_secs: Some(0.05),
        ..ServoConfig::default()
    };
    let log = follow_path(&mut rig, &path, &cfg, |_, _| Ok(())).expect("converges");
    assert_eq!(log.camera_delay_secs, 0.05);
}

/// A goal past the envelope's edge: the joint stops at the edge (dead
/// reckoning from the commands), the run does not reach the goal, and the
/// guard says how often it slowed a joint.
#[test]
fn the_joint_envelope_holds_a_joint_at_its_edge() {
    let mut rig = Recorder::new(SimConfig {
        noise_px: 0.3,
        seed: 4,
        ..SimConfig::default()
    });
    let start = rig.sim.ground_truth().moving_q_rad;
    let path = [target(&rig.sim, &[start[0] + 0.35, start[1], start[2]])];
    let edge = start[0] + 0.15;
    let cfg = ServoConfig {
        envelope: Some(servo_adaptive::JointEnvelope {
            low_rad: vec![-3.0, -3.0, -1.0],
            high_rad: vec![edge, 0.0, 4.0],
            start_rad: start.clone(),
        }),
        waypoint_timeout_secs: 20.0,
        ..ServoConfig::default()
    };
    let mut highest = f64::NEG_INFINITY;
    let run = follow_path(&mut rig, &path, &cfg, |_, r: &Recorder| {
        highest = highest.max(r.sim.ground_truth().moving_q_rad[0]);
        Ok(())
    });
    let failure = run.expect_err("the goal lies past the edge");
    assert!(failure.log.envelope_clamps > 0);
    assert!(
        highest <= edge + 0.01,
        "joint 2 reached {highest} past the edge {edge}"
    );
    assert!(highest > edge - 0.05, "joint 2 stopped short: {highest}");
    // An envelope for the wrong number of joints is refused.
    let bad = ServoConfig {
        envelope: Some(servo_adaptive::JointEnvelope {
            low_rad: vec![-1.0],
            high_rad: vec![1.0],
            start_rad: vec![0.0],
        }),
        ..ServoConfig::default()
    };
    let e = follow_path(&mut rig, &path, &bad, |_, _| Ok(())).expect_err("refused");
    assert!(e.to_string().contains("envelope"), "{e}");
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
    assert!(rig.at_rest(), "{:?}", rig.sim.ground_truth());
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
    assert!(rig.at_rest());
}

/// With the gains' sign wrong the arm moves away from its goal: the
/// run-away rule stops it a second after the error passes three times its
/// best, long before the divergence rule would, and the arm travels less.
#[test]
fn an_arm_moving_away_is_stopped_within_the_run_away_window() {
    let run = |runaway_ratio| {
        let mut rig = Recorder::new(SimConfig::default());
        let start = rig.sim.ground_truth().moving_q_rad;
        let goal = target(&rig.sim, &[start[0] + 0.3, start[1] - 0.3, start[2]]);
        let cfg = ServoConfig {
            gains: vec![2.0],
            runaway_ratio,
            ..ServoConfig::default()
        };
        let err = follow_path(&mut rig, &[goal], &cfg, |_, _| Ok(())).expect_err("must fail");
        assert!(rig.at_rest(), "{err}");
        let secs = err.log.steps.last().map_or(0.0, |s| s.t_secs);
        (err, rig.travel_rad, secs)
    };
    let (on, on_rad, on_secs) = run(ServoConfig::default().runaway_ratio);
    let ServoError::RanAway {
        error_px,
        best_px,
        secs,
        ..
    } = on.error
    else {
        panic!("stopped otherwise: {on}");
    };
    assert!((1.0..1.2).contains(&secs), "{on}");
    assert!(error_px > 3.0 * best_px.max(25.0), "{on}");
    let (off, off_rad, off_secs) = run(0.0);
    assert!(!matches!(off.error, ServoError::RanAway { .. }), "{off}");
    eprintln!(
        "run-away rule on: {on} after {on_secs:.1} s, {on_rad:.2} rad travelled; \
         off: {off} after {off_secs:.1} s, {off_rad:.2} rad"
    );
    assert!(on_secs < off_secs && on_rad < off_rad, "{on_rad} {off_rad}");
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
    assert!(rig.at_rest());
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
    assert!(rig.at_rest());
    assert_eq!(err.log.steps.len(), 60);
}

fn short_path(rig: &Recorder) -> Vec<ImageState> {
    let start = rig.sim.ground_truth().moving_q_rad;
    vec![target(
        &rig.sim,
        &[start[0] + 0.2, start[1] - 0.2, start[2]],
    )]
}

#[test]
fn a_short_dropout_holds_the_robot_still_and_the_run_goes_on() {
    let mut rig = Recorder::new(SimConfig::default());
    // Frames 53, 54 and 55 (past the 50-step initialisation) see nothing.
    rig.blackout = Some((53, 56));
    let path = short_path(&rig);
    let log = follow_path(&mut rig, &path, &ServoConfig::default(), |_, _| Ok(()))
        .expect("three missing frames are within the allowed five");
    assert!(log.succeeded());
    assert_eq!(log.held_frames, 3);
    assert_eq!(rig.targets_in_blackout.len(), 3);
    assert!(
        rig.targets_in_blackout
            .iter()
            .all(|t| t.iter().all(|v| *v == 0.0)),
        "{:?}",
        rig.targets_in_blackout
    );
}

#[test]
fn a_long_dropout_stops_the_robot_with_the_reason() {
    let mut rig = Recorder::new(SimConfig::default());
    rig.blackout = Some((53, 200));
    let path = short_path(&rig);
    let err = follow_path(&mut rig, &path, &ServoConfig::default(), |_, _| Ok(()))
        .expect_err("more than five missing frames end the run");
    match &err.error {
        ServoError::LostTracking {
            missing, frames, ..
        } => {
            assert_eq!(*frames, 6);
            assert_eq!(missing.len(), 9);
        }
        other => panic!("expected lost tracking, got {other}"),
    }
    assert!(err.to_string().contains("6 frames in a row"), "{err}");
    assert!(rig.at_rest());
}

#[test]
fn stale_frames_are_not_used_and_end_the_run() {
    let mut rig = Recorder::new(SimConfig::default());
    rig.stale_from = Some(53);
    let path = short_path(&rig);
    let err = follow_path(&mut rig, &path, &ServoConfig::default(), |_, _| Ok(()))
        .expect_err("frames that never get newer end the run");
    assert!(
        matches!(&err.error, ServoError::LostTracking { missing, .. } if missing.is_empty()),
        "{err}"
    );
    assert!(rig.at_rest());
}

#[test]
fn a_panic_inside_the_loop_leaves_the_robot_at_rest() {
    let mut rig = Recorder::new(SimConfig::default());
    let path = short_path(&rig);
    let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        let mut n = 0;
        follow_path(&mut rig, &path, &ServoConfig::default(), |_, _| {
            n += 1;
            assert!(n < 55, "a bug in the observer");
            Ok(())
        })
    }));
    assert!(outcome.is_err(), "the observer panicked");
    assert!(rig.stops >= 1);
    assert!(rig.at_rest(), "{:?}", rig.sim.ground_truth());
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
