//! [`SimPanda`]: the simulated Panda and its eye-to-hand camera.

use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use kspace_types::{
    CameraModel, DeviceError, ImageState, Intrinsics, JointLimits, JointReadout, KeypointCamera,
    KeypointSpec, Observation, StreamConfig, VelocityRobot, VelocityStream,
};

use hal_panda::default_keypoints;

use crate::noise::standard_normal;
use hal_panda::kinematics::{self, N_FRAMES, N_JOINTS, Q_MAX_RAD, Q_MIN_RAD, QDOT_MAX_RAD_S};

/// How the simulated arm responds to velocity targets.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Dynamics {
    /// Franka's rate limiter: each 1 kHz tick stays within the joint's
    /// velocity, acceleration and jerk limits (libfranka's values).
    #[default]
    Franka,
    /// Velocity limits only: a step target is followed within one tick.
    Ideal,
}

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
    /// Rate of the robot-side loop (rate limiter, watchdog, integration), Hz.
    pub integration_hz: f64,
    /// How the arm responds to velocity targets.
    #[serde(default)]
    pub dynamics: Dynamics,
    /// With no fresh velocity target for this long, the arm decelerates
    /// to rest, seconds.
    #[serde(default = "default_watchdog_secs")]
    pub watchdog_secs: f64,
    /// Seed of the noise and dropout generator.
    pub seed: u64,
    /// First-order lag of the joints' velocity response behind the rate
    /// limiter's output (the motors and their controllers), seconds; 0:
    /// none.
    #[serde(default)]
    pub lag_secs: f64,
    /// A frame shows the arm as it was this long before it is delivered
    /// and carries that time stamp (exposure and transport), seconds.
    #[serde(default)]
    pub latency_secs: f64,
    /// The camera's exposure, seconds; 0: an instant. A frame then shows
    /// each keypoint where it was on average over the exposure (a
    /// detector finds the middle of a motion-blurred smear), and it is
    /// stamped with the exposure's middle: the arm as it was
    /// `latency_secs + exposure_secs / 2` before delivery.
    // Left out when zero, so configurations without one (and the datasets
    // that record them) read as before.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub exposure_secs: f64,
    /// The joints that are not commanded creep at constant rates drawn
    /// (seeded) from a normal distribution of this deviation, rad/s (a
    /// real arm's holding controllers are not perfect); 0: they stay.
    #[serde(default)]
    pub drift_rad_s: f64,
    /// Probability that a keypoint is a stray detection, 15 to 60 px from
    /// where it should be.
    #[serde(default)]
    pub outlier_prob: f64,
    /// Probability that a keypoint swaps places with its successor along
    /// the arm in a frame (a detector confusing neighbours).
    #[serde(default)]
    pub swap_prob: f64,
    /// Probability that a keypoint hidden from the camera by one of the
    /// world's obstacle bodies ([`SimPanda::set_occluders`]) goes
    /// undetected in a frame (otherwise it is reported where it is, as a
    /// detector that guesses through an occluder would).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub occlusion_miss_prob: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// Named sets of the simulator's fidelity settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SimProfile {
    /// Commands executed within one tick, frames without delay or error:
    /// for comparison.
    Ideal,
    /// Franka's rate limits; frames without delay, noise as asked (the
    /// simulator's behaviour before profiles existed).
    #[default]
    Limits,
    /// An arm and camera that lag and err like the real ones: Franka's
    /// rate limits and a 20 ms velocity lag, frames 2 camera periods
    /// (67 ms) old and exposed for 15 ms (a RealSense colour stream's
    /// auto-exposure in a lit lab), 0.5 px noise, 0.5 % missed, 0.5 %
    /// stray and 0.2 % swapped keypoints, 78 % of the keypoints that
    /// obstacles hide missed (the rendered detector reports the other
    /// 22 %), uncommanded joints drifting ~0.002 rad/s.
    Paper,
}

impl std::str::FromStr for SimProfile {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "ideal" => Ok(Self::Ideal),
            "limits" => Ok(Self::Limits),
            "paper" => Ok(Self::Paper),
            other => Err(format!(
                "unknown simulator profile {other:?}: ideal, limits or paper"
            )),
        }
    }
}

impl std::fmt::Display for SimProfile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Ideal => "ideal",
            Self::Limits => "limits",
            Self::Paper => "paper",
        })
    }
}

impl SimProfile {
    /// `base` with this profile's fidelity settings (the camera, the
    /// joints, the seed and the keypoints stay as they are).
    pub fn apply(self, base: SimConfig) -> SimConfig {
        match self {
            SimProfile::Ideal => SimConfig {
                dynamics: Dynamics::Ideal,
                noise_px: 0.0,
                dropout_prob: 0.0,
                ..SimProfile::Limits.apply(base)
            },
            SimProfile::Limits => SimConfig {
                dynamics: Dynamics::Franka,
                lag_secs: 0.0,
                latency_secs: 0.0,
                exposure_secs: 0.0,
                drift_rad_s: 0.0,
                outlier_prob: 0.0,
                swap_prob: 0.0,
                occlusion_miss_prob: 0.0,
                ..base
            },
            SimProfile::Paper => SimConfig {
                dynamics: Dynamics::Franka,
                noise_px: 0.5,
                dropout_prob: 0.005,
                lag_secs: 0.02,
                latency_secs: 2.0 / 30.0,
                exposure_secs: 0.015,
                drift_rad_s: 0.002,
                outlier_prob: 0.005,
                swap_prob: 0.002,
                occlusion_miss_prob: 0.78,
                ..base
            },
        }
    }
}

fn default_watchdog_secs() -> f64 {
    StreamConfig::default().watchdog_secs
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
            dynamics: Dynamics::Franka,
            watchdog_secs: default_watchdog_secs(),
            seed: 0,
            lag_secs: 0.0,
            latency_secs: 0.0,
            exposure_secs: 0.0,
            drift_rad_s: 0.0,
            outlier_prob: 0.0,
            swap_prob: 0.0,
            occlusion_miss_prob: 0.0,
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
        if let Some(k) = self.keypoints.iter().find(|k| !k.is_valid(N_FRAMES)) {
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
        for (name, p) in [
            ("dropout_prob", self.dropout_prob),
            ("outlier_prob", self.outlier_prob),
            ("swap_prob", self.swap_prob),
            ("occlusion_miss_prob", self.occlusion_miss_prob),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return bad(format!("{name} {p} must be in [0, 1]"));
            }
        }
        for (name, v, max) in [
            ("lag_secs", self.lag_secs, 1.0),
            ("latency_secs", self.latency_secs, 1.0),
            ("exposure_secs", self.exposure_secs, 0.1),
            ("drift_rad_s", self.drift_rad_s, 0.1),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return bad(format!("{name} {v} must lie in [0, {max}]"));
            }
        }
        if !(self.integration_hz.is_finite() && self.integration_hz >= 1.0) {
            return bad(format!(
                "integration_hz {} must be >= 1",
                self.integration_hz
            ));
        }
        if !(self.watchdog_secs.is_finite() && self.watchdog_secs > 0.0) {
            return bad(format!(
                "watchdog_secs {} must be finite and positive",
                self.watchdog_secs
            ));
        }
        Ok(())
    }

    /// The commanded joints' limits under this configuration's dynamics.
    pub fn limits(&self) -> JointLimits {
        match self.dynamics {
            Dynamics::Franka => kinematics::franka_limits(&self.moving_joints),
            Dynamics::Ideal => JointLimits::velocity_only(
                self.moving_joints
                    .iter()
                    .map(|&j| QDOT_MAX_RAD_S[j])
                    .collect(),
            )
            .expect("Franka's velocity limits are positive and finite"),
        }
    }

    fn stream(&self) -> VelocityStream {
        VelocityStream::new(
            self.limits(),
            StreamConfig {
                tick_secs: 1.0 / self.integration_hz,
                watchdog_secs: self.watchdog_secs,
            },
        )
        .expect("validated tick and watchdog")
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
    /// The moving joints' velocities now, rad/s (what the loop executes).
    pub moving_qdot_rad_s: Vec<f64>,
    /// How often the watchdog zeroed a stale velocity target.
    pub watchdog_trips: u64,
}

/// A simulated Panda with a simulated camera and keypoint tracker.
#[derive(Debug, Clone)]
pub struct SimPanda {
    config: SimConfig,
    q_rad: [f64; N_JOINTS],
    t_secs: f64,
    hit_joint_limit: bool,
    first_limit_joint: Option<usize>,
    stream: VelocityStream,
    rng: ChaCha8Rng,
    /// The executed velocity of the moving joints (after the lag).
    qdot_rad_s: Vec<f64>,
    /// Creep rates of all joints (zero for the moving ones).
    drift: [f64; N_JOINTS],
    /// Recent poses with their times, for a camera with latency.
    past: std::collections::VecDeque<(f64, [f64; N_JOINTS])>,
    /// Every tick's pose since [`SimPanda::record_trail`] (ground truth,
    /// for the 3-D judge).
    trail: Option<Vec<[f64; N_JOINTS]>>,
    /// The world's obstacle bodies that can hide keypoints.
    occluders: Vec<crate::panda::judge::Body>,
}

impl SimPanda {
    /// A simulator in its initial pose.
    ///
    /// # Errors
    /// [`SimError::InvalidConfig`] for an unusable configuration.
    pub fn new(config: SimConfig) -> Result<Self, SimError> {
        config.validate()?;
        let mut sim = Self {
            q_rad: config.initial_q_rad,
            t_secs: 0.0,
            hit_joint_limit: false,
            first_limit_joint: None,
            stream: config.stream(),
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            qdot_rad_s: vec![0.0; config.moving_joints.len()],
            drift: [0.0; N_JOINTS],
            past: std::collections::VecDeque::new(),
            trail: None,
            occluders: Vec::new(),
            config,
        };
        if sim.config.drift_rad_s > 0.0 {
            // Its own stream of draws, so drift leaves the noise as it was.
            let mut rng = ChaCha8Rng::seed_from_u64(sim.config.seed ^ 0xd81f_7a11);
            for j in 0..N_JOINTS {
                if !sim.config.moving_joints.contains(&j) {
                    sim.drift[j] = sim.config.drift_rad_s * standard_normal(&mut rng);
                }
            }
        }
        Ok(sim)
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// Puts obstacle bodies into the world: keypoints they hide from the
    /// camera go missing with probability
    /// [`SimConfig::occlusion_miss_prob`].
    pub fn set_occluders(&mut self, bodies: Vec<crate::panda::judge::Body>) {
        self.occluders = bodies;
    }

    /// Whether each keypoint of the pose `q_rad` is hidden from the camera
    /// by an occluder (a keypoint inside a link is not hidden by it: the
    /// arm's own links are not occluders here).
    fn hidden(&self, q_rad: &[f64; N_JOINTS]) -> Vec<bool> {
        let eye = self.config.camera.center_in_world();
        self.keypoints_at(q_rad)
            .iter()
            .map(|p| self.occluders.iter().any(|b| b.hides(&eye, p, 1e-3)))
            .collect()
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
            moving_qdot_rad_s: self.qdot_rad_s.clone(),
            watchdog_trips: self.stream.watchdog_trips(),
        }
    }

    /// Teleports the moving joints, at rest (benchmark set-up only, e.g.
    /// to place the arm at a trial's start).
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
        self.stream = self.config.stream();
        self.qdot_rad_s.iter_mut().for_each(|v| *v = 0.0);
        self.past.clear();
        if self.trail.is_some() {
            self.trail = Some(vec![self.q_rad]);
        }
        Ok(())
    }

    /// Starts keeping every tick's pose (all seven joints), beginning with
    /// the current one: ground truth for judging a run continuously
    /// ([`crate::panda::judge::Judge::sweep`]). About 56 bytes a simulated
    /// millisecond.
    pub fn record_trail(&mut self) {
        self.trail = Some(vec![self.q_rad]);
    }

    /// The poses kept since [`Self::record_trail`], one a tick (empty when
    /// not recording).
    pub fn trail(&self) -> &[[f64; N_JOINTS]] {
        self.trail.as_deref().unwrap_or(&[])
    }

    /// Noise-free keypoints of configuration `q_rad` (all seven joints);
    /// `None` where a point is behind the camera or outside the image.
    pub fn project_keypoints(&self, q_rad: &[f64; N_JOINTS]) -> Vec<Option<[f64; 2]>> {
        let cam = &self.config.camera;
        self.keypoints_at(q_rad)
            .iter()
            .map(|p| cam.project(p).filter(|px| cam.in_image(*px)))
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
        self.keypoints_at(&self.q_rad)
    }

    /// The keypoints in the world (metres) with the arm at `q_rad`.
    fn keypoints_at(&self, q_rad: &[f64; N_JOINTS]) -> Vec<Point3<f64>> {
        let frames = kinematics::frames_in_world(q_rad);
        self.config
            .keypoints
            .iter()
            .map(|k| kinematics::point_in_world(&frames, k.link, k.offset_m))
            .collect()
    }

    fn gaussian(&mut self) -> f64 {
        standard_normal(&mut self.rng)
    }
}

impl SimPanda {
    /// One tick of the robot-side loop lasting `dt_secs`: the rate-limited
    /// velocity, integrated, clamped at the position limits.
    fn tick(&mut self, dt_secs: f64) {
        let v = self.stream.tick(dt_secs);
        // The lag, exact for a constant input over the tick.
        let keep = if self.config.lag_secs > 0.0 {
            (-dt_secs / self.config.lag_secs).exp()
        } else {
            0.0
        };
        for (e, &target) in self.qdot_rad_s.iter_mut().zip(v) {
            *e = keep * *e + (1.0 - keep) * target;
        }
        for (j, rate) in self.drift.iter().enumerate() {
            if *rate != 0.0 {
                self.q_rad[j] = (self.q_rad[j] + rate * dt_secs).clamp(Q_MIN_RAD[j], Q_MAX_RAD[j]);
            }
        }
        for (&j, &qdot) in self.config.moving_joints.iter().zip(&self.qdot_rad_s) {
            let next = self.q_rad[j] + qdot * dt_secs;
            let clamped = next.clamp(Q_MIN_RAD[j], Q_MAX_RAD[j]);
            if clamped != next && self.first_limit_joint.is_none() {
                self.first_limit_joint = Some(j);
            }
            self.q_rad[j] = clamped;
        }
        self.hit_joint_limit = self.first_limit_joint.is_some();
        self.t_secs += dt_secs;
        if let Some(trail) = &mut self.trail {
            trail.push(self.q_rad);
        }
        if self.config.latency_secs > 0.0 || self.config.exposure_secs > 0.0 {
            self.past.push_back((self.t_secs, self.q_rad));
            let keep_after =
                self.t_secs - self.config.latency_secs - self.config.exposure_secs - 0.01;
            while self.past.len() > 2 && self.past[1].0 <= keep_after {
                self.past.pop_front();
            }
        }
    }

    /// The pose `latency_secs` ago and its time (the initial pose before
    /// the simulation has run that long).
    fn seen_pose(&self) -> (f64, [f64; N_JOINTS]) {
        let lat = self.config.latency_secs;
        if lat <= 0.0 {
            return (self.t_secs, self.q_rad);
        }
        let when = self.t_secs - lat;
        let pose = self
            .past
            .iter()
            .rev()
            .find(|(t, _)| *t <= when + 1e-9)
            .map_or_else(|| self.past.front().map_or(self.q_rad, |p| p.1), |p| p.1);
        (when, pose)
    }
}

impl SimPanda {
    /// The keypoints averaged over the exposure that ends at `end` (whose
    /// pose is `last`), and the exposure's middle. A keypoint out of sight
    /// at any moment of it is missing.
    fn exposed(&self, end: f64, last: &[f64; N_JOINTS]) -> (f64, Vec<Option<[f64; 2]>>) {
        let start = end - self.config.exposure_secs;
        let mut poses: Vec<&[f64; N_JOINTS]> = self
            .past
            .iter()
            .filter(|(t, _)| *t > start + 1e-9 && *t < end - 1e-9)
            .map(|(_, q)| q)
            .collect();
        poses.push(last);
        let mut sum = vec![Some([0.0, 0.0]); self.config.keypoints.len()];
        for q in &poses {
            for (acc, p) in sum.iter_mut().zip(self.project_keypoints(q)) {
                *acc = match (*acc, p) {
                    (Some(a), Some(p)) => Some([a[0] + p[0], a[1] + p[1]]),
                    _ => None,
                };
            }
        }
        let n = poses.len() as f64;
        let mean = sum
            .into_iter()
            .map(|a| a.map(|a| [a[0] / n, a[1] / n]))
            .collect();
        (end - self.config.exposure_secs / 2.0, mean)
    }
}

/// Longest simulated time [`VelocityRobot::stop`] waits for rest, seconds.
const STOP_TIMEOUT_SECS: f64 = 5.0;

impl VelocityRobot for SimPanda {
    fn n_joints(&self) -> usize {
        self.config.moving_joints.len()
    }

    fn joint_ids(&self) -> Vec<usize> {
        self.config.moving_joints.clone()
    }

    fn limits(&self) -> JointLimits {
        self.stream.limits().clone()
    }

    fn set_velocity_target(&mut self, qdot_rad_s: &[f64]) -> Result<(), DeviceError> {
        self.stream.set_target(qdot_rad_s)
    }

    fn advance(&mut self, duration_secs: f64) -> Result<(), DeviceError> {
        kspace_types::safety::check_duration(duration_secs)?;
        let h = 1.0 / self.config.integration_hz;
        // Whole ticks, then the remainder, so the simulated time is
        // exactly `duration_secs`.
        let n_ticks = (duration_secs / h + 1e-9).floor() as u64;
        let rest = duration_secs - n_ticks as f64 * h;
        for _ in 0..n_ticks {
            self.tick(h);
        }
        if rest > 1e-12 {
            self.tick(rest);
        }
        Ok(())
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        self.stream.request_stop();
        let h = 1.0 / self.config.integration_hz;
        let mut waited = 0.0;
        while !self.stream.at_rest() || self.qdot_rad_s.iter().any(|v| v.abs() > 1e-6) {
            if waited > STOP_TIMEOUT_SECS {
                return Err(DeviceError::Fault(format!(
                    "the simulated arm did not come to rest within {STOP_TIMEOUT_SECS} s"
                )));
            }
            self.tick(h);
            waited += h;
        }
        Ok(())
    }
}

impl JointReadout for SimPanda {
    /// The simulated encoders: all seven joint angles (for collection).
    fn read_joints_rad(&mut self) -> Result<Vec<f64>, DeviceError> {
        Ok(self.q_rad.to_vec())
    }
}

impl KeypointCamera for SimPanda {
    fn n_keypoints(&self) -> usize {
        self.config.keypoints.len()
    }

    fn image_size_px(&self) -> [u32; 2] {
        let i = self.config.camera.intrinsics();
        [i.width, i.height]
    }

    fn capture(&mut self) -> Result<Observation, DeviceError> {
        let (t_secs, pose) = self.seen_pose();
        let (t_secs, mut clean) = if self.config.exposure_secs > 0.0 {
            self.exposed(t_secs, &pose)
        } else {
            (t_secs, self.project_keypoints(&pose))
        };
        if self.config.occlusion_miss_prob > 0.0 && !self.occluders.is_empty() {
            for (p, hidden) in clean.iter_mut().zip(self.hidden(&pose)) {
                if hidden && self.rng.random::<f64>() < self.config.occlusion_miss_prob {
                    *p = None;
                }
            }
        }
        if self.config.swap_prob > 0.0 {
            for k in 0..clean.len().saturating_sub(1) {
                if self.rng.random::<f64>() < self.config.swap_prob {
                    clean.swap(k, k + 1);
                }
            }
        }
        let mut keypoints_px = Vec::with_capacity(clean.len());
        for p in clean {
            let dropped = self.config.dropout_prob > 0.0
                && self.rng.random::<f64>() < self.config.dropout_prob;
            let mut noisy = match p {
                Some([x, y]) if self.config.noise_px > 0.0 => {
                    let (nx, ny) = (self.gaussian(), self.gaussian());
                    Some([x + self.config.noise_px * nx, y + self.config.noise_px * ny])
                }
                other => other,
            };
            if self.config.outlier_prob > 0.0
                && self.rng.random::<f64>() < self.config.outlier_prob
                && let Some([x, y]) = noisy
            {
                let r = 15.0 + 45.0 * self.rng.random::<f64>();
                let a = std::f64::consts::TAU * self.rng.random::<f64>();
                let stray = [x + r * a.cos(), y + r * a.sin()];
                noisy = Some(stray).filter(|p| self.config.camera.in_image(*p));
            }
            keypoints_px.push(if dropped { None } else { noisy });
        }
        Ok(Observation {
            t_secs,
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
    fn keypoints_hidden_by_an_occluder_go_missing_at_its_rate() {
        let config = SimConfig {
            occlusion_miss_prob: 1.0,
            ..SimConfig::default()
        };
        let mut sim = SimPanda::new(config.clone()).expect("valid");
        let tip = sim.keypoints_in_world()[8];
        let eye = config.camera.center_in_world();
        // A 10 cm cube halfway along the camera's sight line to the tip.
        let mid = eye + (tip - eye) * 0.5;
        let corners: Vec<Point3<f64>> = (0..8)
            .map(|i| {
                let s = |b: usize| if i & b == 0 { -0.05 } else { 0.05 };
                mid + Vector3::new(s(1), s(2), s(4))
            })
            .collect();
        let cube = crate::panda::judge::Body::from_points("cube", &corners).expect("a solid");
        assert!(sim.capture().expect("capture").keypoints_px[8].is_some());
        sim.set_occluders(vec![cube.clone()]);
        let seen = sim.capture().expect("capture").keypoints_px;
        assert!(seen[8].is_none(), "the tip is behind the cube: {seen:?}");
        assert!(seen[..8].iter().all(Option::is_some), "{seen:?}");
        // A detector that guesses through occluders (rate 0) still sees it.
        let mut guessing = SimPanda::new(SimConfig {
            occlusion_miss_prob: 0.0,
            ..config.clone()
        })
        .expect("valid");
        guessing.set_occluders(vec![cube.clone()]);
        assert!(guessing.capture().expect("capture").keypoints_px[8].is_some());
        // Behind the tip, the cube hides nothing.
        let behind = tip + (tip - eye) * 0.2;
        let far: Vec<Point3<f64>> = corners.iter().map(|c| c + (behind - mid)).collect();
        sim.set_occluders(vec![
            crate::panda::judge::Body::from_points("far cube", &far).expect("a solid"),
        ]);
        assert!(sim.capture().expect("capture").keypoints_px[8].is_some());
        let paper = SimProfile::Paper.apply(SimConfig::default());
        assert!((paper.occlusion_miss_prob - 0.78).abs() < 1e-12);
        assert_eq!(paper.exposure_secs, 0.015);
        assert_eq!(SimProfile::Limits.apply(paper.clone()).exposure_secs, 0.0);
        assert_eq!(SimProfile::Ideal.apply(paper).occlusion_miss_prob, 0.0);
    }

    #[test]
    fn velocity_integrates_and_other_joints_stay() {
        let mut sim = SimPanda::new(SimConfig {
            dynamics: Dynamics::Ideal,
            ..SimConfig::default()
        })
        .expect("valid");
        let before = sim.ground_truth();
        for _ in 0..5 {
            sim.command_velocity(&[0.1, -0.2, 0.3], 0.1)
                .expect("within limits");
        }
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
    fn the_trail_keeps_every_tick_once_asked() {
        let mut sim = SimPanda::new(SimConfig {
            dynamics: Dynamics::Ideal,
            ..SimConfig::default()
        })
        .expect("valid");
        sim.command_velocity(&[0.1, 0.0, 0.0], 0.1).expect("ok");
        assert!(sim.trail().is_empty(), "off by default");
        sim.record_trail();
        let start = sim.ground_truth().q_rad;
        sim.command_velocity(&[0.1, 0.0, 0.0], 0.1).expect("ok");
        let trail = sim.trail();
        // The pose it started from, then one a millisecond.
        assert_eq!(trail.len(), 101);
        assert_eq!(trail[0], start);
        assert_eq!(trail[100], sim.ground_truth().q_rad);
        assert!((trail[50][1] - start[1] - 0.005).abs() < 1e-9);
    }

    #[test]
    fn franka_dynamics_follow_a_step_within_the_acceleration_limit() {
        let mut sim = SimPanda::new(SimConfig::default()).expect("valid");
        // Panda joint 2 accelerates at most 7.5 rad/s^2: 0.6 rad/s takes
        // at least 80 ms, and it moves less than the ideal 0.06 rad in 100 ms.
        sim.command_velocity(&[0.6, 0.0, 0.0], 0.05)
            .expect("within limits");
        assert!(sim.ground_truth().moving_qdot_rad_s[0] < 0.6 * 0.7);
        sim.command_velocity(&[0.6, 0.0, 0.0], 0.05)
            .expect("within limits");
        let gt = sim.ground_truth();
        let moved = gt.moving_q_rad[0] - (-0.3);
        assert!(moved > 0.0 && moved < 0.06 - 0.01, "moved {moved} rad");
        sim.command_velocity(&[0.6, 0.0, 0.0], 0.1)
            .expect("within limits");
        assert!((sim.ground_truth().moving_qdot_rad_s[0] - 0.6).abs() < 1e-6);
    }

    #[test]
    fn the_watchdog_stops_an_arm_whose_controller_went_quiet() {
        let mut sim = SimPanda::new(SimConfig::default()).expect("valid");
        sim.command_velocity(&[0.0, 0.5, 0.0], 0.1)
            .expect("within limits");
        // No fresh target for a whole second.
        sim.advance(1.0).expect("valid duration");
        let gt = sim.ground_truth();
        assert_eq!(gt.watchdog_trips, 1);
        assert!(gt.moving_qdot_rad_s.iter().all(|v| *v == 0.0), "{gt:?}");
    }

    #[test]
    fn stop_ends_at_rest() {
        let mut sim = SimPanda::new(SimConfig::default()).expect("valid");
        sim.command_velocity(&[0.3, -0.5, 0.8], 0.1)
            .expect("within limits");
        assert!(
            sim.ground_truth()
                .moving_qdot_rad_s
                .iter()
                .any(|v| *v != 0.0)
        );
        sim.stop().expect("stops");
        assert!(
            sim.ground_truth()
                .moving_qdot_rad_s
                .iter()
                .all(|v| *v == 0.0)
        );
    }

    #[test]
    fn over_limit_and_nan_commands_are_refused() {
        let mut sim = SimPanda::new(SimConfig::default()).expect("valid");
        let before = sim.ground_truth();
        assert!(sim.command_velocity(&[3.0, 0.0, 0.0], 0.1).is_err());
        assert!(sim.command_velocity(&[f64::NAN, 0.0, 0.0], 0.1).is_err());
        assert!(sim.command_velocity(&[0.0, 0.0], 0.1).is_err());
        sim.advance(0.2).expect("valid duration");
        assert_eq!(
            sim.ground_truth().q_rad,
            before.q_rad,
            "a refused command must not move the arm"
        );
    }

    #[test]
    fn joint_limits_clamp_and_are_reported() {
        let mut sim = SimPanda::new(SimConfig::default()).expect("valid");
        for _ in 0..20 {
            sim.command_velocity(&[0.0, 2.0, 0.0], 0.1)
                .expect("within velocity limits");
        }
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

    /// The `paper` profile's velocity lag is what the config says: after a
    /// step target, the lagged response trails the rate limiter's output
    /// by exactly `lag_secs` times the final speed (the area between two
    /// first-order responses), and its limits are Franka's.
    #[test]
    fn the_paper_profile_lags_by_its_time_constant() {
        let run = |profile: SimProfile| {
            let cfg = profile.apply(SimConfig::default());
            let mut sim = SimPanda::new(cfg).expect("valid");
            let mut v = Vec::new();
            for _ in 0..800 {
                // Fresh every tick, so the watchdog stays quiet.
                sim.set_velocity_target(&[0.3, 0.0, 0.0]).expect("ok");
                sim.advance(0.001).expect("ok");
                v.push(sim.ground_truth().moving_qdot_rad_s[0]);
            }
            (v, sim)
        };
        let (limited, _) = run(SimProfile::Limits);
        let (lagged, sim) = run(SimProfile::Paper);
        assert_eq!(sim.config().lag_secs, 0.02);
        assert_eq!(sim.limits(), kinematics::franka_limits(&[1, 3, 5]));
        let area: f64 = limited
            .iter()
            .zip(&lagged)
            .map(|(a, b)| (a - b) * 0.001)
            .sum();
        let want = 0.02 * 0.3;
        assert!((area - want).abs() < 0.03 * want, "area {area} vs {want}");
        assert!((lagged[799] - 0.3).abs() < 1e-3, "{}", lagged[799]);
        // The lag never speeds the arm past the limiter.
        assert!(lagged.iter().zip(&limited).all(|(b, a)| *b <= *a + 1e-12));
    }

    /// Commands `qdot` for `steps` periods of 10 ms; the true time and
    /// joint angles after each.
    fn drive(sim: &mut SimPanda, qdot: [f64; 3], steps: usize) -> Vec<(f64, [f64; N_JOINTS])> {
        (0..steps)
            .map(|_| {
                sim.command_velocity(&qdot, 0.01).expect("ok");
                (sim.ground_truth().t_secs, sim.ground_truth().q_rad)
            })
            .collect()
    }

    /// The joint angles recorded at time `t`.
    fn pose_at(poses: &[(f64, [f64; N_JOINTS])], t: f64) -> Option<&[f64; N_JOINTS]> {
        poses
            .iter()
            .find(|(at, _)| (at - t).abs() < 1e-6)
            .map(|(_, q)| q)
    }

    /// A frame shows the arm as it was `latency_secs` earlier, with that
    /// time stamp.
    #[test]
    fn frames_arrive_late_by_the_latency() {
        let cfg = SimConfig {
            latency_secs: 0.05,
            dynamics: Dynamics::Ideal,
            ..SimConfig::default()
        };
        let mut sim = SimPanda::new(cfg).expect("valid");
        let poses = drive(&mut sim, [0.5, 0.0, 0.0], 30);
        let obs = sim.capture().expect("capture");
        let now = sim.ground_truth().t_secs;
        assert!((obs.t_secs - (now - 0.05)).abs() < 1e-9, "{}", obs.t_secs);
        let then = pose_at(&poses, now - 0.05).expect("a pose 50 ms ago");
        let want = sim.project_keypoints(then);
        assert_eq!(obs.keypoints_px, want);
        assert_ne!(
            obs.keypoints_px,
            sim.project_keypoints(&sim.ground_truth().q_rad)
        );
    }

    /// With an exposure, a frame shows the keypoints averaged over it
    /// (where the arm was in its middle, for a steady motion) and carries
    /// the middle's time; without one, the pose of the instant.
    #[test]
    fn an_exposure_averages_the_keypoints_over_it() {
        let moving = |exposure_secs: f64| {
            let mut sim = SimPanda::new(SimConfig {
                exposure_secs,
                dynamics: Dynamics::Ideal,
                ..SimConfig::default()
            })
            .expect("valid");
            let poses = drive(&mut sim, [0.5, -0.4, 0.3], 30);
            (sim, poses)
        };
        let (mut sim, poses) = moving(0.04);
        let obs = sim.capture().expect("capture");
        let now = sim.ground_truth().t_secs;
        assert!((obs.t_secs - (now - 0.02)).abs() < 1e-9, "{}", obs.t_secs);
        let middle = pose_at(&poses, now - 0.02).expect("the pose 20 ms ago");
        let want = sim.project_keypoints(middle);
        let worst = obs
            .keypoints_px
            .iter()
            .zip(&want)
            .map(|(a, b)| {
                let (a, b) = (a.expect("seen"), b.expect("seen"));
                (a[0] - b[0]).hypot(a[1] - b[1])
            })
            .fold(0.0, f64::max);
        // Nearly linear over 40 ms: the mean is the middle, within a pixel.
        assert!(worst < 1.0, "{worst} px from the middle's pose");
        let now_px = sim.project_keypoints(&sim.ground_truth().q_rad);
        assert_ne!(obs.keypoints_px, now_px, "the smear is not the last pose");
        // No exposure: the instant.
        let (mut sharp, _) = moving(0.0);
        let obs = sharp.capture().expect("capture");
        assert_eq!(
            obs.keypoints_px,
            sharp.project_keypoints(&sharp.ground_truth().q_rad)
        );
        assert!(
            SimPanda::new(SimConfig {
                exposure_secs: 0.5,
                ..SimConfig::default()
            })
            .is_err(),
            "an exposure over 0.1 s is refused"
        );
    }

    /// The joints that are not commanded creep at their drawn rates; the
    /// commanded ones are not affected; the same seed draws the same.
    #[test]
    fn uncommanded_joints_drift() {
        let cfg = SimConfig {
            drift_rad_s: 0.002,
            seed: 4,
            ..SimConfig::default()
        };
        let mut sim = SimPanda::new(cfg.clone()).expect("valid");
        let start = sim.ground_truth().q_rad;
        for _ in 0..100 {
            sim.command_velocity(&[0.0, 0.0, 0.0], 0.1).expect("ok");
        }
        let end = sim.ground_truth().q_rad;
        let moved: Vec<f64> = (0..N_JOINTS).map(|j| end[j] - start[j]).collect();
        for j in [1, 3, 5] {
            assert!(
                moved[j].abs() < 1e-12,
                "commanded joint {j} moved {}",
                moved[j]
            );
        }
        let creep: f64 = [0, 2, 4, 6].iter().map(|&j| moved[j].abs()).sum::<f64>() / 4.0;
        assert!(
            creep > 0.002 && creep < 0.06,
            "mean creep {creep} rad over 10 s"
        );
        assert_eq!(SimPanda::new(cfg).expect("valid").drift, sim.drift);
    }

    /// Stray and swapped keypoints come at about their configured rates.
    #[test]
    fn strays_and_swaps_come_at_their_rates() {
        let cfg = SimConfig {
            outlier_prob: 0.05,
            swap_prob: 0.05,
            seed: 9,
            ..SimConfig::default()
        };
        let mut sim = SimPanda::new(cfg).expect("valid");
        let clean = sim.project_keypoints(&sim.ground_truth().q_rad);
        let (mut far, mut total) = (0, 0);
        for _ in 0..400 {
            let obs = sim.capture().expect("capture");
            for (o, c) in obs.keypoints_px.iter().zip(&clean) {
                let (Some(o), Some(c)) = (o, c) else { continue };
                total += 1;
                if (o[0] - c[0]).hypot(o[1] - c[1]) > 10.0 {
                    far += 1;
                }
            }
        }
        // A swap moves two keypoints, a stray one: about 0.05 + 2 * 0.05 * 8 / 9.
        let rate = f64::from(far) / f64::from(total);
        assert!(
            rate > 0.08 && rate < 0.2,
            "{far} of {total} keypoints far off"
        );
        let bad = SimConfig {
            swap_prob: 1.5,
            ..SimConfig::default()
        };
        assert!(SimPanda::new(bad).is_err());
    }
}
