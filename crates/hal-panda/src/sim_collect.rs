//! [`SimCollect`]: the paper's collection run on the simulated Panda,
//! through the same hardware-neutral [`sampler_dataset::collect_with_readout`]
//! a real arm uses (the simulator's encoders stand in for the robot's).

use sampler_dataset::{
    CollectConfig, Dataset, DatasetError, DropCounts, RigRecord, collect_with_readout,
};

use crate::kinematics::{Q_MAX_RAD, Q_MIN_RAD};
use crate::{SimConfig, SimPanda};

/// How far the default sweep keeps from the hard joint limits, rad: a servo
/// run starting at a node may overshoot it a little.
pub const SWEEP_MARGIN_RAD: f64 = 0.15;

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
    joints
        .iter()
        .map(|&j| {
            [
                Q_MIN_RAD[j] + SWEEP_MARGIN_RAD,
                Q_MAX_RAD[j] - SWEEP_MARGIN_RAD,
            ]
        })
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
        let config_err = |e: crate::SimError| DatasetError::Config(e.to_string());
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
