//! [`SoftArm`]: the simulated soft arm in MuJoCo, as a velocity-commanded
//! robot and a marker camera, with its ground truth apart.

use std::sync::Arc;

use mujoco_rs::prelude::{MjData, MjModel, MjtObj};
use nalgebra::{Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use kspace_types::{
    CameraModel, DeviceError, Intrinsics, JointLimits, KeypointCamera, Observation, StreamConfig,
    VelocityRobot, VelocityStream,
};

use super::SoftArmError;
use super::judge::{SoftArmJudge, TubeWatch};
use super::model::{SoftArmConfig, drive_names, marker_site, mjcf, segment_body};

/// The simulated soft arm's set-up: the arm, the camera that watches its
/// markers, the commands' limits and the noise. Every random choice draws
/// from `seed`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SoftArmSimConfig {
    /// The arm.
    pub arm: SoftArmConfig,
    /// The camera, looking at the arm's plane.
    pub camera: CameraModel,
    /// Standard deviation of Gaussian pixel noise on each marker
    /// coordinate.
    pub noise_px: f64,
    /// Each actuator input's range: a tendon displacement in
    /// `-range_m..=range_m`, m (positive bends the section towards +x).
    pub range_m: f64,
    /// Largest rate of each input, m/s.
    pub velocity_m_s: f64,
    /// Largest acceleration of each input, m/s^2.
    pub acceleration_m_s2: f64,
    /// Largest jerk of each input, m/s^3.
    pub jerk_m_s3: f64,
    /// With no fresh target for this long, the inputs decelerate to rest,
    /// seconds.
    pub watchdog_secs: f64,
    /// Seed of the pixel noise.
    pub seed: u64,
}

impl Default for SoftArmSimConfig {
    fn default() -> Self {
        Self {
            arm: SoftArmConfig::default(),
            camera: default_camera(),
            noise_px: 0.0,
            range_m: 0.03,
            velocity_m_s: 0.01,
            acceleration_m_s2: 0.1,
            jerk_m_s3: 5.0,
            watchdog_secs: 0.1,
            seed: 0,
        }
    }
}

/// A RealSense-like 640x480 camera 1.1 m in front of the arm's plane,
/// looking at its middle.
pub fn default_camera() -> CameraModel {
    CameraModel::look_at(
        Intrinsics::realsense_d435i_640x480(),
        Point3::new(0.0, -1.1, 0.72),
        Point3::new(0.0, 0.0, 0.72),
        Vector3::z(),
    )
    .expect("a valid camera pose")
}

/// What the simulator knows and the planner and servo never see.
#[derive(Debug, Clone, PartialEq)]
pub struct SoftArmTruth {
    /// Simulated time, s.
    pub t_secs: f64,
    /// The actuator inputs as commanded (the tendon displacements), m.
    pub inputs_m: Vec<f64>,
    /// Every hinge's bend, rad (the arm's true shape).
    pub hinges_rad: Vec<f64>,
    /// The markers' positions in the world, m.
    pub markers_m: Vec<[f64; 3]>,
    /// The tube's axis: the mount, each hinge and the tip, m.
    pub axis_m: Vec<[f64; 3]>,
    /// Each tendon's pull, N (section by section: the -x tendon, then the
    /// +x one).
    pub tensions_n: Vec<f64>,
}

/// The tube's radius at the start of each piece of its axis: the mount to
/// the first hinge (half a segment), hinge to hinge, the last hinge to the
/// tip.
fn tube_radii(arm: &SoftArmConfig) -> Vec<f64> {
    let n = arm.n_segments();
    let start = |i: usize| {
        if i == 0 {
            0.0
        } else {
            (i as f64 - 0.5) / n as f64
        }
    };
    (0..=n).map(|i| arm.radius_at(start(i))).collect()
}

/// Longest [`VelocityRobot::stop`] waits for the inputs to come to rest.
const STOP_TIMEOUT_SECS: f64 = 5.0;

/// The simulated soft arm: a [`VelocityRobot`] whose joints are its
/// actuator inputs (one tendon displacement per section) and a
/// [`KeypointCamera`] that sees its markers. It has no joint read-out.
pub struct SoftArm {
    config: SoftArmSimConfig,
    data: MjData<Box<MjModel>>,
    stream: VelocityStream,
    inputs_m: Vec<f64>,
    /// Where each section's spool engages its tendons: within half the
    /// backlash of the input, m.
    engaged_m: Vec<f64>,
    /// Each section's two tendon lengths with the arm straight, m.
    rest_lengths_m: Vec<[f64; 2]>,
    drives: Vec<[usize; 2]>,
    markers: Vec<usize>,
    /// The mount's body, then each segment's.
    mount: usize,
    bodies: Vec<usize>,
    /// Simulated time not yet stepped (less than a step), s.
    pending_secs: f64,
    /// The external load at the tip, N.
    tip_load_n: [f64; 3],
    /// The judge checking every physics step, and what it saw.
    watch: Option<(Arc<SoftArmJudge>, TubeWatch)>,
    /// The tube's radius at the start of each piece of its axis, m.
    tube_radii_m: Vec<f64>,
    rng: ChaCha8Rng,
}

impl std::fmt::Debug for SoftArm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SoftArm")
            .field("config", &self.config)
            .field("t_secs", &self.data.time())
            .field("inputs_m", &self.inputs_m)
            .finish_non_exhaustive()
    }
}

impl SoftArm {
    /// The arm hanging straight at rest, inputs zero.
    ///
    /// # Errors
    /// [`SoftArmError::InvalidConfig`] for a value out of range;
    /// [`SoftArmError::Model`] when MuJoCo refuses the model.
    pub fn new(config: SoftArmSimConfig) -> Result<Self, SoftArmError> {
        config.arm.validate()?;
        let bad = |m: String| SoftArmError::InvalidConfig(m);
        for (name, v) in [
            ("range_m", config.range_m),
            ("velocity_m_s", config.velocity_m_s),
            ("acceleration_m_s2", config.acceleration_m_s2),
            ("jerk_m_s3", config.jerk_m_s3),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(format!("{name} = {v} must be finite and positive")));
            }
        }
        if !(config.noise_px.is_finite() && config.noise_px >= 0.0) {
            return Err(bad(format!(
                "noise_px = {} must be finite and not negative",
                config.noise_px
            )));
        }
        let n = config.arm.sections;
        let limits = JointLimits::new(
            vec![config.velocity_m_s; n],
            vec![config.acceleration_m_s2; n],
            vec![config.jerk_m_s3; n],
        )?;
        let stream = VelocityStream::new(
            limits,
            StreamConfig {
                tick_secs: config.arm.timestep_secs,
                watchdog_secs: config.watchdog_secs,
            },
        )?;
        let model = MjModel::from_xml_string(&mjcf(&config.arm))
            .map_err(|e| SoftArmError::Model(format!("{e:?}")))?;
        let id = |kind: MjtObj, name: &str| {
            model
                .name_to_id(kind, name)
                .ok_or_else(|| SoftArmError::Model(format!("the model lacks {name}")))
        };
        let markers = (0..config.arm.n_markers())
            .map(|k| id(MjtObj::mjOBJ_SITE, &marker_site(k)))
            .collect::<Result<Vec<_>, _>>()?;
        let mount = id(MjtObj::mjOBJ_BODY, "mount")?;
        let bodies = (0..config.arm.n_segments())
            .map(|i| id(MjtObj::mjOBJ_BODY, &segment_body(i)))
            .collect::<Result<Vec<_>, _>>()?;
        let drives = if config.arm.actuated {
            (0..n)
                .map(|s| {
                    let [a, b] = drive_names(s);
                    Ok([
                        id(MjtObj::mjOBJ_ACTUATOR, &a)?,
                        id(MjtObj::mjOBJ_ACTUATOR, &b)?,
                    ])
                })
                .collect::<Result<Vec<_>, SoftArmError>>()?
        } else {
            Vec::new()
        };
        let mut data = MjData::new(Box::new(model));
        data.forward();
        let rest_lengths_m = drives
            .iter()
            .map(|&[a, b]| [data.actuator_length()[a], data.actuator_length()[b]])
            .collect();
        let rng = ChaCha8Rng::seed_from_u64(config.seed);
        let tube_radii_m = tube_radii(&config.arm);
        let mut arm = Self {
            data,
            stream,
            inputs_m: vec![0.0; n],
            engaged_m: vec![0.0; n],
            rest_lengths_m,
            drives,
            markers,
            mount,
            bodies,
            pending_secs: 0.0,
            tip_load_n: [0.0; 3],
            watch: None,
            tube_radii_m,
            rng,
            config,
        };
        arm.set_drive_targets();
        Ok(arm)
    }

    /// The set-up.
    pub fn config(&self) -> &SoftArmSimConfig {
        &self.config
    }

    /// Simulated time, s.
    pub fn time_secs(&self) -> f64 {
        self.data.time()
    }

    /// Sets the inputs to `inputs_m` at once (a placement, not a motion:
    /// for a collection's start) and lets the arm settle for
    /// `settle_secs` with the inputs held.
    ///
    /// # Errors
    /// [`DeviceError::CommandRefused`] for a wrong count, a non-finite
    /// value or one outside the range, or a negative settling time.
    pub fn place(&mut self, inputs_m: &[f64], settle_secs: f64) -> Result<(), DeviceError> {
        let n = self.config.arm.sections;
        if inputs_m.len() != n {
            return Err(DeviceError::CommandRefused(format!(
                "{} inputs for {n} sections",
                inputs_m.len()
            )));
        }
        let r = self.config.range_m;
        if let Some(v) = inputs_m.iter().find(|v| !(v.is_finite() && v.abs() <= r)) {
            return Err(DeviceError::CommandRefused(format!(
                "input {v} m lies outside -{r}..={r} m"
            )));
        }
        kspace_types::safety::check_duration(settle_secs)?;
        self.stream.reset_to_rest();
        self.inputs_m.copy_from_slice(inputs_m);
        self.engaged_m.copy_from_slice(inputs_m);
        self.set_drive_targets();
        self.advance(settle_secs)
    }

    /// An external load at the tip, N, in the world frame (a validation
    /// load or a disturbance); it stays until changed.
    ///
    /// # Errors
    /// [`DeviceError::CommandRefused`] for a non-finite load.
    pub fn set_tip_load(&mut self, load_n: [f64; 3]) -> Result<(), DeviceError> {
        if load_n.iter().any(|v| !v.is_finite()) {
            return Err(DeviceError::CommandRefused(format!(
                "tip load {load_n:?} must be finite"
            )));
        }
        self.tip_load_n = load_n;
        Ok(())
    }

    /// Judges the tube's true shape with `judge` from now on: the present
    /// configuration, then every physics step's (benchmarks and scoring
    /// alone). What it saw so far is dropped.
    pub fn watch(&mut self, judge: Arc<SoftArmJudge>) {
        self.data.kinematics();
        let mut seen = TubeWatch::new();
        seen.record(
            self.data.time(),
            judge.clearance(&self.axis(), &self.tube_radii_m),
        );
        self.watch = Some((judge, seen));
    }

    /// The actuator inputs now, m (ground truth, as
    /// [`SoftArmTruth::inputs_m`]: for benchmarks and scoring alone).
    pub fn inputs_m(&self) -> &[f64] {
        &self.inputs_m
    }

    /// What the judge set by [`Self::watch`] has seen, if one is set.
    pub fn watched(&self) -> Option<&TubeWatch> {
        self.watch.as_ref().map(|(_, seen)| seen)
    }

    /// The tube's radius at the start of each piece of
    /// [`SoftArmTruth::axis_m`], m (the larger end of a tapered piece).
    pub fn tube_radii_m(&self) -> &[f64] {
        &self.tube_radii_m
    }

    /// The tube's axis from the last kinematics: the mount, each hinge
    /// and the tip.
    fn axis(&self) -> Vec<[f64; 3]> {
        let mut axis_m = vec![self.data.xpos()[self.mount]];
        axis_m.extend(self.bodies.iter().map(|&b| self.data.xpos()[b]));
        axis_m.push(self.data.site_xpos()[*self.markers.last().unwrap_or(&0)]);
        axis_m
    }

    /// The ground truth: for benchmarks and scoring alone.
    pub fn ground_truth(&mut self) -> SoftArmTruth {
        self.data.kinematics();
        let site = |k: usize| self.data.site_xpos()[k];
        let markers_m = self.markers.iter().map(|&k| site(k)).collect();
        let axis_m = self.axis();
        let tensions_n = self
            .drives
            .iter()
            .flat_map(|&[a, b]| [a, b])
            .map(|d| -self.data.actuator_force()[d])
            .collect();
        SoftArmTruth {
            t_secs: self.data.time(),
            inputs_m: self.inputs_m.clone(),
            hinges_rad: self.data.qpos().to_vec(),
            markers_m,
            axis_m,
            tensions_n,
        }
    }

    /// The drives' targets from the inputs: the spool follows the input
    /// through its play (a backlash), and a positive engagement shortens
    /// the +x tendon and lengthens the -x one, both less the pretension.
    fn set_drive_targets(&mut self) {
        let pre = self.config.arm.pretension_m;
        let half_play = self.config.arm.tendon_backlash_m / 2.0;
        for (e, &a) in self.engaged_m.iter_mut().zip(&self.inputs_m) {
            *e = e.clamp(a - half_play, a + half_play);
        }
        for (s, &[minus, plus]) in self.drives.iter().enumerate() {
            let [l_minus, l_plus] = self.rest_lengths_m[s];
            let a = self.engaged_m[s];
            let ctrl = self.data.ctrl_mut();
            ctrl[minus] = l_minus - pre + a;
            ctrl[plus] = l_plus - pre - a;
        }
    }

    /// One physics step, with the inputs moved by the stream's velocity.
    fn tick(&mut self) {
        let h = self.config.arm.timestep_secs;
        let r = self.config.range_m;
        let v = self.stream.tick(h).to_vec();
        for (a, v) in self.inputs_m.iter_mut().zip(v) {
            *a = (*a + v * h).clamp(-r, r);
        }
        self.set_drive_targets();
        self.apply_tip_load();
        self.data.step();
        // The step computed its positions before integrating: the judge
        // sees each step's configuration (the last one at the next step,
        // or at `watch`'s next call).
        if self.watch.is_some() {
            let (axis, t) = (self.axis(), self.data.time());
            if let Some((judge, seen)) = &mut self.watch {
                seen.record(t, judge.clearance(&axis, &self.tube_radii_m));
            }
        }
    }

    /// The tip load as a force at the last segment's centre of mass and
    /// the torque that moves it to the tip.
    fn apply_tip_load(&mut self) {
        let Some(&last) = self.bodies.last() else {
            return;
        };
        let tip = self.data.site_xpos()[*self.markers.last().unwrap_or(&0)];
        let com = self.data.xipos()[last];
        let f = Vector3::from(self.tip_load_n);
        let lever = Vector3::new(tip[0] - com[0], tip[1] - com[1], tip[2] - com[2]);
        let torque = lever.cross(&f);
        self.data.xfrc_applied_mut()[last] = [f.x, f.y, f.z, torque.x, torque.y, torque.z];
    }

    /// A draw from the standard normal distribution.
    fn gaussian(&mut self) -> f64 {
        crate::noise::standard_normal(&mut self.rng)
    }
}

impl VelocityRobot for SoftArm {
    fn n_joints(&self) -> usize {
        self.config.arm.sections
    }

    fn limits(&self) -> JointLimits {
        self.stream.limits().clone()
    }

    fn set_velocity_target(&mut self, qdot: &[f64]) -> Result<(), DeviceError> {
        self.stream.set_target(qdot)
    }

    fn advance(&mut self, duration_secs: f64) -> Result<(), DeviceError> {
        kspace_types::safety::check_duration(duration_secs)?;
        let h = self.config.arm.timestep_secs;
        self.pending_secs += duration_secs;
        while self.pending_secs >= h - 1e-12 {
            self.tick();
            self.pending_secs -= h;
        }
        Ok(())
    }

    /// Brings the inputs to rest within their limits (the tube itself may
    /// still sway: it has no brake).
    fn stop(&mut self) -> Result<(), DeviceError> {
        self.stream.request_stop();
        let h = self.config.arm.timestep_secs;
        let mut waited = 0.0;
        while !self.stream.at_rest() {
            if waited > STOP_TIMEOUT_SECS {
                return Err(DeviceError::Fault(format!(
                    "the soft arm's inputs did not come to rest within {STOP_TIMEOUT_SECS} s"
                )));
            }
            self.tick();
            waited += h;
        }
        Ok(())
    }
}

impl KeypointCamera for SoftArm {
    fn n_keypoints(&self) -> usize {
        self.markers.len()
    }

    fn image_size_px(&self) -> [u32; 2] {
        let i = self.config.camera.intrinsics();
        [i.width, i.height]
    }

    /// The markers now, projected, with the configured noise; a marker
    /// outside the image or behind the camera is missing.
    fn capture(&mut self) -> Result<Observation, DeviceError> {
        self.data.kinematics();
        let points: Vec<[f64; 3]> = self
            .markers
            .iter()
            .map(|&k| self.data.site_xpos()[k])
            .collect();
        let mut keypoints_px = Vec::with_capacity(points.len());
        for p in points {
            let seen = self
                .config
                .camera
                .project(&Point3::new(p[0], p[1], p[2]))
                .filter(|px| self.config.camera.in_image(*px));
            keypoints_px.push(match seen {
                Some([x, y]) if self.config.noise_px > 0.0 => {
                    let (nx, ny) = (self.gaussian(), self.gaussian());
                    Some([x + self.config.noise_px * nx, y + self.config.noise_px * ny])
                }
                other => other,
            });
        }
        Ok(Observation {
            t_secs: self.data.time(),
            keypoints_px,
        })
    }
}
