//! [`SimPanda`]: the simulated Panda and its eye-to-hand camera.

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use kspace_types::{
    CameraModel, DeviceError, ImageState, Intrinsics, KeypointCamera, Observation, VelocityRobot,
};

use crate::kinematics::{self, N_JOINTS, Q_MAX_RAD, Q_MIN_RAD, QDOT_MAX_RAD_S};
use crate::{KeypointSpec, default_keypoints};

/// Why a simulator could not be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A configuration value is out of range.
    #[error("invalid simulator configuration: {0}")]
    InvalidConfig(String),
}

/// The simulator's configuration. Every random choice draws from `seed`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimConfig {
    /// Which joints (0-based, 0..7) the velocity commands drive, in order.
    /// Default: joints 2, 4 and 6 of the Panda, i.e. `[1, 3, 5]`.
    pub moving_joints: Vec<usize>,
    /// Initial angles of all seven joints; the others stay here.
    pub initial_q_rad: [f64; N_JOINTS],
    /// The camera.
    pub camera: CameraModel,
    /// The tracked points.
    pub keypoints: Vec<KeypointSpec>,
    /// Standard deviation of Gaussian pixel noise on each coordinate.
    pub noise_px: f64,
    /// Probability that a keypoint goes undetected in a frame.
    pub dropout_prob: f64,
    /// Physics integration rate, Hz.
    pub integration_hz: f64,
    /// Seed of the noise and dropout generator.
    pub seed: u64,
}

/// The default camera: like a RealSense D435i at 640x480 (fx = fy = 615 px),
/// 1.75 m from the arm's plane of motion (the world x-z plane), looking
/// along +y so the plane fills the image; the table (z = 0) falls near
/// image row 405.
pub fn default_camera() -> CameraModel {
    CameraModel::look_at(
        Intrinsics::realsense_d435i_640x480(),
        Point3::new(0.25, -1.75, 0.47),
        Point3::new(0.25, 0.0, 0.47),
        Vector3::z(),
    )
    .expect("the default camera's look-at is well posed")
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            moving_joints: vec![1, 3, 5],
            initial_q_rad: [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, std::f64::consts::FRAC_PI_4],
            camera: default_camera(),
            keypoints: default_keypoints(),
            noise_px: 0.0,
            dropout_prob: 0.0,
            integration_hz: 1000.0,
            seed: 0,
        }
    }
}

impl SimConfig {
    fn validate(&self) -> Result<(), SimError> {
        let bad = |m: String| Err(SimError::InvalidConfig(m));
        if self.moving_joints.is_empty() {
            return bad("no moving joints".into());
        }
        let mut seen = [false; N_JOINTS];
        for &j in &self.moving_joints {
            if j >= N_JOINTS || seen[j] {
                return bad(format!(
                    "moving joint index {j} is out of range or repeated"
                ));
            }
            seen[j] = true;
        }
        if !kinematics::within_limits(&self.initial_q_rad) {
            return bad(format!(
                "initial joint angles {:?} are outside the Panda's limits",
                self.initial_q_rad
            ));
        }
        if self.keypoints.len() < 2 {
            return bad(format!(
                "{} keypoints; at least 2 needed",
                self.keypoints.len()
            ));
        }
        if let Some(k) = self.keypoints.iter().find(|k| !k.is_valid()) {
            return bad(format!(
                "keypoint {:?} has link {} or a non-finite offset",
                k.name, k.link
            ));
        }
        if !(self.noise_px.is_finite() && self.noise_px >= 0.0) {
            return bad(format!(
                "noise_px {} must be finite and >= 0",
                self.noise_px
            ));
        }
        if !(0.0..=1.0).contains(&self.dropout_prob) {
            return bad(format!(
                "dropout_prob {} must be in [0, 1]",
                self.dropout_prob
            ));
        }
        if !(self.integration_hz.is_finite() && self.integration_hz >= 1.0) {
            return bad(format!(
                "integration_hz {} must be >= 1",
                self.integration_hz
            ));
        }
        Ok(())
    }
}

/// Ground truth of the simulator. **Benchmarks and scoring only**: the
/// planner and the servo never receive it.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundTruth {
    /// All seven joint angles, rad.
    pub q_rad: [f64; N_JOINTS],
    /// The moving joints' angles, rad, in `moving_joints` order.
    pub moving_q_rad: Vec<f64>,
    /// Simulated time, seconds.
    pub t_secs: f64,
    /// Whether a command ever pushed a joint into its position limit.
    pub hit_joint_limit: bool,
    /// The first joint (0-based, 0..7) that hit its limit.
    pub first_limit_joint: Option<usize>,
}

/// A simulated Panda with a simulated camera and keypoint tracker.
#[derive(Debug, Clone)]
pub struct SimPanda {
    config: SimConfig,
    q_rad: [f64; N_JOINTS],
    t_secs: f64,
    hit_joint_limit: bool,
    first_limit_joint: Option<usize>,
    rng: ChaCha8Rng,
}

impl SimPanda {
    /// A simulator in its initial pose.
    ///
    /// # Errors
    /// [`SimError::InvalidConfig`] for an unusable configuration.
    pub fn new(config: SimConfig) -> Result<Self, SimError> {
        config.validate()?;
        Ok(Self {
            q_rad: config.initial_q_rad,
            t_secs: 0.0,
            hit_joint_limit: false,
            first_limit_joint: None,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// Ground truth, for benchmarks and scoring only.
    pub fn ground_truth(&self) -> GroundTruth {
        GroundTruth {
            q_rad: self.q_rad,
            moving_q_rad: self
                .config
                .moving_joints
                .iter()
                .map(|&j| self.q_rad[j])
                .collect(),
            t_secs: self.t_secs,
            hit_joint_limit: self.hit_joint_limit,
            first_limit_joint: self.first_limit_joint,
        }
    }

    /// Teleports the moving joints (benchmark set-up only, e.g. to place
    /// the arm at a trial's start).
    ///
    /// # Errors
    /// [`SimError::InvalidConfig`] for a wrong length or angles outside the limits.
    pub fn set_moving_joints(&mut self, q_rad: &[f64]) -> Result<(), SimError> {
        if q_rad.len() != self.config.moving_joints.len() {
            return Err(SimError::InvalidConfig(format!(
                "expected {} moving joint angles, got {}",
                self.config.moving_joints.len(),
                q_rad.len()
            )));
        }
        let mut q = self.q_rad;
        for (&j, &v) in self.config.moving_joints.iter().zip(q_rad) {
            q[j] = v;
        }
        if !kinematics::within_limits(&q) || q.iter().any(|v| !v.is_finite()) {
            return Err(SimError::InvalidConfig(format!(
                "joint angles {q:?} are outside the limits"
            )));
        }
        self.q_rad = q;
        self.hit_joint_limit = false;
        self.first_limit_joint = None;
        Ok(())
    }

    /// Noise-free keypoints of configuration `q_rad` (all seven joints);
    /// `None` where a point is behind the camera or outside the image.
    pub fn project_keypoints(&self, q_rad: &[f64; N_JOINTS]) -> Vec<Option<[f64; 2]>> {
        let frames = kinematics::frames_in_world(q_rad);
        let cam = &self.config.camera;
        self.config
            .keypoints
            .iter()
            .map(|k| {
                cam.project(&kinematics::point_in_world(&frames, k.link, k.offset_m))
                    .filter(|px| cam.in_image(*px))
            })
            .collect()
    }

    /// The noise-free image state of the moving-joint angles `moving_q_rad`
    /// (others at their fixed values), or `None` if a keypoint is out of view.
    pub fn image_state_at(&self, moving_q_rad: &[f64]) -> Option<ImageState> {
        let mut q = self.q_rad;
        for (&j, &v) in self.config.moving_joints.iter().zip(moving_q_rad) {
            q[j] = v;
        }
        let points: Option<Vec<[f64; 2]>> = self.project_keypoints(&q).into_iter().collect();
        ImageState::new(&points?).ok()
    }

    /// The world positions of every keypoint at the current pose
    /// (ground truth, for scoring).
    pub fn keypoints_in_world(&self) -> Vec<Point3<f64>> {
        let frames = kinematics::frames_in_world(&self.q_rad);
        self.config
            .keypoints
            .iter()
            .map(|k| kinematics::point_in_world(&frames, k.link, k.offset_m))
            .collect()
    }

    fn gaussian(&mut self) -> f64 {
        // Box-Muller; u1 in (0, 1] keeps the log finite.
        let u1: f64 = 1.0 - self.rng.random::<f64>();
        let u2: f64 = self.rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

impl VelocityRobot for SimPanda {
    fn n_joints(&self) -> usize {
        self.config.moving_joints.len()
    }

    fn velocity_limits_rad_s(&self) -> Vec<f64> {
        self.config
            .moving_joints
            .iter()
            .map(|&j| QDOT_MAX_RAD_S[j])
            .collect()
    }

    fn command_velocity(
        &mut self,
        qdot_rad_s: &[f64],
        duration_secs: f64,
    ) -> Result<(), DeviceError> {
        let n = self.n_joints();
        if qdot_rad_s.len() != n {
            return Err(DeviceError::CommandRefused(format!(
                "expected {n} joint velocities, got {}",
                qdot_rad_s.len()
            )));
        }
        if !(duration_secs.is_finite() && duration_secs >= 0.0) {
            return Err(DeviceError::CommandRefused(format!(
                "duration {duration_secs} s must be finite and >= 0"
            )));
        }
        for (i, (&v, &j)) in qdot_rad_s
            .iter()
            .zip(&self.config.moving_joints)
            .enumerate()
        {
            if !v.is_finite() || v.abs() > QDOT_MAX_RAD_S[j] + 1e-12 {
                return Err(DeviceError::CommandRefused(format!(
                    "velocity {v} rad/s of commanded joint {i} (Panda joint {}) exceeds its limit {} rad/s",
                    j + 1,
                    QDOT_MAX_RAD_S[j]
                )));
            }
        }
        let h = 1.0 / self.config.integration_hz;
        // Whole integration steps, then the remainder, so the applied time
        // is exactly `duration_secs`.
        let n_steps = (duration_secs / h).floor() as u64;
        let rest = duration_secs - n_steps as f64 * h;
        let moving = self.config.moving_joints.clone();
        let advance = |q: &mut [f64; N_JOINTS], dt: f64, first: &mut Option<usize>| {
            for (&j, &v) in moving.iter().zip(qdot_rad_s) {
                let next = q[j] + v * dt;
                let clamped = next.clamp(Q_MIN_RAD[j], Q_MAX_RAD[j]);
                if clamped != next && first.is_none() {
                    *first = Some(j);
                }
                q[j] = clamped;
            }
        };
        for _ in 0..n_steps {
            advance(&mut self.q_rad, h, &mut self.first_limit_joint);
        }
        if rest > 0.0 {
            advance(&mut self.q_rad, rest, &mut self.first_limit_joint);
        }
        self.hit_joint_limit = self.first_limit_joint.is_some();
        self.t_secs += duration_secs;
        Ok(())
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        Ok(())
    }
}

impl KeypointCamera for SimPanda {
    fn n_keypoints(&self) -> usize {
        self.config.keypoints.len()
    }

    fn capture(&mut self) -> Result<Observation, DeviceError> {
        let clean = self.project_keypoints(&self.q_rad);
        let mut keypoints_px = Vec::with_capacity(clean.len());
        for p in clean {
            let dropped = self.config.dropout_prob > 0.0
                && self.rng.random::<f64>() < self.config.dropout_prob;
            let noisy = match p {
                Some([x, y]) if self.config.noise_px > 0.0 => {
                    let (nx, ny) = (self.gaussian(), self.gaussian());
                    Some([x + self.config.noise_px * nx, y + self.config.noise_px * ny])
                }
                other => other,
            };
            keypoints_px.push(if dropped { None } else { noisy });
        }
        Ok(Observation {
            t_secs: self.t_secs,
            keypoints_px,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_pose_is_fully_visible_with_nine_keypoints() {
        let mut sim = SimPanda::new(SimConfig::default()).expect("valid");
        let obs = sim.capture().expect("capture");
        assert_eq!(obs.keypoints_px.len(), 9);
        assert!(obs.complete_state().is_some(), "{obs:?}");
    }

    #[test]
    fn velocity_integrates_and_other_joints_stay() {
        let mut sim = SimPanda::new(SimConfig::default()).expect("valid");
        let before = sim.ground_truth();
        sim.command_velocity(&[0.1, -0.2, 0.3], 0.5)
            .expect("within limits");
        let after = sim.ground_truth();
        let expected = [-0.3 + 0.05, -2.2 - 0.1, 2.0 + 0.15];
        for (a, e) in after.moving_q_rad.iter().zip(expected) {
            assert!((a - e).abs() < 1e-9, "{a} vs {e}");
        }
        for j in [0, 2, 4, 6] {
            assert_eq!(after.q_rad[j], before.q_rad[j]);
        }
        assert!((after.t_secs - 0.5).abs() < 1e-12);
    }

    #[test]
    fn over_limit_and_nan_commands_are_refused() {
        let mut sim = SimPanda::new(SimConfig::default()).expect("valid");
        let before = sim.ground_truth();
        assert!(sim.command_velocity(&[3.0, 0.0, 0.0], 0.1).is_err());
        assert!(sim.command_velocity(&[f64::NAN, 0.0, 0.0], 0.1).is_err());
        assert!(sim.command_velocity(&[0.0, 0.0], 0.1).is_err());
        assert_eq!(
            sim.ground_truth(),
            before,
            "a refused command must not move the arm"
        );
    }

    #[test]
    fn joint_limits_clamp_and_are_reported() {
        let mut sim = SimPanda::new(SimConfig::default()).expect("valid");
        sim.command_velocity(&[0.0, 2.0, 0.0], 2.0)
            .expect("within velocity limits");
        let gt = sim.ground_truth();
        assert!(gt.hit_joint_limit);
        assert_eq!(gt.first_limit_joint, Some(3));
        assert!((gt.q_rad[3] - Q_MAX_RAD[3]).abs() < 1e-12);
    }

    #[test]
    fn noise_is_seeded() {
        let cfg = SimConfig {
            noise_px: 1.0,
            seed: 7,
            ..SimConfig::default()
        };
        let a = SimPanda::new(cfg.clone())
            .expect("valid")
            .capture()
            .expect("capture");
        let b = SimPanda::new(cfg)
            .expect("valid")
            .capture()
            .expect("capture");
        assert_eq!(a, b);
        let clean = SimPanda::new(SimConfig::default())
            .expect("valid")
            .capture()
            .expect("capture");
        assert_ne!(a, clean);
    }

    #[test]
    fn bad_configs_are_rejected() {
        let repeated = SimConfig {
            moving_joints: vec![1, 1],
            ..SimConfig::default()
        };
        assert!(SimPanda::new(repeated).is_err());
        let dropout = SimConfig {
            dropout_prob: 2.0,
            ..SimConfig::default()
        };
        assert!(SimPanda::new(dropout).is_err());
        let mut outside = SimConfig::default();
        outside.initial_q_rad[3] = 0.0;
        assert!(SimPanda::new(outside).is_err());
    }
}
