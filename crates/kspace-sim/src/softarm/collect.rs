//! [`SoftArmCollect`]: the eq. 1 sweep of the soft arm's actuator inputs,
//! through the hardware-neutral [`sampler_dataset::collect`]: the inputs
//! turn around by dead reckoning of the commanded motion (the arm has no
//! encoders), and the frames carry no joint angles.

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
                "kspace-sim soft arm (MuJoCo) {}",
                serde_json::to_string(&self.sim).unwrap_or_default()
            ),
            camera: Some(self.sim.camera.clone()),
            keypoints: Vec::new(),
        };
        collect(&mut arm, &start, &self.collect, &record, progress)
    }
}
