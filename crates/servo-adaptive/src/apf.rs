//! [`follow_apf`]: the artificial potential field baseline, in image space.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use kspace_types::{ImageState, KeypointCamera, VelocityRobot};

use crate::control::{Loop, features};
use crate::{RunLog, ServoConfig, ServoError, ServoFailure, StepLog};

/// The obstacles as the APF sees them: for a pixel, the distance to the
/// nearest (bare) obstacle and the unit direction from it to the pixel.
pub trait ObstacleField {
    /// `(distance_px, unit vector away from the obstacle)`, or `None`
    /// without obstacles.
    fn nearest(&self, point_px: [f64; 2]) -> Option<(f64, [f64; 2])>;
}

/// APF weights (the authors': attraction 1, repulsion 10, 50 px range).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ApfConfig {
    /// Attraction weight.
    pub alpha: f64,
    /// Repulsion weight.
    pub beta: f64,
    /// Repulsion acts closer than this, pixels.
    pub safe_distance_px: f64,
}

impl Default for ApfConfig {
    fn default() -> Self {
        Self {
            alpha: 1.0,
            beta: 10.0,
            safe_distance_px: 50.0,
        }
    }
}

/// Drives straight at `goal` in image space, pushed away from obstacles:
/// the desired change of feature keypoint `i` is
/// `-alpha clip(e_i) + beta (1 - d/d0) sat n_i` when its distance `d` to an
/// obstacle is under `d0`, mapped to joints through the same online
/// Jacobian as [`crate::follow_path`]. Reactive, so it stalls in local
/// minima between obstacles, which the divergence and timeout checks end.
///
/// # Errors
/// [`ServoFailure`] as for [`crate::follow_path`].
pub fn follow_apf<R: VelocityRobot + KeypointCamera>(
    rig: &mut R,
    goal: &ImageState,
    field: &dyn ObstacleField,
    cfg: &ServoConfig,
    apf: &ApfConfig,
    mut on_step: impl FnMut(&StepLog, &R) -> Result<(), ServoError>,
) -> Result<RunLog, ServoFailure> {
    Loop::drive(rig, cfg, 1, |lp| {
        run_apf(lp, goal, field, apf, &mut on_step)
    })
}

fn run_apf<R: VelocityRobot + KeypointCamera>(
    lp: &mut Loop<'_, R>,
    goal: &ImageState,
    field: &dyn ObstacleField,
    apf: &ApfConfig,
    on_step: &mut dyn FnMut(&StepLog, &R) -> Result<(), ServoError>,
) -> Result<(), ServoError> {
    if goal.n_keypoints() != lp.rig.n_keypoints() {
        return Err(ServoError::Invalid(format!(
            "goal has {} keypoints, the camera gives {}",
            goal.n_keypoints(),
            lp.rig.n_keypoints()
        )));
    }
    let target = features(goal, &lp.cfg.feature_keypoints);
    lp.initialise(on_step)?;
    let m = target.len();
    let (mut best, mut best_t) = (f64::INFINITY, lp.t_secs);
    loop {
        let (state, s) = lp.observe()?;
        let e = &s - &target;
        let en = e.norm();
        if en < lp.cfg.goal_tolerance_px {
            lp.log.reached_secs.push(lp.t_secs);
            let zero = vec![0.0; lp.rig.n_joints()];
            return lp.record(Some(0), &e, zero, state, on_step);
        }
        if en < best {
            (best, best_t) = (en, lp.t_secs);
        }
        let since_best = lp.t_secs - best_t;
        if since_best > lp.cfg.divergence_secs {
            return Err(ServoError::Diverged {
                waypoint: 0,
                error_px: en,
                best_px: best,
                secs: since_best,
            });
        }
        if lp.t_secs > lp.cfg.total_timeout_secs {
            return Err(ServoError::Timeout {
                waypoint: 0,
                secs: lp.t_secs,
                error_px: en,
            });
        }
        let sat = lp.cfg.saturation_px;
        let mut desired = DVector::zeros(m);
        for (f, &k) in lp.cfg.feature_keypoints.iter().enumerate() {
            let p = state.point(k);
            for a in 0..2 {
                desired[2 * f + a] = -apf.alpha * e[2 * f + a].clamp(-sat, sat);
            }
            if let Some((d, n)) = field.nearest(p)
                && d < apf.safe_distance_px
            {
                let push = apf.beta * (1.0 - d / apf.safe_distance_px) * sat;
                desired[2 * f] += push * n[0];
                desired[2 * f + 1] += push * n[1];
            }
        }
        let gain = lp.cfg.gain(0).abs();
        let qdot: Vec<f64> = (lp.pinv()? * desired * gain).iter().copied().collect();
        let q = lp.command(&qdot)?;
        lp.record(Some(0), &e, q, state, on_step)?;
    }
}
