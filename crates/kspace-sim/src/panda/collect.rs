//! [`SimCollect`]: the paper's collection run on the simulated Panda,
//! through the same hardware-neutral [`sampler_dataset::collect_with_readout`]
//! a real arm uses (the simulator's encoders stand in for the robot's).

use sampler_dataset::{
    CollectConfig, Dataset, DatasetError, DropCounts, RigRecord, collect_with_readout,
};

use crate::panda::{SimConfig, SimPanda};
use hal_panda::kinematics::{Q_MAX_RAD, Q_MIN_RAD};

/// How far the default sweep keeps from the hard joint limits, rad: a servo
/// run between nodes strays from them, most at the wrist. With 0.15 rad,
/// most failed runs drove joint 6 into its limit; with 0.3 rad, on the
/// tuning seed 11, every exact-keypoint run of the three roadmaps
/// succeeded (78 of 78, against 72) and the learned roadmap's vision runs
/// 25 of 26 (against 23).
pub const SWEEP_MARGIN_RAD: f64 = 0.3;

/// How far the rendered images the detector learns from keep from the
/// hard joint limits, rad: less than [`SWEEP_MARGIN_RAD`], so the detector
/// has seen the poses a run may stray into beyond the dataset's.
pub const LABEL_MARGIN_RAD: f64 = 0.15;

/// A simulated collection: the simulator and the sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SimCollect {
    /// The simulated arm and camera.
    pub sim: SimConfig,
    /// The sweep and filters.
    pub collect: CollectConfig,
}

impl Default for SimCollect {
    /// The authors' sweep of Panda joints 2, 4 and 6 over their ranges
    /// less [`SWEEP_MARGIN_RAD`].
    fn default() -> Self {
        let sim = SimConfig::default();
        let collect = CollectConfig::paper(sweep_ranges(&sim.moving_joints));
        Self { sim, collect }
    }
}

/// Each joint's range less [`SWEEP_MARGIN_RAD`] at both ends.
///
/// # Panics
/// When a joint index is 7 or more.
pub fn sweep_ranges(joints: &[usize]) -> Vec<[f64; 2]> {
    ranges_within(joints, SWEEP_MARGIN_RAD)
}

/// Each joint's range less [`LABEL_MARGIN_RAD`] at both ends: where the
/// detector's training images are posed.
///
/// # Panics
/// When a joint index is 7 or more.
pub fn label_ranges(joints: &[usize]) -> Vec<[f64; 2]> {
    ranges_within(joints, LABEL_MARGIN_RAD)
}

fn ranges_within(joints: &[usize], margin: f64) -> Vec<[f64; 2]> {
    joints
        .iter()
        .map(|&j| [Q_MIN_RAD[j] + margin, Q_MAX_RAD[j] - margin])
        .collect()
}

impl SimCollect {
    /// The small sweep ([`CollectConfig::small`], about 3,000 frames).
    pub fn small() -> Self {
        let sim = SimConfig::default();
        let collect = CollectConfig::small(sweep_ranges(&sim.moving_joints));
        Self { sim, collect }
    }

    /// Places the simulated arm at the low end of every sweep range and
    /// collects. `progress(done, total)` is called now and then.
    ///
    /// # Errors
    /// [`DatasetError::Config`] for a bad simulator configuration or sweep
    /// ranges outside the Panda's joint limits; otherwise as
    /// [`collect_with_readout`].
    pub fn run(
        &self,
        progress: impl FnMut(usize, usize),
    ) -> Result<(Dataset, DropCounts), DatasetError> {
        let config_err = |e: crate::panda::SimError| DatasetError::Config(e.to_string());
        let mut sim = SimPanda::new(self.sim.clone()).map_err(config_err)?;
        for (k, (&j, r)) in self
            .sim
            .moving_joints
            .iter()
            .zip(&self.collect.sweep_ranges_rad)
            .enumerate()
        {
            let (lo, hi) = (Q_MIN_RAD[j], Q_MAX_RAD[j]);
            if !(r[0] >= lo && r[1] <= hi) {
                return Err(DatasetError::Config(format!(
                    "sweep range {r:?} of moving joint {k} (Panda joint {}) must lie within [{lo}, {hi}]",
                    j + 1
                )));
            }
        }
        let start: Vec<f64> = self.collect.sweep_ranges_rad.iter().map(|r| r[0]).collect();
        if start.len() == self.sim.moving_joints.len() {
            sim.set_moving_joints(&start).map_err(config_err)?;
        }
        let description = format!(
            "hal-panda simulated Panda {}",
            serde_json::to_string(&self.sim).unwrap_or_default()
        );
        let record = RigRecord {
            description,
            camera: Some(self.sim.camera.clone()),
            keypoints: self.sim.keypoints.clone(),
        };
        collect_with_readout(&mut sim, &self.collect, &record, progress)
    }
}
