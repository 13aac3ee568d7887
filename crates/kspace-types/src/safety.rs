//! The robot side of the streaming velocity interface: per-joint
//! velocity, acceleration and jerk limits, a rate limiter that keeps every
//! tick within them, and a watchdog that brings the robot to rest when the
//! controller stops sending targets.
//!
//! A controller sets joint-velocity *targets* at its own rate (10-30 Hz);
//! the robot's own loop (1 kHz on a real arm's control box, and in the
//! simulator) calls [`VelocityStream::tick`] once per cycle and sends what
//! it returns. The simulators and the hardware backends run this same
//! code, so what a test shows of one holds for the others.

use crate::DeviceError;

/// Per-joint motion limits of the commanded joints.
///
/// **Invariant:** all three vectors have one entry per commanded joint;
/// velocities are finite and positive; accelerations and jerks are
/// positive (infinite for an ideal robot that follows any step).
#[derive(Debug, Clone, PartialEq)]
pub struct JointLimits {
    velocity_rad_s: Vec<f64>,
    acceleration_rad_s2: Vec<f64>,
    jerk_rad_s3: Vec<f64>,
}

impl JointLimits {
    /// Limits from per-joint vectors.
    ///
    /// # Errors
    /// [`DeviceError::CommandRefused`] for mismatched lengths, no joints,
    /// or a limit that is not positive (velocities must also be finite).
    pub fn new(
        velocity_rad_s: Vec<f64>,
        acceleration_rad_s2: Vec<f64>,
        jerk_rad_s3: Vec<f64>,
    ) -> Result<Self, DeviceError> {
        let n = velocity_rad_s.len();
        if n == 0 || acceleration_rad_s2.len() != n || jerk_rad_s3.len() != n {
            return Err(DeviceError::CommandRefused(format!(
                "joint limits need one velocity, acceleration and jerk per joint, got {}, {} and {}",
                n,
                acceleration_rad_s2.len(),
                jerk_rad_s3.len()
            )));
        }
        if let Some(v) = velocity_rad_s
            .iter()
            .find(|v| !(v.is_finite() && **v > 0.0))
        {
            return Err(DeviceError::CommandRefused(format!(
                "velocity limit {v} rad/s must be finite and positive"
            )));
        }
        if let Some(v) = acceleration_rad_s2
            .iter()
            .chain(&jerk_rad_s3)
            .find(|v| v.is_nan() || **v <= 0.0)
        {
            return Err(DeviceError::CommandRefused(format!(
                "acceleration and jerk limits must be positive, got {v}"
            )));
        }
        Ok(Self {
            velocity_rad_s,
            acceleration_rad_s2,
            jerk_rad_s3,
        })
    }

    /// An ideal robot: velocity limits only, any step followed at once.
    ///
    /// # Errors
    /// As [`JointLimits::new`].
    pub fn velocity_only(velocity_rad_s: Vec<f64>) -> Result<Self, DeviceError> {
        let n = velocity_rad_s.len();
        Self::new(
            velocity_rad_s,
            vec![f64::INFINITY; n],
            vec![f64::INFINITY; n],
        )
    }

    /// Number of joints.
    pub fn n_joints(&self) -> usize {
        self.velocity_rad_s.len()
    }

    /// Largest |velocity| per joint, rad/s.
    pub fn velocity_rad_s(&self) -> &[f64] {
        &self.velocity_rad_s
    }

    /// Largest |acceleration| per joint, rad/s^2.
    pub fn acceleration_rad_s2(&self) -> &[f64] {
        &self.acceleration_rad_s2
    }

    /// Largest |jerk| per joint, rad/s^3.
    pub fn jerk_rad_s3(&self) -> &[f64] {
        &self.jerk_rad_s3
    }

    /// Checks a velocity target: one finite value per joint, within the
    /// velocity limits.
    ///
    /// # Errors
    /// [`DeviceError::CommandRefused`] naming the first bad value.
    pub fn check_target(&self, qdot_rad_s: &[f64]) -> Result<(), DeviceError> {
        let n = self.n_joints();
        if qdot_rad_s.len() != n {
            return Err(DeviceError::CommandRefused(format!(
                "expected {n} joint velocities, got {}",
                qdot_rad_s.len()
            )));
        }
        for (i, (&v, &l)) in qdot_rad_s.iter().zip(&self.velocity_rad_s).enumerate() {
            if !v.is_finite() {
                return Err(DeviceError::CommandRefused(format!(
                    "velocity {v} of commanded joint {i} is not finite"
                )));
            }
            if v.abs() > l + 1e-12 {
                return Err(DeviceError::CommandRefused(format!(
                    "velocity {v} rad/s of commanded joint {i} exceeds its limit {l} rad/s"
                )));
            }
        }
        Ok(())
    }
}

/// Checks a duration given to [`crate::VelocityRobot::advance`].
///
/// # Errors
/// [`DeviceError::CommandRefused`] for a negative or non-finite duration.
pub fn check_duration(duration_secs: f64) -> Result<(), DeviceError> {
    if duration_secs.is_finite() && duration_secs >= 0.0 {
        Ok(())
    } else {
        Err(DeviceError::CommandRefused(format!(
            "duration {duration_secs} s must be finite and >= 0"
        )))
    }
}

/// Timing of the robot-side loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamConfig {
    /// Period of the robot's own loop, seconds (1 ms on a 1 kHz control
    /// box).
    pub tick_secs: f64,
    /// With no fresh target for longer than this, the target becomes zero
    /// and the robot decelerates within its limits, seconds.
    pub watchdog_secs: f64,
}

impl Default for StreamConfig {
    fn default() -> Self {
        Self {
            tick_secs: 0.001,
            watchdog_secs: 0.1,
        }
    }
}

/// The robot-side loop's state: the latest target, its age, and the
/// velocity and acceleration last sent.
///
/// **Invariant:** every velocity [`VelocityStream::tick`] returns is
/// finite, within the velocity limits, and differs from the previous one
/// by at most the acceleration limit times the tick, whose own change is
/// at most the jerk limit times the tick (property-tested).
#[derive(Debug, Clone)]
pub struct VelocityStream {
    limits: JointLimits,
    config: StreamConfig,
    target: Vec<f64>,
    target_age_secs: f64,
    velocity: Vec<f64>,
    acceleration: Vec<f64>,
    watchdog_trips: u64,
    tripped: bool,
}

impl VelocityStream {
    /// A stream at rest with a zero target.
    ///
    /// # Errors
    /// [`DeviceError::CommandRefused`] for a tick or watchdog that is not
    /// finite and positive.
    pub fn new(limits: JointLimits, config: StreamConfig) -> Result<Self, DeviceError> {
        for (name, v) in [
            ("tick_secs", config.tick_secs),
            ("watchdog_secs", config.watchdog_secs),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(DeviceError::CommandRefused(format!(
                    "{name} = {v} must be finite and positive"
                )));
            }
        }
        let n = limits.n_joints();
        Ok(Self {
            limits,
            config,
            target: vec![0.0; n],
            target_age_secs: 0.0,
            velocity: vec![0.0; n],
            acceleration: vec![0.0; n],
            watchdog_trips: 0,
            tripped: false,
        })
    }

    /// The limits.
    pub fn limits(&self) -> &JointLimits {
        &self.limits
    }

    /// The timing.
    pub fn config(&self) -> &StreamConfig {
        &self.config
    }

    /// Sets a fresh target (and resets the watchdog).
    ///
    /// # Errors
    /// [`DeviceError::CommandRefused`] for a wrong length, non-finite or
    /// over-limit target; the previous target is then replaced by zero, so
    /// the robot decelerates to rest.
    pub fn set_target(&mut self, qdot_rad_s: &[f64]) -> Result<(), DeviceError> {
        if let Err(e) = self.limits.check_target(qdot_rad_s) {
            self.target.iter_mut().for_each(|t| *t = 0.0);
            return Err(e);
        }
        self.target.copy_from_slice(qdot_rad_s);
        self.target_age_secs = 0.0;
        self.tripped = false;
        Ok(())
    }

    /// Sets the target to zero: the robot decelerates to rest.
    pub fn request_stop(&mut self) {
        self.target.iter_mut().for_each(|t| *t = 0.0);
    }

    /// Puts the stream at rest with a zero target, as at the start of a
    /// new motion; the watchdog's trip count is kept.
    pub fn reset_to_rest(&mut self) {
        self.target.iter_mut().for_each(|t| *t = 0.0);
        self.velocity.iter_mut().for_each(|v| *v = 0.0);
        self.acceleration.iter_mut().for_each(|a| *a = 0.0);
        self.target_age_secs = 0.0;
        self.tripped = false;
    }

    /// The current target, rad/s.
    pub fn target(&self) -> &[f64] {
        &self.target
    }

    /// The velocity last returned by [`VelocityStream::tick`], rad/s.
    pub fn velocity(&self) -> &[f64] {
        &self.velocity
    }

    /// The acceleration of the last tick, rad/s^2.
    pub fn acceleration(&self) -> &[f64] {
        &self.acceleration
    }

    /// How often the watchdog zeroed a stale target.
    pub fn watchdog_trips(&self) -> u64 {
        self.watchdog_trips
    }

    /// Whether the watchdog zeroed the current target (no fresh one since).
    pub fn watchdog_tripped(&self) -> bool {
        self.tripped
    }

    /// Whether the robot is at rest (every joint below 1e-9 rad/s and not
    /// accelerating).
    pub fn at_rest(&self) -> bool {
        self.velocity
            .iter()
            .chain(&self.acceleration)
            .all(|v| v.abs() < 1e-9)
    }

    /// One cycle of the robot's loop lasting `dt_secs` (normally
    /// `config().tick_secs`; a simulator may pass a shorter remainder):
    /// ages the target, trips the watchdog, and returns the rate-limited
    /// velocity to send.
    pub fn tick(&mut self, dt_secs: f64) -> &[f64] {
        if !(dt_secs.is_finite() && dt_secs > 0.0) {
            return &self.velocity;
        }
        self.target_age_secs += dt_secs;
        if self.target_age_secs > self.config.watchdog_secs + 1e-9
            && !self.tripped
            && self.target.iter().any(|t| *t != 0.0)
        {
            self.tripped = true;
            self.watchdog_trips += 1;
            self.request_stop();
            tracing::warn!(
                "no velocity target for {:.0} ms: decelerating to rest",
                self.target_age_secs * 1e3
            );
        }
        for j in 0..self.velocity.len() {
            let (v, a) = limit_rate(
                self.limits.velocity_rad_s[j],
                self.limits.acceleration_rad_s2[j],
                self.limits.jerk_rad_s3[j],
                self.target[j],
                self.velocity[j],
                self.acceleration[j],
                dt_secs,
            );
            // Never a NaN or inf to the hardware: the inputs are validated,
            // so this only guards against a bug; rest is the safe answer.
            if v.is_finite() && a.is_finite() {
                self.velocity[j] = v;
                self.acceleration[j] = a;
            } else {
                self.velocity[j] = 0.0;
                self.acceleration[j] = 0.0;
            }
        }
        if self.at_rest() {
            // Snap tiny residues to exact rest.
            self.velocity.iter_mut().for_each(|v| *v = 0.0);
            self.acceleration.iter_mut().for_each(|a| *a = 0.0);
        }
        &self.velocity
    }
}

/// One joint's rate limiting over `dt`: the `limitRate` of the arm
/// vendors' C++ clients for joint
/// velocities (jerk, then acceleration, then velocity bounds that let the
/// acceleration reach zero exactly at the velocity limit), with the
/// acceleration goal shaped so the velocity settles on the target instead
/// of overshooting it (by less than `j_max dt^2`). Returns the new velocity and acceleration.
fn limit_rate(
    v_max: f64,
    a_max: f64,
    j_max: f64,
    target: f64,
    last_v: f64,
    last_a: f64,
    dt: f64,
) -> (f64, f64) {
    let target = target.clamp(-v_max, v_max);
    if !(a_max.is_finite() && j_max.is_finite()) {
        // An ideal robot follows any step within the velocity limit.
        return (target, (target - last_v) / dt);
    }
    let e = target - last_v;
    // The acceleration that still lets a jerk-limited ramp to zero land on
    // the target, or the one that lands this tick when that is smaller.
    // Ramping an acceleration `a` down to zero at the jerk limit, one tick
    // at a time, gains a^2 / (2 j) + a dt / 2 of velocity: solve for `a`.
    let ramp = j_max * ((dt * dt / 4.0 + 2.0 * e.abs() / j_max).sqrt() - dt / 2.0);
    let a_goal = e.signum() * (e.abs() / dt).min(ramp).min(a_max);
    let jerk = ((a_goal - last_a) / dt).clamp(-j_max, j_max);
    let mut a = last_a + jerk * dt;
    let safe_max = ((j_max / a_max) * (v_max - last_v)).min(a_max);
    let safe_min = ((j_max / a_max) * (-v_max - last_v)).max(-a_max);
    a = a.clamp(safe_min.min(safe_max), safe_max.max(safe_min));
    let v = (last_v + a * dt).clamp(-v_max, v_max);
    (v, a)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm_like() -> JointLimits {
        JointLimits::new(vec![2.175, 2.61], vec![7.5, 20.0], vec![3750.0, 10_000.0])
            .expect("valid limits")
    }

    #[test]
    fn a_step_target_is_reached_without_overshoot() {
        let mut s = VelocityStream::new(arm_like(), StreamConfig::default()).expect("valid");
        let mut peak = [0.0_f64; 2];
        for k in 0..400 {
            if k % 50 == 0 {
                // A controller refreshes its target well within the watchdog.
                s.set_target(&[1.0, -2.0]).expect("within limits");
            }
            let v = s.tick(0.001);
            peak[0] = peak[0].max(v[0]);
            peak[1] = peak[1].min(v[1]);
        }
        assert!((s.velocity()[0] - 1.0).abs() < 1e-6, "{:?}", s.velocity());
        assert!((s.velocity()[1] + 2.0).abs() < 1e-6, "{:?}", s.velocity());
        // Overshoot stays below one tick's worth of jerk (j dt^2 = 3.75e-3).
        assert!(peak[0] <= 1.0 + 1e-3 && peak[1] >= -2.0 - 1e-3, "{peak:?}");
    }

    #[test]
    fn a_step_takes_as_long_as_the_acceleration_limit_says() {
        let mut s = VelocityStream::new(arm_like(), StreamConfig::default()).expect("valid");
        s.set_target(&[1.0, 0.0]).expect("within limits");
        // 1 rad/s at 7.5 rad/s^2 takes at least 133 ms.
        for _ in 0..120 {
            s.tick(0.001);
        }
        assert!(s.velocity()[0] < 0.95, "{:?}", s.velocity());
    }

    #[test]
    fn the_watchdog_zeroes_a_stale_target() {
        let mut s = VelocityStream::new(arm_like(), StreamConfig::default()).expect("valid");
        s.set_target(&[0.5, 0.5]).expect("within limits");
        for _ in 0..100 {
            s.tick(0.001);
        }
        assert!(!s.watchdog_tripped(), "100 ms is within the deadline");
        for _ in 0..400 {
            s.tick(0.001);
        }
        assert!(s.watchdog_tripped());
        assert_eq!(s.watchdog_trips(), 1);
        assert!(s.at_rest(), "{:?}", s.velocity());
        s.set_target(&[0.1, 0.0]).expect("within limits");
        assert!(!s.watchdog_tripped(), "a fresh target re-arms it");
        s.tick(0.001);
        s.reset_to_rest();
        assert!(s.at_rest() && s.target() == [0.0, 0.0]);
        assert_eq!(s.watchdog_trips(), 1, "a reset keeps the count");
    }

    #[test]
    fn a_bad_target_is_refused_and_zeroes_the_old_one() {
        let mut s = VelocityStream::new(arm_like(), StreamConfig::default()).expect("valid");
        s.set_target(&[0.5, 0.5]).expect("within limits");
        assert!(s.set_target(&[f64::NAN, 0.0]).is_err());
        assert!(s.set_target(&[3.0, 0.0]).is_err());
        assert!(s.set_target(&[0.0]).is_err());
        assert_eq!(s.target(), &[0.0, 0.0]);
    }

    #[test]
    fn an_ideal_robot_follows_a_step_at_once() {
        let lim = JointLimits::velocity_only(vec![1.0]).expect("valid");
        let mut s = VelocityStream::new(lim, StreamConfig::default()).expect("valid");
        s.set_target(&[0.7]).expect("within limits");
        assert_eq!(s.tick(0.001), &[0.7]);
    }

    #[test]
    fn bad_limits_are_refused() {
        assert!(JointLimits::new(vec![1.0], vec![1.0, 2.0], vec![1.0]).is_err());
        assert!(JointLimits::new(vec![f64::INFINITY], vec![1.0], vec![1.0]).is_err());
        assert!(JointLimits::new(vec![1.0], vec![0.0], vec![1.0]).is_err());
        assert!(JointLimits::new(vec![], vec![], vec![]).is_err());
    }
}
