//! [`follow_apf`]: the artificial potential field baseline, in image space.

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use kspace_types::{ImageState, KeypointCamera, VelocityRobot};

use crate::control::{Loop, Progress, features};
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
/// the desired change of feature keypoint `i` is `-alpha clip(e_i)` plus
/// the repulsion of the link segments it ends ([`desired_change`]),
/// mapped to joints through the same online Jacobian as
/// [`crate::follow_path`], with the same compensation of the camera's
/// delay and the same stop rule (no better error for `divergence_secs`
/// while over `divergence_ratio` times the best, or longer than
/// `waypoint_timeout_secs` on the goal). Reactive, so it stalls in local
/// minima between obstacles, which those checks end.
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
    let _span = tracing::debug_span!("apf").entered();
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
    let mut progress = Progress::new(lp.t_secs);
    loop {
        let (state, s) = lp.observe()?;
        let e = &s - &target;
        let en = e.norm();
        if en < lp.cfg.goal_tolerance_px {
            lp.log.reached_secs.push(lp.t_secs);
            let zero = vec![0.0; lp.rig.n_joints()];
            return lp.record(Some(0), &e, zero, state, on_step);
        }
        progress.check(&lp.cfg, lp.t_secs, en, 0)?;
        let ahead = lp.predicted(&s);
        let desired = desired_change(
            &state,
            &(&ahead - &target),
            field,
            &lp.cfg.feature_keypoints,
            apf,
            lp.cfg.saturation_px,
        );
        let gain = lp.cfg.gain(0).abs();
        let qdot: Vec<f64> = (lp.pinv()? * desired * gain).iter().copied().collect();
        let q = lp.command(&qdot)?;
        lp.record(Some(0), &e, q, state, on_step)?;
    }
}

/// Points sampled along each link segment for its repulsion.
const SEGMENT_SAMPLES: usize = 8;

/// The desired change of the features: `-alpha clip(e)` towards the goal,
/// plus, for every segment of the keypoint chain (the links, not only
/// their ends) closer than `safe_distance_px` to an obstacle at some
/// point `t` along it, a push `beta (1 - d/d0) sat` away from the
/// obstacle, shared by the segment's two keypoints as `1 - t` and `t`
/// (only feature keypoints move).
pub fn desired_change(
    state: &ImageState,
    e: &DVector<f64>,
    field: &dyn ObstacleField,
    feature_keypoints: &[usize],
    apf: &ApfConfig,
    saturation_px: f64,
) -> DVector<f64> {
    let m = feature_keypoints.len() * 2;
    let mut desired = DVector::zeros(m);
    for f in 0..feature_keypoints.len() {
        for a in 0..2 {
            desired[2 * f + a] = -apf.alpha * e[2 * f + a].clamp(-saturation_px, saturation_px);
        }
    }
    let slot = |k: usize| feature_keypoints.iter().position(|&f| f == k);
    for i in 0..state.n_keypoints().saturating_sub(1) {
        let (p, q) = (state.point(i), state.point(i + 1));
        // The segment's closest approach to an obstacle.
        let nearest = (0..=SEGMENT_SAMPLES)
            .filter_map(|s| {
                let t = s as f64 / SEGMENT_SAMPLES as f64;
                let x = [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])];
                field.nearest(x).map(|(d, n)| (d, n, t))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0));
        let Some((d, n, t)) = nearest else { continue };
        if d >= apf.safe_distance_px {
            continue;
        }
        let push = apf.beta * (1.0 - d / apf.safe_distance_px) * saturation_px;
        for (k, share) in [(i, 1.0 - t), (i + 1, t)] {
            if let Some(f) = slot(k) {
                desired[2 * f] += share * push * n[0];
                desired[2 * f + 1] += share * push * n[1];
            }
        }
    }
    desired
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A disc of radius 5 at (50, 10): below a horizontal chain at y = 0.
    struct Disc;

    impl ObstacleField for Disc {
        fn nearest(&self, p: [f64; 2]) -> Option<(f64, [f64; 2])> {
            let v = [p[0] - 50.0, p[1] - 10.0];
            let r = v[0].hypot(v[1]);
            Some(((r - 5.0).max(0.0), [v[0] / r, v[1] / r]))
        }
    }

    /// An obstacle by a link's middle, far from both its keypoints,
    /// pushes the link's two keypoints away (upwards) and no other.
    #[test]
    fn the_links_middle_is_repelled_not_only_its_ends() {
        let state = ImageState::new(&[[-100.0, 0.0], [0.0, 0.0], [100.0, 0.0], [200.0, 0.0]])
            .expect("state");
        let apf = ApfConfig {
            safe_distance_px: 20.0,
            ..ApfConfig::default()
        };
        // Both ends of the middle link are over 50 px from the disc.
        assert!(Disc.nearest([0.0, 0.0]).expect("d").0 > apf.safe_distance_px);
        assert!(Disc.nearest([100.0, 0.0]).expect("d").0 > apf.safe_distance_px);
        let zero = DVector::zeros(8);
        let d = desired_change(&state, &zero, &Disc, &[0, 1, 2, 3], &apf, 25.0);
        // Keypoints 1 and 2 end the link: pushed up (negative y), about
        // equally; keypoints 0 and 3 not at all.
        assert!(d[3] < -1.0 && d[5] < -1.0, "{d}");
        assert!((d[3] - d[5]).abs() < 0.3 * d[3].abs(), "{d}");
        assert_eq!((d[0], d[1], d[6], d[7]), (0.0, 0.0, 0.0, 0.0), "{d}");
        // Attraction alone without obstacles in range.
        let far = ApfConfig {
            safe_distance_px: 1.0,
            ..ApfConfig::default()
        };
        let e = DVector::from_vec(vec![10.0, -40.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let d = desired_change(&state, &e, &Disc, &[0, 1, 2, 3], &far, 25.0);
        assert_eq!((d[0], d[1]), (-10.0, 25.0));
    }
}
