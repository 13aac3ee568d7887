//! [`SoftArmCollect`]: the eq. 1 sweep of the soft arm's actuator inputs,
//! through the hardware-neutral [`sampler_dataset::collect`]: the inputs
//! turn around by dead reckoning of the commanded motion (the arm has no
//! encoders). The simulator then writes each kept frame's true inputs
//! where a frame keeps joint angles, as benchmark ground truth (the
//! actuator-space roadmap, placing a run's arm at a node), which nothing
//! that plans or servos reads.

use std::collections::HashMap;

use kspace_types::{
    DeviceError, JointLimits, JointVector, KeypointCamera, Observation, VelocityRobot,
};
use sampler_dataset::{CollectConfig, Dataset, DatasetError, DropCounts, RigRecord, collect};

use super::{SoftArm, SoftArmSimConfig};

/// How far the default sweep keeps from the ends of each input's range,
/// m: a servo run between nodes strays past them.
pub const SWEEP_MARGIN_M: f64 = 0.003;

/// A simulated collection on the soft arm: the arm and the sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SoftArmCollect {
    /// The simulated arm and camera.
    pub sim: SoftArmSimConfig,
    /// The sweep and filters.
    pub collect: CollectConfig,
}

impl Default for SoftArmCollect {
    /// Every input over its range less [`SWEEP_MARGIN_M`]: the first
    /// section slowest (2,000 steps across), the last fastest (20), at
    /// 15 Hz, 12,000 frames (800 s simulated), every 4th kept frame a
    /// node.
    fn default() -> Self {
        let sim = SoftArmSimConfig::default();
        let collect = Self::sweep(&sim, &[2_000, 200, 20], 12_000, 4);
        Self { sim, collect }
    }
}

impl SoftArmCollect {
    /// A small sweep for tests and quick looks (1,500 frames).
    pub fn small() -> Self {
        let sim = SoftArmSimConfig::default();
        let collect = Self::sweep(&sim, &[300, 30, 5], 1_500, 3);
        Self { sim, collect }
    }

    /// Each input's range less [`SWEEP_MARGIN_M`] at both ends.
    pub fn sweep_ranges(sim: &SoftArmSimConfig) -> Vec<[f64; 2]> {
        let r = sim.range_m - SWEEP_MARGIN_M;
        vec![[-r, r]; sim.arm.sections]
    }

    /// The eq. 1 sweep over [`Self::sweep_ranges`] with `res` steps across
    /// each input's range (the last value repeats for more sections),
    /// `n_frames` frames at 15 Hz and every `subsample`-th kept frame a
    /// node; no table line (the arm hangs clear of the table).
    pub fn sweep(
        sim: &SoftArmSimConfig,
        res: &[u32],
        n_frames: usize,
        subsample: usize,
    ) -> CollectConfig {
        let ranges = Self::sweep_ranges(sim);
        let n = ranges.len();
        let last = res.last().copied().unwrap_or(1);
        CollectConfig {
            res: (0..n)
                .map(|k| res.get(k).copied().unwrap_or(last))
                .collect(),
            sweep_ranges_rad: ranges,
            step_secs: 1.0 / 15.0,
            v_max_rad_s: sim.velocity_m_s,
            frame_hz: 15.0,
            n_frames,
            border_px: 10.0,
            table_row_px: f64::from(sim.camera.intrinsics().height),
            table_from_keypoint: 0,
            subsample,
        }
    }

    /// Places the arm at the low end of every sweep range, lets it settle,
    /// and collects. `progress(done, total)` is called now and then.
    ///
    /// # Errors
    /// [`DatasetError::Config`] for a bad arm or sweep ranges outside the
    /// inputs' range; otherwise as [`collect`].
    pub fn run(
        &self,
        progress: impl FnMut(usize, usize),
    ) -> Result<(Dataset, DropCounts), DatasetError> {
        let config_err = |e: String| DatasetError::Config(e);
        let mut arm = SoftArm::new(self.sim.clone()).map_err(|e| config_err(e.to_string()))?;
        let r = self.sim.range_m;
        for (k, s) in self.collect.sweep_ranges_rad.iter().enumerate() {
            if !(s[0] >= -r && s[1] <= r) {
                return Err(config_err(format!(
                    "sweep range {s:?} of input {k} must lie within [-{r}, {r}] m"
                )));
            }
        }
        let start: Vec<f64> = self.collect.sweep_ranges_rad.iter().map(|s| s[0]).collect();
        arm.place(&start, 3.0)
            .map_err(|e| config_err(format!("placing the arm at the sweep's start: {e}")))?;
        let record = RigRecord {
            description: format!(
                "kspace-sim soft arm (MuJoCo; joint angles: the true actuator inputs, benchmark only) {}",
                serde_json::to_string(&self.sim).unwrap_or_default()
            ),
            camera: Some(self.sim.camera.clone()),
            keypoints: Vec::new(),
        };
        let mut seen = TrueInputs {
            arm: &mut arm,
            at: HashMap::new(),
        };
        let (dataset, drops) = collect(&mut seen, &start, &self.collect, &record, progress)?;
        let at = seen.at;
        Ok((with_true_inputs(dataset, &at)?, drops))
    }
}

/// The arm as the collection drives it, keeping its true inputs at each
/// frame's capture time (the simulator's clock: the frames keep it).
struct TrueInputs<'a> {
    arm: &'a mut SoftArm,
    at: HashMap<u64, Vec<f64>>,
}

impl VelocityRobot for TrueInputs<'_> {
    fn n_joints(&self) -> usize {
        self.arm.n_joints()
    }
    fn limits(&self) -> JointLimits {
        self.arm.limits()
    }
    fn set_velocity_target(&mut self, qdot: &[f64]) -> Result<(), DeviceError> {
        self.arm.set_velocity_target(qdot)
    }
    fn advance(&mut self, secs: f64) -> Result<(), DeviceError> {
        self.arm.advance(secs)
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        self.arm.stop()
    }
}

impl KeypointCamera for TrueInputs<'_> {
    fn n_keypoints(&self) -> usize {
        self.arm.n_keypoints()
    }
    fn image_size_px(&self) -> [u32; 2] {
        self.arm.image_size_px()
    }
    fn capture(&mut self) -> Result<Observation, DeviceError> {
        let obs = self.arm.capture()?;
        self.at
            .insert(obs.t_secs.to_bits(), self.arm.inputs_m().to_vec());
        Ok(obs)
    }
}

/// `dataset` with each frame's true inputs (looked up by its capture time)
/// as its joint angles.
fn with_true_inputs(
    dataset: Dataset,
    at: &HashMap<u64, Vec<f64>>,
) -> Result<Dataset, DatasetError> {
    let invalid = |reason: String| DatasetError::Invalid {
        context: "collection".into(),
        reason,
    };
    let mut frames = dataset.frames().to_vec();
    for f in &mut frames {
        let inputs = at.get(&f.t_secs.to_bits()).ok_or_else(|| {
            invalid(format!(
                "no true inputs were kept for the frame at {} s",
                f.t_secs
            ))
        })?;
        let inputs = JointVector::new(inputs.clone())
            .map_err(|e| invalid(format!("the true inputs: {e}")))?;
        f.joints_rad = Some(inputs);
    }
    Dataset::new(
        dataset.meta().clone(),
        frames,
        dataset.node_frames().to_vec(),
    )
}
