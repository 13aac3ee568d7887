//! [`ServoConfig`]: gains, thresholds and safety limits.

use serde::{Deserialize, Serialize};

use crate::ServoError;

/// The controller's settings. Defaults are the authors' simulation values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ServoConfig {
    /// Keypoints (0-based) whose x, y are the features (the authors': 3, 4, 6, 7, 8).
    pub feature_keypoints: Vec<usize>,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Samples in the Jacobian's moving window.
    pub window: usize,
    /// Exploratory steps before the first waypoint.
    pub init_steps: usize,
    /// Amplitude of the exploratory sinusoids, rad/s.
    pub init_amplitude_rad_s: f64,
    /// Gain per feature coordinate (negative: against the error); shorter
    /// lists repeat their last value.
    pub gains: Vec<f64>,
    /// Per-coordinate error saturation, pixels.
    pub saturation_px: f64,
    /// Intermediate waypoint reached below this error norm, pixels.
    pub waypoint_tolerance_px: f64,
    /// Final goal reached below this error norm, pixels.
    pub goal_tolerance_px: f64,
    /// Largest joint speed commanded, rad/s (also capped by the robot's limits).
    pub max_speed_rad_s: f64,
    /// Weight pulling each new Jacobian estimate towards the previous one.
    pub ridge: f64,
    /// Stop when the error has not improved for this long, seconds...
    pub divergence_secs: f64,
    /// ...and is this many times its best on the waypoint.
    pub divergence_ratio: f64,
    /// Stop at once when the error has stayed above this many times its
    /// best on the target (or `waypoint_tolerance_px`, if larger) for
    /// `runaway_secs`: an arm moving away from its target, as after a
    /// Jacobian estimate has gone wrong, is stopped within that short
    /// window, not after `divergence_secs`. 0: no such stop.
    #[serde(default = "default_runaway_ratio")]
    pub runaway_ratio: f64,
    /// ...for this long, seconds.
    #[serde(default = "default_runaway_secs")]
    pub runaway_secs: f64,
    /// Most time per waypoint, seconds.
    pub waypoint_timeout_secs: f64,
    /// Most time for the whole path, seconds.
    pub total_timeout_secs: f64,
    /// Stop when the Jacobian's condition number exceeds this.
    pub max_condition: f64,
    /// Damping of the pseudo-inverse, relative to the largest singular
    /// value (0: the plain pseudo-inverse).
    pub damping: f64,
    /// Frames in a row with missing keypoints (or stale time stamps) that
    /// hold the robot still; one more ends the run.
    #[serde(default = "default_max_dropout_frames")]
    pub max_dropout_frames: usize,
    /// Control periods each Jacobian sample spans (1: consecutive frames;
    /// default 3).
    /// Longer spans raise the signal against detection noise, at the cost
    /// of a slower-reacting estimate.
    #[serde(default = "default_jacobian_stride")]
    pub jacobian_stride: usize,
    /// Intermediate targets on the straight line between two waypoints
    /// wherever a feature keypoint would move farther than this, pixels
    /// (0: follow the waypoints as planned).
    #[serde(default)]
    pub densify_px: f64,
    /// How much older a frame is than its arrival, seconds: the camera's
    /// latency plus the arm's response lag. The Jacobian pairs each
    /// frame's change with the commands over the same span of the arm's
    /// time, and the error is predicted forward over the commands a frame
    /// cannot show yet. `None` (the default): estimated after the
    /// initialisation, as the delay (0-250 ms) under which its frames fit
    /// a Jacobian best.
    #[serde(default)]
    pub camera_delay_secs: Option<f64>,
    /// Keep the joints inside the range the dataset was collected over, by
    /// dead reckoning from the commands (no encoders): see
    /// [`JointEnvelope`]. `None`: no such guard.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub envelope: Option<JointEnvelope>,
}

/// Where the joints may go, in the coordinates of the commands: the range
/// the collection commanded (each frame's integral of its commanded
/// velocities), and where this run starts in them (the start node's). The
/// servo integrates its own commands from `start_rad` and slows any joint
/// that would leave `[low_rad, high_rad]` to stop at the edge: a joint
/// limit the dataset never approached is never reached, with no encoder
/// read at run time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointEnvelope {
    /// Lowest commanded position, rad, per moving joint.
    pub low_rad: Vec<f64>,
    /// Highest, rad.
    pub high_rad: Vec<f64>,
    /// The run's start, rad.
    pub start_rad: Vec<f64>,
}

/// Three periods: on the tuning trials (seed 11) this raised the tracked
/// vision runs' successes from 31 to 40 of 52 and left the exact-keypoint
/// runs' nearly unchanged (49 and 48 of 52).
fn default_jacobian_stride() -> usize {
    3
}

/// Three times the best error: far past the rises of a servo that is only
/// adapting its estimate.
fn default_runaway_ratio() -> f64 {
    3.0
}

/// One second: ten control periods at the default rate.
fn default_runaway_secs() -> f64 {
    1.0
}

fn default_max_dropout_frames() -> usize {
    5
}

impl Default for ServoConfig {
    fn default() -> Self {
        Self {
            feature_keypoints: vec![3, 4, 6, 7, 8],
            rate_hz: 10.0,
            window: 50,
            init_steps: 50,
            init_amplitude_rad_s: 0.1,
            gains: vec![-3.0, -3.0, -3.0, -3.0, -2.5],
            saturation_px: 25.0,
            waypoint_tolerance_px: 25.0,
            goal_tolerance_px: 10.0,
            max_speed_rad_s: 0.6,
            ridge: 1e-4,
            divergence_secs: 15.0,
            divergence_ratio: 1.5,
            runaway_ratio: default_runaway_ratio(),
            runaway_secs: default_runaway_secs(),
            waypoint_timeout_secs: 60.0,
            total_timeout_secs: 600.0,
            max_condition: 1e3,
            damping: 0.05,
            max_dropout_frames: default_max_dropout_frames(),
            jacobian_stride: default_jacobian_stride(),
            densify_px: 0.0,
            camera_delay_secs: None,
            envelope: None,
        }
    }
}

impl ServoConfig {
    /// Time per control step, seconds.
    pub fn dt_secs(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// The gain of feature coordinate `i`.
    pub fn gain(&self, i: usize) -> f64 {
        self.gains
            .get(i)
            .or(self.gains.last())
            .copied()
            .unwrap_or(-1.0)
    }

    /// Checks every value against the number of keypoints observed.
    ///
    /// # Errors
    /// [`ServoError::Invalid`] naming the bad field.
    pub fn validate(&self, n_keypoints: usize) -> Result<(), ServoError> {
        let bad = |m: String| Err(ServoError::Invalid(m));
        if self.feature_keypoints.is_empty() {
            return bad("no feature keypoints".into());
        }
        if let Some(k) = self.feature_keypoints.iter().find(|&&k| k >= n_keypoints) {
            return bad(format!(
                "feature keypoint {k} does not exist ({n_keypoints} keypoints)"
            ));
        }
        for (name, v) in [
            ("rate_hz", self.rate_hz),
            ("saturation_px", self.saturation_px),
            ("waypoint_tolerance_px", self.waypoint_tolerance_px),
            ("goal_tolerance_px", self.goal_tolerance_px),
            ("max_speed_rad_s", self.max_speed_rad_s),
            ("divergence_secs", self.divergence_secs),
            ("divergence_ratio", self.divergence_ratio),
            ("waypoint_timeout_secs", self.waypoint_timeout_secs),
            ("total_timeout_secs", self.total_timeout_secs),
            ("max_condition", self.max_condition),
            ("runaway_secs", self.runaway_secs),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{name} = {v} must be positive"));
            }
        }
        if !(self.runaway_ratio == 0.0
            || self.runaway_ratio.is_finite() && self.runaway_ratio > 1.0)
        {
            return bad(format!(
                "runaway_ratio = {} must be 0 (off) or finite and above 1",
                self.runaway_ratio
            ));
        }
        if !(self.densify_px.is_finite() && self.densify_px >= 0.0) {
            return bad(format!(
                "densify_px = {} must be finite and >= 0",
                self.densify_px
            ));
        }
        if self.jacobian_stride == 0 || self.jacobian_stride > self.window {
            return bad(format!(
                "jacobian_stride = {} must lie in 1..=window ({})",
                self.jacobian_stride, self.window
            ));
        }
        if !(self.damping.is_finite() && self.damping >= 0.0) {
            return bad(format!(
                "damping = {} must be finite and >= 0",
                self.damping
            ));
        }
        if !(self.ridge.is_finite() && self.ridge >= 0.0 && self.init_amplitude_rad_s.is_finite()) {
            return bad("ridge and init_amplitude_rad_s must be finite, ridge >= 0".into());
        }
        if let Some(d) = self.camera_delay_secs
            && !(d.is_finite() && (0.0..=1.0).contains(&d))
        {
            return bad(format!("camera_delay_secs = {d} must lie in 0..=1"));
        }
        if let Some(e) = &self.envelope {
            let n = e.start_rad.len();
            let ok = e.low_rad.len() == n
                && e.high_rad.len() == n
                && e.low_rad
                    .iter()
                    .zip(&e.high_rad)
                    .zip(&e.start_rad)
                    .all(|((lo, hi), s)| {
                        lo.is_finite() && hi.is_finite() && s.is_finite() && lo < hi
                    });
            if !ok {
                return bad(format!(
                    "the joint envelope needs finite low < high and a start for each joint: {e:?}"
                ));
            }
        }
        if self.window < 2 {
            return bad(format!("window = {} must be at least 2", self.window));
        }
        if self.gains.iter().any(|g| !g.is_finite()) || self.gains.is_empty() {
            return bad("gains must be finite and non-empty".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The run-away rule's settings: a ratio of 0 or above 1, a positive
    /// window.
    #[test]
    fn run_away_settings_are_checked() {
        let ok = ServoConfig::default();
        ok.validate(9).expect("the defaults");
        let off = ServoConfig {
            runaway_ratio: 0.0,
            ..ServoConfig::default()
        };
        off.validate(9).expect("0 turns the rule off");
        for (ratio, secs) in [(0.5, 1.0), (1.0, 1.0), (f64::NAN, 1.0), (3.0, 0.0)] {
            let cfg = ServoConfig {
                runaway_ratio: ratio,
                runaway_secs: secs,
                ..ServoConfig::default()
            };
            let Err(ServoError::Invalid(m)) = cfg.validate(9) else {
                panic!("{ratio} {secs} accepted");
            };
            assert!(m.starts_with("runaway_"), "{m}");
        }
    }
}
