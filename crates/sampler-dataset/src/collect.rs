//! Data collection by the paper's eq. 1: each moving joint sweeps its range
//! back and forth at `v_j = min(M_j / (res_j * dt), v_max)`, all joints at
//! once, so the slow joints step through their ranges while the fast ones
//! sweep theirs (a nested, systematic sweep of the joint box).

use serde::{Deserialize, Serialize};

use hal_panda::{SimConfig, SimPanda, kinematics};
use kspace_types::{ImageState, JointVector, KeypointCamera, VelocityRobot};

use crate::{Dataset, DatasetError, DatasetMeta, DatasetSource, Frame};

/// How to collect a dataset. Every field has a default matching the
/// authors' setup (joints 2, 4, 6; 15 Hz; table at row 390; every 10th
/// valid frame a node).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CollectConfig {
    /// The simulator (robot, camera, keypoints, noise).
    pub sim: SimConfig,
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

impl Default for CollectConfig {
    fn default() -> Self {
        let sim = SimConfig::default();
        // Stay clear of the hard limits, as one would on the real arm: a
        // servo run starting at a node may overshoot it a little.
        let margin = 0.15;
        let sweep_ranges_rad = sim
            .moving_joints
            .iter()
            .map(|&j| {
                [
                    kinematics::Q_MIN_RAD[j] + margin,
                    kinematics::Q_MAX_RAD[j] - margin,
                ]
            })
            .collect();
        Self {
            sim,
            sweep_ranges_rad,
            res: vec![20_000, 1_000, 50],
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
}

impl CollectConfig {
    /// A small configuration for tests and quick looks: same sweep, fewer
    /// steps and frames (about 3,000 frames).
    pub fn small() -> Self {
        Self {
            res: vec![1_500, 150, 15],
            n_frames: 3_000,
            subsample: 5,
            ..Self::default()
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

    fn validate(&self) -> Result<(), DatasetError> {
        let bad = |m: String| Err(DatasetError::Config(m));
        let n = self.sim.moving_joints.len();
        if self.sweep_ranges_rad.len() != n || self.res.len() != n {
            return bad(format!(
                "{} moving joints but {} sweep ranges and {} res values",
                n,
                self.sweep_ranges_rad.len(),
                self.res.len()
            ));
        }
        for (k, (&j, r)) in self
            .sim
            .moving_joints
            .iter()
            .zip(&self.sweep_ranges_rad)
            .enumerate()
        {
            let (lo, hi) = (kinematics::Q_MIN_RAD[j], kinematics::Q_MAX_RAD[j]);
            if !(r[0].is_finite() && r[1].is_finite() && r[0] < r[1] && r[0] >= lo && r[1] <= hi) {
                return bad(format!(
                    "sweep range {r:?} of moving joint {k} (Panda joint {}) must be increasing and within [{lo}, {hi}]",
                    j + 1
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
        let vmax_joint = self
            .sim
            .moving_joints
            .iter()
            .map(|&j| kinematics::QDOT_MAX_RAD_S[j])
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
        if self.table_from_keypoint > self.sim.keypoints.len() {
            return bad(format!(
                "table_from_keypoint {} is past the {} keypoints",
                self.table_from_keypoint,
                self.sim.keypoints.len()
            ));
        }
        Ok(())
    }
}

fn inside(p: &[f64; 2], border_px: f64, camera: &kspace_types::CameraModel) -> bool {
    let i = camera.intrinsics();
    p[0] >= border_px
        && p[1] >= border_px
        && p[0] < f64::from(i.width) - border_px
        && p[1] < f64::from(i.height) - border_px
}

/// Why frames were dropped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct DropCounts {
    /// A keypoint left the image (or its border margin) or went undetected.
    pub out_of_view: usize,
    /// A keypoint crossed the table line.
    pub below_table: usize,
}

/// Collects a dataset from the simulator. `progress(done, total)` is called
/// now and then; pass `|_, _| {}` to ignore it.
///
/// # Errors
/// [`DatasetError::Config`] for a bad configuration, [`DatasetError::Robot`]
/// if the simulator refuses a command, [`DatasetError::Invalid`] when no
/// frame survives the filters.
pub fn collect(
    config: &CollectConfig,
    mut progress: impl FnMut(usize, usize),
) -> Result<(Dataset, DropCounts), DatasetError> {
    config.validate()?;
    let mut sim =
        SimPanda::new(config.sim.clone()).map_err(|e| DatasetError::Robot(e.to_string()))?;
    let speeds = config.sweep_velocities_rad_s();
    let frame_period = 1.0 / config.frame_hz;
    // Start every joint at the low end of its sweep, moving up.
    let start: Vec<f64> = config.sweep_ranges_rad.iter().map(|r| r[0]).collect();
    sim.set_moving_joints(&start)
        .map_err(|e| DatasetError::Robot(e.to_string()))?;
    let mut direction = vec![1.0_f64; speeds.len()];
    let mut commanded = vec![0.0_f64; speeds.len()];

    let mut frames = Vec::new();
    let mut drops = DropCounts::default();
    let mut run = 0u32;
    let mut previous_kept = false;
    let report_every = (config.n_frames / 100).max(1);
    for frame_idx in 0..config.n_frames {
        let truth = sim.ground_truth();
        // Eq. 1 velocities, turned around before a joint would leave its
        // sweep range, so every step moves exactly velocity * period.
        let velocities: Vec<f64> = (0..speeds.len())
            .map(|k| {
                let next = truth.moving_q_rad[k] + direction[k] * speeds[k] * frame_period;
                let r = config.sweep_ranges_rad[k];
                if next > r[1] || next < r[0] {
                    direction[k] = -direction[k];
                }
                direction[k] * speeds[k]
            })
            .collect();
        let obs = sim
            .capture()
            .map_err(|e| DatasetError::Robot(e.to_string()))?;
        let keep = match obs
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
                    .any(|p| !inside(p, config.border_px, &config.sim.camera)) =>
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
        };
        match keep {
            Some(points) => {
                if !previous_kept && !frames.is_empty() {
                    run += 1;
                }
                let vector = |v: Vec<f64>| {
                    JointVector::new(v).map_err(|e| DatasetError::Robot(e.to_string()))
                };
                frames.push(Frame {
                    run,
                    t_secs: obs.t_secs,
                    keypoints: ImageState::new(&points)
                        .map_err(|e| DatasetError::Robot(e.to_string()))?,
                    velocities_rad_s: Some(vector(velocities.clone())?),
                    joints_rad: Some(vector(truth.q_rad.to_vec())?),
                    step: frame_idx as u64,
                    commanded_rad: Some(vector(commanded.clone())?),
                });
                previous_kept = true;
            }
            None => previous_kept = false,
        }
        sim.command_velocity(&velocities, frame_period)
            .map_err(|e| DatasetError::Robot(e.to_string()))?;
        commanded
            .iter_mut()
            .zip(&velocities)
            .for_each(|(c, v)| *c += v * frame_period);
        if frame_idx % report_every == 0 {
            progress(frame_idx, config.n_frames);
        }
    }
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
        n_keypoints: config.sim.keypoints.len(),
        frame_period_secs: frame_period,
        moving_joints: config.sim.moving_joints.clone(),
        camera: Some(config.sim.camera.clone()),
        keypoints: config.sim.keypoints.clone(),
        source: DatasetSource::Simulator(Box::new(config.clone())),
    };
    Ok((Dataset::new(meta, frames, node_frames)?, drops))
}
