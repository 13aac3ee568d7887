//! Data collection by the paper's eq. 1: each moving joint sweeps its range
//! back and forth at `v_j = min(M_j / (res_j * dt), v_max)`, all joints at
//! once, so the slow joints step through their ranges while the fast ones
//! sweep theirs (a nested, systematic sweep of the joint box).
//!
//! Collection drives any robot and camera behind the `kspace-types`
//! traits. The joints turn around at the ends of their sweep ranges by the
//! robot's joint read-out when it has one ([`collect_with_readout`]; the
//! paper collects on the real arm and may read its encoders there), or by
//! dead reckoning of the commanded motion from a known start
//! ([`collect`]).

use serde::{Deserialize, Serialize};

use kspace_types::{
    CameraModel, DeviceError, ImageState, JointReadout, JointVector, KeypointCamera, KeypointSpec,
    Observation, StopGuard, VelocityRobot,
};

use crate::{Dataset, DatasetError, DatasetMeta, DatasetSource, Frame};

/// How to collect a dataset: the sweep, the camera rate and the filters.
/// Nothing in it names a robot; the sweep ranges are the robot's own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CollectConfig {
    /// Sweep range `[lo, hi]` of each moving joint, rad (M_j = hi - lo).
    pub sweep_ranges_rad: Vec<[f64; 2]>,
    /// Steps `res_j` to cross each joint's range.
    pub res: Vec<u32>,
    /// Time per step `dt`, seconds.
    pub step_secs: f64,
    /// Velocity cap `v_max`, rad/s.
    pub v_max_rad_s: f64,
    /// Camera frame rate, Hz.
    pub frame_hz: f64,
    /// Number of frames to record.
    pub n_frames: usize,
    /// A frame is dropped when a keypoint lies closer than this to the
    /// image border, pixels (so servoing near a node keeps it in view).
    pub border_px: f64,
    /// A frame is dropped when any keypoint from `table_from_keypoint` on
    /// lies below this image row (the table), pixels.
    pub table_row_px: f64,
    /// First keypoint (0-based) the table line applies to.
    pub table_from_keypoint: usize,
    /// Every `subsample`-th kept frame becomes a roadmap node.
    pub subsample: usize,
}

impl CollectConfig {
    /// The authors' settings (15 Hz, `res` 20,000 / 1,000 / 50 for three
    /// joints, `v_max` 1 rad/s, table at row 390, every 10th kept frame a
    /// node, 40,000 frames) over the given sweep ranges.
    pub fn paper(sweep_ranges_rad: Vec<[f64; 2]>) -> Self {
        let n = sweep_ranges_rad.len();
        let res = [20_000, 1_000, 50];
        Self {
            res: (0..n).map(|k| res[k.min(res.len() - 1)]).collect(),
            sweep_ranges_rad,
            step_secs: 1.0 / 15.0,
            v_max_rad_s: 1.0,
            frame_hz: 15.0,
            n_frames: 40_000,
            border_px: 10.0,
            table_row_px: 390.0,
            table_from_keypoint: 2,
            subsample: 10,
        }
    }

    /// A small configuration for tests and quick looks: the same sweep,
    /// fewer steps and frames (about 3,000 frames).
    pub fn small(sweep_ranges_rad: Vec<[f64; 2]>) -> Self {
        let n = sweep_ranges_rad.len();
        let res = [1_500, 150, 15];
        Self {
            res: (0..n).map(|k| res[k.min(res.len() - 1)]).collect(),
            n_frames: 3_000,
            subsample: 5,
            ..Self::paper(sweep_ranges_rad)
        }
    }

    /// Eq. 1: the sweep speed of each moving joint, rad/s.
    pub fn sweep_velocities_rad_s(&self) -> Vec<f64> {
        self.sweep_ranges_rad
            .iter()
            .zip(&self.res)
            .map(|(r, &res)| {
                ((r[1] - r[0]) / (f64::from(res) * self.step_secs)).min(self.v_max_rad_s)
            })
            .collect()
    }

    /// Checks the configuration against a rig of `n_joints` commanded
    /// joints with these velocity limits and `n_keypoints` keypoints.
    ///
    /// # Errors
    /// [`DatasetError::Config`] naming the bad field.
    pub fn validate(
        &self,
        n_joints: usize,
        velocity_limits_rad_s: &[f64],
        n_keypoints: usize,
    ) -> Result<(), DatasetError> {
        let bad = |m: String| Err(DatasetError::Config(m));
        if self.sweep_ranges_rad.len() != n_joints || self.res.len() != n_joints {
            return bad(format!(
                "the robot commands {} joints but the sweep has {} ranges and {} res values",
                n_joints,
                self.sweep_ranges_rad.len(),
                self.res.len()
            ));
        }
        for (k, r) in self.sweep_ranges_rad.iter().enumerate() {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] < r[1]) {
                return bad(format!(
                    "sweep range {r:?} of moving joint {k} must be finite and increasing"
                ));
            }
        }
        if let Some(k) = self.res.iter().position(|&r| r == 0) {
            return bad(format!("res of moving joint {k} is 0"));
        }
        for (name, v) in [
            ("step_secs", self.step_secs),
            ("v_max_rad_s", self.v_max_rad_s),
            ("frame_hz", self.frame_hz),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} = {v} must be positive"));
            }
        }
        let vmax_joint = velocity_limits_rad_s
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        if self.v_max_rad_s > vmax_joint {
            return bad(format!(
                "v_max {} rad/s exceeds the robot's limit {vmax_joint} rad/s",
                self.v_max_rad_s
            ));
        }
        if self.n_frames < 2 {
            return bad(format!("n_frames = {} must be at least 2", self.n_frames));
        }
        if !(self.border_px.is_finite() && self.border_px >= 0.0) {
            return bad(format!(
                "border_px = {} must be finite and >= 0",
                self.border_px
            ));
        }
        if self.subsample == 0 {
            return bad("subsample must be at least 1".into());
        }
        if self.table_from_keypoint > n_keypoints {
            return bad(format!(
                "table_from_keypoint {} is past the {n_keypoints} keypoints",
                self.table_from_keypoint
            ));
        }
        Ok(())
    }
}

/// What the caller knows about the rig, kept in the dataset's provenance.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RigRecord {
    /// A description of the robot and camera (free text; the simulator
    /// writes its configuration here as JSON).
    pub description: String,
    /// The calibrated camera, when known.
    pub camera: Option<CameraModel>,
    /// The tracked points, when known (empty, or one per keypoint).
    pub keypoints: Vec<KeypointSpec>,
}

/// How the joints' turnarounds were found during collection.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Turnarounds {
    /// From the robot's joint read-out (encoders).
    Readout,
    /// By dead reckoning of the commanded motion from a known start.
    DeadReckoning,
}

fn inside(p: &[f64; 2], border_px: f64, image_size_px: [u32; 2]) -> bool {
    p[0] >= border_px
        && p[1] >= border_px
        && p[0] < f64::from(image_size_px[0]) - border_px
        && p[1] < f64::from(image_size_px[1]) - border_px
}

/// Why frames were dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DropCounts {
    /// A keypoint left the image (or its border margin) or went undetected.
    pub out_of_view: usize,
    /// A keypoint crossed the table line.
    pub below_table: usize,
}

/// Collects a dataset, turning the joints around by dead reckoning of the
/// commanded motion from `start_rad` (the commanded joints' angles where
/// the robot is now; no joint read-out needed). Frames carry no joint
/// angles. `progress(done, total)` is called now and then.
///
/// The robot is brought to rest on every exit path.
///
/// # Errors
/// [`DatasetError::Config`] for a bad configuration or a start outside
/// the sweep ranges, [`DatasetError::Robot`] if the robot or camera
/// fails, [`DatasetError::Invalid`] when no frame survives the filters.
pub fn collect<R: VelocityRobot + KeypointCamera + ?Sized>(
    rig: &mut R,
    start_rad: &[f64],
    config: &CollectConfig,
    record: &RigRecord,
    progress: impl FnMut(usize, usize),
) -> Result<(Dataset, DropCounts), DatasetError> {
    collect_impl(
        rig,
        Tracking::DeadReckoning(start_rad.to_vec()),
        config,
        record,
        progress,
    )
}

/// Collects a dataset, turning the joints around by the robot's joint
/// read-out, which every frame also records (benchmark ground truth for
/// the joint-space roadmap). The sweep starts wherever the robot is.
///
/// # Errors
/// As [`collect`].
pub fn collect_with_readout<R: VelocityRobot + KeypointCamera + JointReadout + ?Sized>(
    rig: &mut R,
    config: &CollectConfig,
    record: &RigRecord,
    progress: impl FnMut(usize, usize),
) -> Result<(Dataset, DropCounts), DatasetError> {
    collect_impl(
        rig,
        Tracking::Readout(&mut |r: &mut R| r.read_joints_rad()),
        config,
        record,
        progress,
    )
}

/// Where the commanded joints are during collection.
enum Tracking<'a, R: ?Sized> {
    /// The start plus the integral of the commands.
    DeadReckoning(Vec<f64>),
    /// The robot's joint read-out (all of the arm's joints).
    Readout(&'a mut dyn FnMut(&mut R) -> Result<Vec<f64>, DeviceError>),
}

fn robot_err(e: impl std::fmt::Display) -> DatasetError {
    DatasetError::Robot(e.to_string())
}

impl<R: VelocityRobot + KeypointCamera + ?Sized> Tracking<'_, R> {
    /// The commanded joints' angles after `commanded` (the integral of the
    /// commands so far), and the whole read-out when there is one.
    fn position(
        &mut self,
        rig: &mut R,
        joint_ids: &[usize],
        commanded: &[f64],
    ) -> Result<(Vec<f64>, Option<Vec<f64>>), DatasetError> {
        match self {
            Tracking::DeadReckoning(start) => Ok((
                start.iter().zip(commanded).map(|(s, c)| s + c).collect(),
                None,
            )),
            Tracking::Readout(read) => {
                let all = read(rig).map_err(robot_err)?;
                let moving = joint_ids
                    .iter()
                    .map(|&j| {
                        all.get(j).copied().ok_or_else(|| {
                            DatasetError::Robot(format!(
                                "the joint read-out has {} angles, joint {j} is commanded",
                                all.len()
                            ))
                        })
                    })
                    .collect::<Result<Vec<f64>, _>>()?;
                if let Some(v) = all.iter().find(|v| !v.is_finite()) {
                    return Err(DatasetError::Robot(format!("the joint read-out gave {v}")));
                }
                Ok((moving, Some(all)))
            }
        }
    }
}

/// Refuses a start that does not give each commanded joint one angle
/// inside its sweep range.
fn check_start(
    start: &[f64],
    config: &CollectConfig,
    joint_ids: &[usize],
) -> Result<(), DatasetError> {
    let n_joints = config.sweep_ranges_rad.len();
    if start.len() != n_joints {
        return Err(DatasetError::Config(format!(
            "{} start angles for {n_joints} commanded joints",
            start.len()
        )));
    }
    for (k, (q, r)) in start.iter().zip(&config.sweep_ranges_rad).enumerate() {
        if !(q.is_finite() && *q >= r[0] - 1e-9 && *q <= r[1] + 1e-9) {
            return Err(DatasetError::Config(format!(
                "moving joint {k} (arm joint {}) is at {q} rad, outside its sweep range {r:?}: move the robot into the range first",
                joint_ids.get(k).map_or(k + 1, |j| j + 1)
            )));
        }
    }
    Ok(())
}

/// The sweep's state between frames: each joint's direction.
struct Sweep<'c> {
    config: &'c CollectConfig,
    speeds: Vec<f64>,
    direction: Vec<f64>,
}

impl<'c> Sweep<'c> {
    fn new(config: &'c CollectConfig) -> Self {
        let speeds = config.sweep_velocities_rad_s();
        Self {
            config,
            direction: vec![1.0; speeds.len()],
            speeds,
        }
    }

    /// Eq. 1's velocities at `q`, each joint turned around before it
    /// would leave its sweep range in the next frame.
    fn velocities(&mut self, q: &[f64]) -> Vec<f64> {
        let frame_period = 1.0 / self.config.frame_hz;
        (0..self.speeds.len())
            .map(|k| {
                let next = q[k] + self.direction[k] * self.speeds[k] * frame_period;
                let r = self.config.sweep_ranges_rad[k];
                if next > r[1] || next < r[0] {
                    self.direction[k] = -self.direction[k];
                }
                self.direction[k] * self.speeds[k]
            })
            .collect()
    }
}

/// The observation's keypoints when every one is seen inside the image's
/// border and none past the table line from `table_from_keypoint` on;
/// `None` (and the reason counted in `drops`) otherwise.
fn kept(
    obs: &Observation,
    config: &CollectConfig,
    image_size_px: [u32; 2],
    drops: &mut DropCounts,
) -> Option<Vec<[f64; 2]>> {
    match obs
        .keypoints_px
        .iter()
        .copied()
        .collect::<Option<Vec<[f64; 2]>>>()
    {
        None => {
            drops.out_of_view += 1;
            None
        }
        Some(points)
            if points
                .iter()
                .any(|p| !inside(p, config.border_px, image_size_px)) =>
        {
            drops.out_of_view += 1;
            None
        }
        Some(points)
            if points[config.table_from_keypoint..]
                .iter()
                .any(|p| p[1] > config.table_row_px) =>
        {
            drops.below_table += 1;
            None
        }
        Some(points) => Some(points),
    }
}

fn collect_impl<R: VelocityRobot + KeypointCamera + ?Sized>(
    rig: &mut R,
    mut tracking: Tracking<'_, R>,
    config: &CollectConfig,
    record: &RigRecord,
    mut progress: impl FnMut(usize, usize),
) -> Result<(Dataset, DropCounts), DatasetError> {
    let _span = tracing::info_span!("collect", frames = config.n_frames).entered();
    let n_joints = rig.n_joints();
    let n_keypoints = rig.n_keypoints();
    config.validate(n_joints, &rig.velocity_limits_rad_s(), n_keypoints)?;
    if !record.keypoints.is_empty() && record.keypoints.len() != n_keypoints {
        return Err(DatasetError::Config(format!(
            "{} keypoint specs for a camera that tracks {n_keypoints} keypoints",
            record.keypoints.len()
        )));
    }
    let joint_ids = rig.joint_ids();
    let image_size_px = rig.image_size_px();
    let turnarounds = match tracking {
        Tracking::DeadReckoning(_) => Turnarounds::DeadReckoning,
        Tracking::Readout(_) => Turnarounds::Readout,
    };
    let frame_period = 1.0 / config.frame_hz;
    let mut rig = StopGuard::new(rig);
    let mut commanded = vec![0.0_f64; n_joints];
    let (start, _) = tracking.position(&mut rig, &joint_ids, &commanded)?;
    check_start(&start, config, &joint_ids)?;
    let mut sweep = Sweep::new(config);

    let mut frames = Vec::new();
    let mut drops = DropCounts::default();
    let mut run = 0u32;
    let mut previous_kept = false;
    let report_every = (config.n_frames / 100).max(1);
    for frame_idx in 0..config.n_frames {
        let (q, joints_rad) = tracking.position(&mut rig, &joint_ids, &commanded)?;
        let velocities = sweep.velocities(&q);
        let obs = rig.capture().map_err(robot_err)?;
        if obs.keypoints_px.len() != n_keypoints {
            return Err(DatasetError::Robot(format!(
                "the camera gave {} keypoints, it tracks {n_keypoints}",
                obs.keypoints_px.len()
            )));
        }
        match kept(&obs, config, image_size_px, &mut drops) {
            Some(points) => {
                if !previous_kept && !frames.is_empty() {
                    run += 1;
                }
                let vector = |v: Vec<f64>| JointVector::new(v).map_err(robot_err);
                frames.push(Frame {
                    run,
                    t_secs: obs.t_secs,
                    keypoints: ImageState::new(&points).map_err(robot_err)?,
                    velocities_rad_s: Some(vector(velocities.clone())?),
                    joints_rad: joints_rad.map(vector).transpose()?,
                    step: frame_idx as u64,
                    commanded_rad: Some(vector(commanded.clone())?),
                });
                previous_kept = true;
            }
            None => previous_kept = false,
        }
        rig.command_velocity(&velocities, frame_period)
            .map_err(robot_err)?;
        commanded
            .iter_mut()
            .zip(&velocities)
            .for_each(|(c, v)| *c += v * frame_period);
        if frame_idx % report_every == 0 {
            progress(frame_idx, config.n_frames);
        }
    }
    rig.stop().map_err(robot_err)?;
    progress(config.n_frames, config.n_frames);
    if frames.is_empty() {
        return Err(DatasetError::invalid(
            "collection",
            format!(
                "every one of {} frames was dropped ({} out of view, {} below the table): check the camera and sweep ranges",
                config.n_frames, drops.out_of_view, drops.below_table
            ),
        ));
    }
    let node_frames = (0..frames.len()).step_by(config.subsample).collect();
    let meta = DatasetMeta {
        n_keypoints,
        frame_period_secs: frame_period,
        moving_joints: joint_ids,
        camera: record.camera.clone(),
        keypoints: record.keypoints.clone(),
        source: DatasetSource::Collected {
            rig: record.description.clone(),
            config: config.clone(),
            turnarounds,
        },
    };
    Ok((Dataset::new(meta, frames, node_frames)?, drops))
}
