//! [`follow_path`]: the adaptive visual servoing loop.

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use kspace_types::{ImageState, KeypointCamera, StopGuard, VelocityRobot};

use crate::{JacobianEstimator, ServoConfig, ServoError};

/// One control step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepLog {
    /// Time since the run started, seconds.
    pub t_secs: f64,
    /// Target waypoint index (`None` during the exploratory initialisation).
    pub waypoint: Option<usize>,
    /// Norm of the feature error to the target, pixels.
    pub error_px: f64,
    /// Norm of the end effector's (last feature keypoint's) error, pixels.
    pub ee_error_px: f64,
    /// The feature error `s - s*`, pixels.
    pub error: Vec<f64>,
    /// The commanded joint velocities, rad/s.
    pub qdot_rad_s: Vec<f64>,
    /// The observed image state.
    pub state: ImageState,
}

/// Everything a run did.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RunLog {
    /// Every step, initialisation included.
    pub steps: Vec<StepLog>,
    /// Time each waypoint was reached, seconds.
    pub reached_secs: Vec<f64>,
    /// Waypoints in the path.
    pub n_waypoints: usize,
    /// Control periods the robot was held still because keypoints were
    /// missing or a frame was stale.
    pub held_frames: usize,
    /// The camera's delay the run used (configured, or estimated after
    /// the initialisation), seconds.
    pub camera_delay_secs: f64,
    /// Control periods in which the joint envelope slowed a joint.
    pub envelope_clamps: usize,
}

impl RunLog {
    /// Whether every waypoint, the goal included, was reached.
    pub fn succeeded(&self) -> bool {
        self.n_waypoints > 0 && self.reached_secs.len() == self.n_waypoints
    }

    /// The final feature error, pixels: the norm of the feature error at
    /// the last step that measured one (at the goal, or where the run
    /// stopped); NaN when no step did (a run that never saw the arm).
    pub fn final_error_px(&self) -> f64 {
        self.steps
            .iter()
            .rev()
            .find(|s| !s.error.is_empty())
            .map_or(f64::NAN, |s| s.error_px)
    }
}

/// A run that stopped early: why, and what it did until then. The robot
/// was commanded to stop.
#[derive(Debug, Clone, PartialEq)]
pub struct ServoFailure {
    /// Why.
    pub error: ServoError,
    /// The log until then.
    pub log: RunLog,
}

impl std::fmt::Display for ServoFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.error.fmt(f)
    }
}

impl std::error::Error for ServoFailure {}

/// Scales `qdot` uniformly so no joint exceeds its limit (direction kept).
///
/// # Errors
/// [`ServoError::Invalid`] for a non-finite velocity or mismatched lengths.
pub fn saturate(qdot: &[f64], limits_rad_s: &[f64]) -> Result<Vec<f64>, ServoError> {
    if qdot.len() != limits_rad_s.len() {
        return Err(ServoError::Invalid(format!(
            "{} velocities for {} limits",
            qdot.len(),
            limits_rad_s.len()
        )));
    }
    if qdot.iter().any(|v| !v.is_finite()) {
        return Err(ServoError::Invalid(format!(
            "non-finite joint velocity {qdot:?}"
        )));
    }
    let scale = qdot
        .iter()
        .zip(limits_rad_s)
        .map(|(v, l)| {
            if *l > 0.0 {
                v.abs() / l
            } else if *v == 0.0 {
                0.0
            } else {
                f64::INFINITY
            }
        })
        .fold(1.0, f64::max);
    if !scale.is_finite() {
        return Ok(vec![0.0; qdot.len()]);
    }
    Ok(qdot.iter().map(|v| v / scale).collect())
}

/// The controller's view of one observation: the feature vector.
pub(crate) fn features(state: &ImageState, keypoints: &[usize]) -> DVector<f64> {
    DVector::from_iterator(
        keypoints.len() * 2,
        keypoints.iter().flat_map(|&k| state.point(k)),
    )
}

/// State shared by the path follower and the APF baseline. It holds the
/// rig in a [`StopGuard`], so dropping it brings the robot to rest: every
/// exit path stops the robot, an early return and a panic included.
pub(crate) struct Loop<'r, R: VelocityRobot + KeypointCamera> {
    pub rig: StopGuard<'r, R>,
    pub cfg: ServoConfig,
    pub limits: Vec<f64>,
    pub est: JacobianEstimator,
    pub log: RunLog,
    pub t_secs: f64,
    /// Every period's command: its start (loop time) and joint velocity.
    commands: Vec<(f64, DVector<f64>)>,
    /// The last `jacobian_stride + 1` frames (loop time, features),
    /// unbroken by a hold.
    seen: std::collections::VecDeque<(f64, DVector<f64>)>,
    /// The initialisation's frames, for estimating the camera's delay.
    init_frames: Vec<(f64, DVector<f64>)>,
    /// How much older a frame is than its arrival: the camera's latency
    /// plus the arm's response lag, seconds.
    pub delay_secs: f64,
    /// Consecutive frames with missing keypoints or a stale time stamp.
    dropouts: usize,
    last_frame_secs: Option<f64>,
    /// Where the commands have taken the joints, from the envelope's start.
    reckoned_rad: Option<Vec<f64>>,
}

/// Delays tried when the camera's is estimated: 0 to 250 ms.
const DELAY_CANDIDATES_SECS: std::ops::RangeInclusive<u32> = 0..=25;
const DELAY_STEP_SECS: f64 = 0.01;

impl<'r, R: VelocityRobot + KeypointCamera> Loop<'r, R> {
    pub fn new(rig: &'r mut R, cfg: &ServoConfig, n_waypoints: usize) -> Result<Self, ServoError> {
        cfg.validate(rig.n_keypoints())?;
        let n = rig.n_joints();
        if let Some(e) = &cfg.envelope
            && e.start_rad.len() != n
        {
            return Err(ServoError::Invalid(format!(
                "the joint envelope has {} joints, the robot {n}",
                e.start_rad.len()
            )));
        }
        let limits = rig
            .velocity_limits_rad_s()
            .iter()
            .map(|l| l.min(cfg.max_speed_rad_s))
            .collect();
        let m = cfg.feature_keypoints.len() * 2;
        Ok(Self {
            est: JacobianEstimator::new(m, n, cfg.window, cfg.ridge),
            rig: StopGuard::new(rig),
            cfg: cfg.clone(),
            limits,
            log: RunLog {
                n_waypoints,
                ..RunLog::default()
            },
            t_secs: 0.0,
            commands: Vec::new(),
            seen: std::collections::VecDeque::new(),
            init_frames: Vec::new(),
            delay_secs: cfg.camera_delay_secs.unwrap_or(0.0),
            dropouts: 0,
            last_frame_secs: None,
            reckoned_rad: cfg.envelope.as_ref().map(|e| e.start_rad.clone()),
        })
    }

    /// `qdot` slowed, joint by joint, so that dead reckoning stays inside
    /// the envelope over the next period (a joint already outside may only
    /// come back).
    fn within_envelope(&mut self, qdot: Vec<f64>) -> Vec<f64> {
        let (Some(env), Some(at)) = (&self.cfg.envelope, &self.reckoned_rad) else {
            return qdot;
        };
        let dt = self.cfg.dt_secs();
        let mut clamped = false;
        let out = qdot
            .iter()
            .enumerate()
            .map(|(j, &v)| {
                let (Some(&q), Some(&lo), Some(&hi)) =
                    (at.get(j), env.low_rad.get(j), env.high_rad.get(j))
                else {
                    return v;
                };
                let w = v.clamp(((lo - q) / dt).min(0.0), ((hi - q) / dt).max(0.0));
                clamped |= w != v;
                w
            })
            .collect();
        if clamped {
            self.log.envelope_clamps += 1;
        }
        out
    }

    /// The joint displacement commanded over `[from, to]` (loop time).
    fn displacement(&self, from: f64, to: f64) -> DVector<f64> {
        let dt = self.cfg.dt_secs();
        let n = self.rig.n_joints();
        let mut d = DVector::zeros(n);
        // The commands are in time order and the spans asked for lie near
        // the end (every frame asks twice): skip those ended before `from`.
        let first = self
            .commands
            .iter()
            .rposition(|(t0, _)| t0 + dt <= from)
            .map_or(0, |i| i + 1);
        for (t0, qdot) in &self.commands[first..] {
            let overlap = (to.min(t0 + dt) - from.max(*t0)).max(0.0);
            if overlap > 0.0 {
                d += qdot * overlap;
            }
        }
        d
    }

    /// The features as they will be once the commands a frame cannot show
    /// yet (those of the last `delay_secs`) have acted, through the
    /// current Jacobian: a Smith predictor, model-free.
    pub fn predicted(&self, s: &DVector<f64>) -> DVector<f64> {
        if self.delay_secs <= 0.0 {
            return s.clone();
        }
        let pending = self.displacement(self.t_secs - self.delay_secs, self.t_secs);
        s + self.est.jacobian() * pending
    }

    /// Captures a frame; updates the Jacobian with the last command. A
    /// frame with missing keypoints, or not newer than the last one, holds
    /// the robot still for one period; more than `max_dropout_frames` in a
    /// row end the run.
    pub fn observe(&mut self) -> Result<(ImageState, DVector<f64>), ServoError> {
        loop {
            let obs = self.rig.capture().map_err(ServoError::from_device)?;
            let n_kp = self.rig.n_keypoints();
            if obs.keypoints_px.len() != n_kp {
                return Err(ServoError::Device(format!(
                    "the camera gave {} keypoints, it tracks {n_kp}",
                    obs.keypoints_px.len()
                )));
            }
            let fresh =
                obs.t_secs.is_finite() && self.last_frame_secs.is_none_or(|last| obs.t_secs > last);
            let state = obs.complete_state().filter(|_| fresh);
            if let Some(state) = state {
                self.dropouts = 0;
                self.last_frame_secs = Some(obs.t_secs);
                let s = features(&state, &self.cfg.feature_keypoints);
                self.learn(&s);
                return Ok((state, s));
            }
            self.dropouts += 1;
            let missing = obs.missing();
            if self.dropouts > self.cfg.max_dropout_frames {
                return Err(ServoError::LostTracking {
                    missing,
                    frames: self.dropouts,
                    t_secs: self.t_secs,
                });
            }
            tracing::debug!(
                "holding still at t = {:.2} s: {} (frame {} of at most {})",
                self.t_secs,
                if fresh {
                    format!("keypoints {missing:?} missing")
                } else {
                    format!("stale frame (t = {} s)", obs.t_secs)
                },
                self.dropouts,
                self.cfg.max_dropout_frames
            );
            self.hold()?;
        }
    }

    /// Feeds the estimator the features' change over the last
    /// `jacobian_stride` periods against the joint motion commanded over
    /// the same span of the arm's time (each frame shows the arm as it was
    /// `delay_secs` before it arrived): a longer baseline against the same
    /// detection noise, and commands paired with the motion they caused.
    fn learn(&mut self, s: &DVector<f64>) {
        if self.init_frames.len() < self.cfg.init_steps {
            self.init_frames.push((self.t_secs, s.clone()));
        }
        self.learn_at(self.t_secs, s);
    }

    /// [`Self::learn`] for a frame that arrived at loop time `t`.
    fn learn_at(&mut self, t: f64, s: &DVector<f64>) {
        let stride = self.cfg.jacobian_stride.max(1);
        self.seen.push_back((t, s.clone()));
        if self.seen.len() <= stride {
            return;
        }
        let Some((t_start, s_start)) = self.seen.pop_front() else {
            return;
        };
        let ds = s - &s_start;
        let dq = self.displacement(t_start - self.delay_secs, t - self.delay_secs);
        self.est.push(dq, ds);
    }

    /// The delay (of [`DELAY_CANDIDATES_SECS`]) under which the
    /// initialisation's frames fit a Jacobian best (least squared residual
    /// of `ds = J dq` over its stride samples).
    fn estimate_delay(&self) -> f64 {
        let stride = self.cfg.jacobian_stride.max(1);
        let frames = &self.init_frames;
        let (m, n) = self.est.jacobian().shape();
        let mut best = (f64::INFINITY, 0.0);
        for k in DELAY_CANDIDATES_SECS {
            let delay = f64::from(k) * DELAY_STEP_SECS;
            let pairs: Vec<(DVector<f64>, DVector<f64>)> = frames
                .windows(stride + 1)
                .map(|w| {
                    let (a, b) = (&w[0], &w[stride]);
                    (self.displacement(a.0 - delay, b.0 - delay), &b.1 - &a.1)
                })
                .collect();
            if pairs.len() < n {
                return self.delay_secs;
            }
            let mut est = JacobianEstimator::new(m, n, pairs.len(), self.cfg.ridge);
            for (dq, ds) in &pairs {
                est.push(dq.clone(), ds.clone());
            }
            let residual: f64 = pairs
                .iter()
                .map(|(dq, ds)| (ds - est.jacobian() * dq).norm_squared())
                .sum();
            if residual < best.0 {
                best = (residual, delay);
            }
        }
        best.1
    }

    /// Commands zero velocity for one period: the robot decelerates to
    /// rest. The Jacobian learns nothing from it.
    fn hold(&mut self) -> Result<(), ServoError> {
        let n = self.rig.n_joints();
        let dt = self.cfg.dt_secs();
        self.rig
            .command_velocity(&vec![0.0; n], dt)
            .map_err(ServoError::from_device)?;
        self.commands.push((self.t_secs, DVector::zeros(n)));
        self.seen.clear();
        self.t_secs += dt;
        self.log.held_frames += 1;
        Ok(())
    }

    /// Commands `qdot` (saturated) for one period; remembers it for the estimator.
    pub fn command(&mut self, qdot: &[f64]) -> Result<Vec<f64>, ServoError> {
        let q = saturate(qdot, &self.limits)?;
        let q = self.within_envelope(q);
        let dt = self.cfg.dt_secs();
        if let Some(at) = &mut self.reckoned_rad {
            for (a, v) in at.iter_mut().zip(&q) {
                *a += v * dt;
            }
        }
        self.rig
            .command_velocity(&q, dt)
            .map_err(ServoError::from_device)?;
        self.commands
            .push((self.t_secs, DVector::from_column_slice(&q)));
        self.t_secs += dt;
        Ok(q)
    }

    /// The exploratory sinusoids that seed the Jacobian.
    pub fn initialise(
        &mut self,
        on_step: &mut dyn FnMut(&StepLog, &R) -> Result<(), ServoError>,
    ) -> Result<(), ServoError> {
        let n = self.rig.n_joints();
        for k in 0..self.cfg.init_steps {
            let (state, _) = self.observe()?;
            let qdot: Vec<f64> = (0..n)
                .map(|j| {
                    let period = 12.0 + 7.0 * j as f64;
                    self.cfg.init_amplitude_rad_s
                        * (std::f64::consts::TAU * k as f64 / period + j as f64).sin()
                })
                .collect();
            let q = self.command(&qdot)?;
            self.record(None, &DVector::zeros(0), q, state, on_step)?;
        }
        if self.cfg.camera_delay_secs.is_none() {
            // Estimated from the exploration, then the window relearnt
            // under it.
            self.delay_secs = self.estimate_delay();
            tracing::debug!(
                "camera delay estimated at {:.0} ms",
                1000.0 * self.delay_secs
            );
            let frames = std::mem::take(&mut self.init_frames);
            self.est.flush();
            self.seen.clear();
            for (t, s) in &frames {
                self.learn_at(*t, s);
            }
            self.seen.clear();
            // Kept full, so later frames are not taken for exploration.
            self.init_frames = frames;
        }
        Ok(())
    }

    /// The damped pseudo-inverse of `J` after the conditioning check:
    /// `V diag(s / (s^2 + l^2)) U^T` with `l = damping * s_max`, which
    /// keeps poorly observed joint directions (a wrist that barely moves
    /// the features) from being driven hard.
    pub fn pinv(&self) -> Result<DMatrix<f64>, ServoError> {
        let condition = self.est.condition();
        if condition.is_nan() || condition > self.cfg.max_condition {
            return Err(ServoError::IllConditioned {
                condition,
                t_secs: self.t_secs,
            });
        }
        let svd = self.est.jacobian().clone().svd(true, true);
        let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
            return Err(ServoError::IllConditioned {
                condition: f64::INFINITY,
                t_secs: self.t_secs,
            });
        };
        let s_max = svd.singular_values.max();
        let l2 = (self.cfg.damping * s_max).powi(2);
        let inv = svd
            .singular_values
            .map(|s| if s > 0.0 { s / (s * s + l2) } else { 0.0 });
        Ok(v_t.transpose() * DMatrix::from_diagonal(&inv) * u.transpose())
    }

    /// Logs a step (`e` empty during initialisation) and shows it to `on_step`.
    pub fn record(
        &mut self,
        waypoint: Option<usize>,
        e: &DVector<f64>,
        qdot_rad_s: Vec<f64>,
        state: ImageState,
        on_step: &mut dyn FnMut(&StepLog, &R) -> Result<(), ServoError>,
    ) -> Result<(), ServoError> {
        let m = e.len();
        let step = StepLog {
            t_secs: self.t_secs,
            waypoint,
            error_px: if m == 0 { f64::NAN } else { e.norm() },
            ee_error_px: if m < 2 {
                f64::NAN
            } else {
                e.rows(m - 2, 2).norm()
            },
            error: e.iter().copied().collect(),
            qdot_rad_s,
            state,
        };
        on_step(&step, &self.rig)?;
        self.log.steps.push(step);
        Ok(())
    }

    /// Runs `body` on a loop over `rig`, brings the robot to rest, and
    /// returns the log, or the first error with the log until then: the
    /// frame shared by [`follow_path`] and [`crate::follow_apf`].
    pub fn drive(
        rig: &'r mut R,
        cfg: &ServoConfig,
        n_waypoints: usize,
        body: impl FnOnce(&mut Self) -> Result<(), ServoError>,
    ) -> Result<RunLog, ServoFailure> {
        let mut lp = Self::new(rig, cfg, n_waypoints).map_err(|error| ServoFailure {
            error,
            log: RunLog::default(),
        })?;
        let result = body(&mut lp).and_then(|()| lp.stop());
        lp.log.camera_delay_secs = lp.delay_secs;
        let log = std::mem::take(&mut lp.log);
        match result {
            Ok(()) => Ok(log),
            Err(error) => Err(ServoFailure { error, log }),
        }
    }

    /// Brings the robot to rest now and reports a failure to do so
    /// (dropping the loop stops it again, harmlessly).
    pub fn stop(&mut self) -> Result<(), ServoError> {
        self.rig
            .stop()
            .map_err(|e| ServoError::Device(format!("stopping the robot failed: {e}")))
    }
}

/// Feature targets with straight-line steps inserted wherever one feature
/// keypoint would move more than `max_shift_px` between two (0: none).
/// The inserted targets lie on the segment between two path states, so
/// inside the region the planner's swept edge check cleared. Each target
/// comes with the index of the path state it leads to and whether it is
/// that state.
pub fn densify(targets: &[DVector<f64>], max_shift_px: f64) -> Vec<(DVector<f64>, usize, bool)> {
    let Some(first) = targets.first() else {
        return Vec::new();
    };
    let mut out = vec![(first.clone(), 0, true)];
    for (i, pair) in targets.windows(2).enumerate() {
        let d = &pair[1] - &pair[0];
        let shift = d
            .as_slice()
            .chunks(2)
            .map(|c| c[0].hypot(c.get(1).copied().unwrap_or(0.0)))
            .fold(0.0, f64::max);
        let steps = if max_shift_px > 0.0 && shift.is_finite() {
            ((shift / max_shift_px).ceil() as usize).clamp(1, 1000)
        } else {
            1
        };
        for k in 1..=steps {
            out.push((&pair[0] + &d * (k as f64 / steps as f64), i + 1, k == steps));
        }
    }
    out
}

/// Follows `path` (image states, start to goal) with adaptive visual
/// servoing. `on_step` sees every step and the rig (a simulator uses it to
/// judge collisions from ground truth); an error from it stops the run.
///
/// # Errors
/// [`ServoFailure`] with the reason and the log; the robot is stopped.
pub fn follow_path<R: VelocityRobot + KeypointCamera>(
    rig: &mut R,
    path: &[ImageState],
    cfg: &ServoConfig,
    mut on_step: impl FnMut(&StepLog, &R) -> Result<(), ServoError>,
) -> Result<RunLog, ServoFailure> {
    // Debug, not info: a study makes thousands.
    let _span = tracing::debug_span!("servo", waypoints = path.len()).entered();
    Loop::drive(rig, cfg, path.len(), |lp| run_path(lp, path, &mut on_step))
}

fn run_path<R: VelocityRobot + KeypointCamera>(
    lp: &mut Loop<'_, R>,
    path: &[ImageState],
    on_step: &mut dyn FnMut(&StepLog, &R) -> Result<(), ServoError>,
) -> Result<(), ServoError> {
    if path.is_empty() {
        return Err(ServoError::Invalid("empty path".into()));
    }
    let n_kp = lp.rig.n_keypoints();
    if let Some(i) = path.iter().position(|s| s.n_keypoints() != n_kp) {
        return Err(ServoError::Invalid(format!(
            "waypoint {i} has {} keypoints, the camera gives {n_kp}",
            path[i].n_keypoints()
        )));
    }
    let targets = densify(
        &path
            .iter()
            .map(|s| features(s, &lp.cfg.feature_keypoints))
            .collect::<Vec<_>>(),
        lp.cfg.densify_px,
    );
    lp.initialise(on_step)?;
    let m = targets[0].0.len();
    let mut w = 0;
    let mut progress = Progress::new(lp.t_secs);
    loop {
        let (state, s) = lp.observe()?;
        // Where the features are headed once the commands in flight have
        // acted; the goal itself is judged on what is seen.
        let ahead = lp.predicted(&s);
        let mut e = &s - &targets[w].0;
        loop {
            let last = w + 1 == targets.len();
            let tol = if last {
                lp.cfg.goal_tolerance_px
            } else {
                lp.cfg.waypoint_tolerance_px
            };
            let judged = if last { &s } else { &ahead };
            if (judged - &targets[w].0).norm() >= tol {
                break;
            }
            let (_, original, is_waypoint) = targets[w];
            if is_waypoint {
                lp.log.reached_secs.push(lp.t_secs);
            }
            if last {
                let zero = vec![0.0; lp.rig.n_joints()];
                return lp.record(Some(original), &e, zero, state, on_step);
            }
            w += 1;
            if targets[w].1 != original {
                lp.est.flush();
            }
            e = &s - &targets[w].0;
            progress = Progress::new(lp.t_secs);
        }
        progress.check(&lp.cfg, lp.t_secs, e.norm(), targets[w].1)?;
        let pinv = lp.pinv()?;
        let sat = lp.cfg.saturation_px;
        let e_ahead = &ahead - &targets[w].0;
        let driven = DVector::from_iterator(
            m,
            e_ahead
                .iter()
                .enumerate()
                .map(|(i, v)| lp.cfg.gain(i) * v.clamp(-sat, sat)),
        );
        let qdot: Vec<f64> = (pinv * driven).iter().copied().collect();
        let q = lp.command(&qdot)?;
        lp.record(Some(targets[w].1), &e, q, state, on_step)?;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An error past three times its best (or the waypoint tolerance) for
    /// a second is a run-away; a shorter excursion, or a smaller rise, is
    /// the servo adapting; ratio 0 turns the rule off.
    #[test]
    fn an_error_that_stays_past_the_bound_runs_away() {
        let cfg = ServoConfig::default();
        let steps = |p: &mut Progress, from: usize, to: usize, e: f64, c: &ServoConfig| {
            (from..to).try_for_each(|i| p.check(c, 0.1 * i as f64, e, 2))
        };
        let mut p = Progress::new(0.0);
        p.check(&cfg, 0.0, 40.0, 2).expect("first");
        // 2.5 times the best for 3 s; then 4 times for 0.9 s, back, again.
        steps(&mut p, 1, 31, 100.0, &cfg).expect("below the bound");
        steps(&mut p, 31, 40, 160.0, &cfg).expect("too short");
        steps(&mut p, 40, 41, 100.0, &cfg).expect("back under");
        let Err(ServoError::RanAway {
            waypoint: 2,
            best_px,
            secs,
            ..
        }) = steps(&mut p, 41, 60, 160.0, &cfg)
        else {
            panic!("must run away");
        };
        assert_eq!(best_px, 40.0);
        assert!((1.0..1.11).contains(&secs), "{secs}");
        // The bound is at least three times the waypoint tolerance.
        let mut p = Progress::new(0.0);
        steps(&mut p, 0, 1, 5.0, &cfg).expect("first");
        steps(&mut p, 1, 40, 70.0, &cfg).expect("under 75 px");
        // Off: only the divergence rule, after its 15 s.
        let off = ServoConfig {
            runaway_ratio: 0.0,
            ..ServoConfig::default()
        };
        let mut p = Progress::new(0.0);
        steps(&mut p, 0, 1, 40.0, &off).expect("first");
        let Err(ServoError::Diverged { secs, .. }) = steps(&mut p, 1, 200, 400.0, &off) else {
            panic!("must diverge");
        };
        assert!(secs > off.divergence_secs);
    }

    #[test]
    fn densify_inserts_straight_steps_and_keeps_the_waypoints() {
        // Two features' points; the second waypoint moves one by 50 px.
        let a = DVector::from_vec(vec![0.0, 0.0, 10.0, 10.0]);
        let b = DVector::from_vec(vec![30.0, 40.0, 10.0, 10.0]);
        let c = DVector::from_vec(vec![35.0, 40.0, 10.0, 10.0]);
        let out = densify(&[a.clone(), b.clone(), c.clone()], 20.0);
        // 50 px in steps of at most 20: three; then 5 px: one.
        assert_eq!(out.len(), 1 + 3 + 1);
        let originals: Vec<(usize, bool)> = out.iter().map(|t| (t.1, t.2)).collect();
        assert_eq!(
            originals,
            [(0, true), (1, false), (1, false), (1, true), (2, true)]
        );
        assert_eq!(out[3].0, b);
        assert_eq!(out[4].0, c);
        assert!((&out[1].0 - DVector::from_vec(vec![10.0, 40.0 / 3.0, 10.0, 10.0])).norm() < 1e-9);
        // Off: the waypoints as they are.
        assert_eq!(densify(&[a, b, c], 0.0).len(), 3);
    }
}

/// The stop rule both controllers share while they drive towards one
/// target: an error above `runaway_ratio` times the best (or the waypoint
/// tolerance, if larger) for `runaway_secs` is a run-away; no better error
/// for `divergence_secs` while the error is `divergence_ratio` times the
/// best is divergence; longer than
/// `waypoint_timeout_secs` on the target, or past `total_timeout_secs`, is
/// a timeout.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Progress {
    start_secs: f64,
    best_px: f64,
    best_secs: f64,
    /// Since when the error has been past the run-away bound.
    over_since: Option<f64>,
}

impl Progress {
    /// Starts on a target at `t_secs`.
    pub(crate) fn new(t_secs: f64) -> Self {
        Self {
            start_secs: t_secs,
            best_px: f64::INFINITY,
            best_secs: t_secs,
            over_since: None,
        }
    }

    /// Notes the error `error_px` at `t_secs` on (the original) waypoint
    /// `waypoint`.
    ///
    /// # Errors
    /// [`ServoError::RanAway`], [`ServoError::Diverged`] or
    /// [`ServoError::Timeout`] by the rule.
    pub(crate) fn check(
        &mut self,
        cfg: &ServoConfig,
        t_secs: f64,
        error_px: f64,
        waypoint: usize,
    ) -> Result<(), ServoError> {
        if error_px < self.best_px {
            (self.best_px, self.best_secs) = (error_px, t_secs);
        }
        let bound = cfg.runaway_ratio * self.best_px.max(cfg.waypoint_tolerance_px);
        if cfg.runaway_ratio > 0.0 && error_px > bound {
            let since = *self.over_since.get_or_insert(t_secs);
            if t_secs - since >= cfg.runaway_secs {
                return Err(ServoError::RanAway {
                    waypoint,
                    error_px,
                    best_px: self.best_px,
                    secs: t_secs - since,
                });
            }
        } else {
            self.over_since = None;
        }
        let since_best = t_secs - self.best_secs;
        if since_best > cfg.divergence_secs && error_px > cfg.divergence_ratio * self.best_px {
            return Err(ServoError::Diverged {
                waypoint,
                error_px,
                best_px: self.best_px,
                secs: since_best,
            });
        }
        if t_secs - self.start_secs > cfg.waypoint_timeout_secs || t_secs > cfg.total_timeout_secs {
            return Err(ServoError::Timeout {
                waypoint,
                secs: t_secs - self.start_secs,
                error_px,
            });
        }
        Ok(())
    }
}
