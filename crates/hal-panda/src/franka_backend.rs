//! [`FrankaRobot`]: a Franka arm (Panda on FCI v5, FR3 on FCI v10) through
//! the pure-Rust client `franka-rs`, driven by the streaming velocity
//! interface. Feature `franka`.
//!
//! The controller sets velocity targets at its own rate; a control thread
//! runs franka-rs's externally driven joint-velocity loop
//! (`start_joint_velocity_control`: `read_once` waits for the robot's next
//! 1 kHz state, `write_once` answers it) and sends, every cycle, what the
//! shared [`VelocityStream`] returns: the target rate-limited to Franka's
//! velocity, acceleration and jerk limits, zeroed by the watchdog when the
//! controller goes quiet, never a NaN. The externally driven loop was
//! chosen over joint target control because the planner's servo commands
//! velocities, not positions, and because it lets this thread see each
//! state (for the read-out and the reflex reasons) and end the motion
//! itself once the arm is at rest.
//!
//! Every exit path ends at rest: [`VelocityRobot::stop`] decelerates within
//! the limits, holds zero until the measured velocities settle (at most
//! half a second) and ends the motion; dropping the robot stops it; a panic
//! in the controller stops refreshing the target, so the watchdog brings
//! the arm to rest within its deadline plus the braking time.

use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use franka::{
    FrankaError, JointVelocities, MoveControllerMode, MoveStatus, RealtimeConfig, Robot,
    RobotOptions,
};

use kspace_types::{
    DeviceError, JointLimits, JointReadout, StreamConfig, VelocityRobot, VelocityStream,
};

use crate::kinematics::{self, N_JOINTS};

/// How to reach and drive the arm.
#[derive(Debug, Clone, PartialEq)]
pub struct FrankaConfig {
    /// The control box's address (host name or IP), as for libfranka.
    pub host: String,
    /// Which joints (0-based) the velocity commands drive, in order.
    /// Default: the Panda's joints 2, 4 and 6.
    pub joints: Vec<usize>,
    /// No fresh target for this long: decelerate to rest, seconds.
    pub watchdog_secs: f64,
    /// Require a real-time kernel (libfranka's `Enforce`); off by default,
    /// since the watchdog and the rate limiter guard the arm anyway.
    pub realtime: bool,
    /// Clear a reflex left from an earlier session on connect
    /// (`automatic_error_recovery`). Only when the user asks for it.
    pub recover: bool,
    /// Joint torque collision thresholds, Nm (libfranka's example values).
    pub joint_collision_nm: [f64; 7],
    /// Cartesian force collision thresholds, N and Nm.
    pub cartesian_collision_n: [f64; 6],
    /// Longest time [`VelocityRobot::stop`] waits for rest, seconds.
    pub stop_timeout_secs: f64,
    /// Longest time connecting may take, the FCI handshake and the set-up
    /// commands included, seconds (franka-rs bounds the TCP connect at a
    /// second, but then waits for the handshake's answer without end).
    pub connect_timeout_secs: f64,
}

impl FrankaConfig {
    /// The defaults for the arm at `host`.
    pub fn new(host: &str) -> Self {
        Self {
            host: host.to_owned(),
            joints: vec![1, 3, 5],
            watchdog_secs: StreamConfig::default().watchdog_secs,
            realtime: false,
            recover: false,
            joint_collision_nm: [20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0],
            cartesian_collision_n: [20.0, 20.0, 20.0, 25.0, 25.0, 25.0],
            stop_timeout_secs: 3.0,
            connect_timeout_secs: 10.0,
        }
    }
}

/// The FCI's cycle, seconds.
const TICK_SECS: f64 = 0.001;

/// Share of the robot's acceleration limits the stream uses.
const ACCELERATION_MARGIN: f64 = 0.95;

/// Share of the robot's jerk limits the stream uses. When a command misses
/// its cycle the robot extrapolates the last one at frozen acceleration,
/// and the next command can then show up to twice the planned jerk: the
/// stream plans with less than half the limit so that one lost cycle in a
/// row (likely on a non-real-time kernel) stays legal.
const JERK_MARGIN: f64 = 0.45;

/// Every joint's measured |velocity| under this counts as at rest, rad/s.
const SETTLED_DQ_RAD_S: f64 = 0.01;

/// Longest the control thread holds zero velocity, after the commanded
/// stream reached rest, for the measured velocities to settle, seconds.
/// The arm's own impedance controller holds it after that.
const SETTLE_CAP_SECS: f64 = 0.5;

/// The FR3's joint velocity caps (libfranka 0.15's `computeUpperLimitsJointVelocity`
/// away from the position limits), rad/s.
const FR3_QDOT_MAX_RAD_S: [f64; N_JOINTS] = [2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26];

/// The limits the stream keeps, by the protocol the arm speaks: FCI v5 is
/// the Panda (FER, libfranka 0.9's table), anything newer the FR3 (10
/// rad/s^2 and 5,000 rad/s^3 on every joint). Velocities are capped at the
/// Panda's values for both, which the FR3 allows too.
fn limits_for(server_version: u16, joints: &[usize]) -> JointLimits {
    let (accel, jerk): (Vec<f64>, Vec<f64>) = if server_version <= 5 {
        joints
            .iter()
            .map(|&j| {
                (
                    kinematics::QDDOT_MAX_RAD_S2[j],
                    kinematics::QDDDOT_MAX_RAD_S3[j],
                )
            })
            .unzip()
    } else {
        joints
            .iter()
            .map(|&j| {
                (
                    franka::rate_limiting::MAX_JOINT_ACCELERATION[j],
                    franka::rate_limiting::MAX_JOINT_JERK[j],
                )
            })
            .unzip()
    };
    JointLimits::new(
        joints
            .iter()
            .map(|&j| kinematics::QDOT_MAX_RAD_S[j].min(FR3_QDOT_MAX_RAD_S[j]))
            .collect(),
        accel.iter().map(|a| a * ACCELERATION_MARGIN).collect(),
        jerk.iter().map(|j| j * JERK_MARGIN).collect(),
    )
    .expect("Franka's published limits are positive and finite")
}

/// What the control thread and the controller share.
struct Shared {
    stream: VelocityStream,
    /// Joint angles and velocities of the last state, rad and rad/s.
    q_rad: [f64; N_JOINTS],
    dq_rad_s: [f64; N_JOINTS],
    /// The first fault of the running motion (cleared by the next motion).
    fault: Option<DeviceError>,
    /// End the motion once the arm is at rest.
    finish: bool,
    /// The control thread is running a motion.
    running: bool,
    /// The largest |velocity| the arm reported per commanded joint.
    peak_dq_rad_s: Vec<f64>,
}

/// A Franka arm behind [`VelocityRobot`] and, for collection,
/// [`JointReadout`].
pub struct FrankaRobot {
    robot: Arc<Robot>,
    config: FrankaConfig,
    limits: JointLimits,
    shared: Arc<Mutex<Shared>>,
    thread: Option<JoinHandle<()>>,
    next_wake: Option<Instant>,
}

impl std::fmt::Debug for FrankaRobot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrankaRobot")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

/// The robot's own words for a failure, as a typed error.
fn device_error(context: &str, e: &FrankaError) -> DeviceError {
    match e {
        FrankaError::Network(m) => DeviceError::Fault(format!("{context}: connection lost: {m}")),
        FrankaError::Control(c) => {
            let reasons = c.last_motion_errors.names();
            let reflex = matches!(
                c.move_status,
                Some(MoveStatus::ReflexAborted | MoveStatus::EmergencyAborted)
            ) || !reasons.is_empty();
            let text = if reasons.is_empty() {
                format!("{context}: {}", c.message)
            } else {
                format!("{context}: {} ({})", c.message, reasons.join(", "))
            };
            if reflex {
                DeviceError::Reflex(text)
            } else {
                DeviceError::Fault(text)
            }
        }
        FrankaError::Realtime(m) => DeviceError::Unavailable(format!(
            "{context}: {m} (run on a real-time kernel, or leave real-time enforcement off)"
        )),
        other => DeviceError::Fault(format!("{context}: {other}")),
    }
}

fn lock(shared: &Mutex<Shared>) -> MutexGuard<'_, Shared> {
    // A panic while holding the lock cannot leave the stream half-updated
    // in a way that matters: every field is written whole.
    shared
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Connects, clears an old reflex when asked, sets the collision
/// behaviour and reads the first state: [`FrankaRobot::connect`]'s work,
/// on its connecting thread.
fn set_up(config: &FrankaConfig) -> Result<(Robot, franka::RobotState), DeviceError> {
    let realtime = if config.realtime {
        RealtimeConfig::Enforce
    } else {
        RealtimeConfig::Ignore
    };
    let robot = Robot::with_options(&config.host, RobotOptions::new(realtime)).map_err(|e| {
        DeviceError::Unavailable(format!(
            "cannot connect to the Franka arm at {}: {e}",
            config.host
        ))
    })?;
    if config.recover {
        robot
            .automatic_error_recovery()
            .map_err(|e| device_error("error recovery", &e))?;
    }
    let (j, c) = (config.joint_collision_nm, config.cartesian_collision_n);
    robot
        .set_collision_behavior(j, j, j, j, c, c, c, c)
        .map_err(|e| device_error("setting the collision behaviour", &e))?;
    let state = robot
        .read_once()
        .map_err(|e| device_error("reading the robot state", &e))?;
    Ok((robot, state))
}

impl FrankaRobot {
    /// Connects (franka-rs times out after a second when nothing answers
    /// at all; the handshake and set-up have `config.connect_timeout_secs`),
    /// clears an old reflex if `config.recover`, and sets the collision
    /// behaviour. The arm does not move until a target is set.
    ///
    /// # Errors
    /// [`DeviceError::Unavailable`] when the arm cannot be reached or
    /// refuses the connection; [`DeviceError::CommandRefused`] for a bad
    /// configuration; a fault from the set-up commands.
    pub fn connect(config: FrankaConfig) -> Result<Self, DeviceError> {
        if config.joints.is_empty()
            || config.joints.iter().any(|&j| j >= N_JOINTS)
            || (1..config.joints.len()).any(|i| config.joints[..i].contains(&config.joints[i]))
        {
            return Err(DeviceError::CommandRefused(format!(
                "joints {:?} must be distinct indices 0..7",
                config.joints
            )));
        }
        let timeout = config.connect_timeout_secs;
        if !(timeout.is_finite() && timeout > 0.0 && timeout <= 600.0) {
            return Err(DeviceError::CommandRefused(format!(
                "connect timeout {timeout} s must lie in (0, 600]"
            )));
        }
        // franka-rs waits for the handshake's answer (and for each set-up
        // command's) without a deadline: a host that accepts TCP on port
        // 1337 and never answers would hang here. The whole set-up runs
        // on a thread of its own; past the deadline it is left there (it
        // holds only its socket, and no motion was started).
        let (tx, rx) = std::sync::mpsc::channel();
        let setup = config.clone();
        std::thread::Builder::new()
            .name(format!("franka-connect {}", config.host))
            .spawn(move || {
                let _ = tx.send(set_up(&setup));
            })
            .map_err(|e| {
                DeviceError::Unavailable(format!("cannot start the connecting thread: {e}"))
            })?;
        let (robot, state) = match rx.recv_timeout(Duration::from_secs_f64(timeout)) {
            Ok(answer) => answer?,
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                return Err(DeviceError::Unavailable(format!(
                    "the Franka arm at {} accepted the connection but did not finish the FCI handshake and set-up within {timeout} s: is FCI enabled in Desk, and is this the robot's control box?",
                    config.host
                )));
            }
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                return Err(DeviceError::Unavailable(format!(
                    "connecting to the Franka arm at {} failed: the connecting thread ended without an answer",
                    config.host
                )));
            }
        };
        let limits = limits_for(robot.server_version(), &config.joints);
        let stream = VelocityStream::new(
            limits.clone(),
            StreamConfig {
                tick_secs: TICK_SECS,
                watchdog_secs: config.watchdog_secs,
            },
        )?;
        let n = config.joints.len();
        let shared = Shared {
            stream,
            q_rad: state.q,
            dq_rad_s: state.dq,
            fault: None,
            finish: false,
            running: false,
            peak_dq_rad_s: vec![0.0; n],
        };
        Ok(Self {
            robot: Arc::new(robot),
            config,
            limits,
            shared: Arc::new(Mutex::new(shared)),
            thread: None,
            next_wake: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &FrankaConfig {
        &self.config
    }

    /// The FCI protocol version the arm speaks (5: Panda, 10: FR3).
    pub fn server_version(&self) -> u16 {
        self.robot.server_version()
    }

    /// The largest |velocity| the arm reported for each commanded joint
    /// since connecting, rad/s.
    pub fn peak_velocity_rad_s(&self) -> Vec<f64> {
        lock(&self.shared).peak_dq_rad_s.clone()
    }

    /// How often the watchdog zeroed a stale target.
    pub fn watchdog_trips(&self) -> u64 {
        lock(&self.shared).stream.watchdog_trips()
    }

    /// The reported joint velocities of the last state, rad/s.
    pub fn joint_velocities_rad_s(&self) -> [f64; N_JOINTS] {
        lock(&self.shared).dq_rad_s
    }

    fn check_fault(&self) -> Result<(), DeviceError> {
        match lock(&self.shared).fault.take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    fn ensure_running(&mut self) -> Result<(), DeviceError> {
        if lock(&self.shared).running {
            return Ok(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        {
            let mut s = lock(&self.shared);
            s.finish = false;
            s.running = true;
        }
        let (robot, shared) = (Arc::clone(&self.robot), Arc::clone(&self.shared));
        let joints = self.config.joints.clone();
        let thread = std::thread::Builder::new()
            .name("franka-velocity-loop".into())
            .spawn(move || control_loop(&robot, &shared, &joints))
            .map_err(|e| DeviceError::Fault(format!("cannot start the control thread: {e}")))?;
        self.thread = Some(thread);
        Ok(())
    }
}

/// When a stopping motion may end. The stream at rest means zero is being
/// commanded; the motion ends once the arm has followed (every measured
/// velocity, uncommanded joints included, under [`SETTLED_DQ_RAD_S`]), or
/// after [`SETTLE_CAP_SECS`] at zero command, so that a stop returns with
/// the arm at rest and not merely commanded to it.
#[derive(Debug, Default)]
struct Settle {
    /// Robot cycles since the commanded stream came to rest on a stop.
    held_cycles: usize,
}

impl Settle {
    /// Whether to end the motion on this state: `stopping` when a stop was
    /// asked for and the stream is at rest, `dq` the measured velocities,
    /// `cycles` the robot cycles since the last state.
    fn finished(&mut self, stopping: bool, dq: &[f64], cycles: usize) -> bool {
        if !stopping {
            self.held_cycles = 0;
            return false;
        }
        self.held_cycles += cycles;
        let settled = dq.iter().all(|v| v.abs() < SETTLED_DQ_RAD_S);
        let capped = self.held_cycles as f64 * TICK_SECS >= SETTLE_CAP_SECS;
        if capped && !settled {
            tracing::warn!(
                "ending the motion with the arm still moving after {SETTLE_CAP_SECS} s at zero command: {dq:?} rad/s"
            );
        }
        settled || capped
    }
}

/// The control thread: one motion, until the controller asks to finish and
/// the arm is at rest (commanded and measured), or the robot or the
/// connection fails.
fn control_loop(robot: &Robot, shared: &Mutex<Shared>, joints: &[usize]) {
    let result = (|| -> Result<(), DeviceError> {
        let mut motion = robot
            .start_joint_velocity_control(MoveControllerMode::JointImpedance)
            .map_err(|e| device_error("starting the velocity motion", &e))?;
        let mut settle = Settle::default();
        loop {
            let (state, period) = motion
                .read_once()
                .map_err(|e| device_error("during the motion", &e))?;
            let mut dq = [0.0; N_JOINTS];
            let finished = {
                let mut s = lock(shared);
                s.q_rad = state.q;
                s.dq_rad_s = state.dq;
                for (k, &j) in joints.iter().enumerate() {
                    s.peak_dq_rad_s[k] = s.peak_dq_rad_s[k].max(state.dq[j].abs());
                }
                // One tick per robot cycle that passed: when this thread
                // missed a cycle the robot extrapolated the last command,
                // and the stream must be where the robot's timeline is.
                let cycles = (period.as_secs_f64() / TICK_SECS).round().clamp(1.0, 20.0) as usize;
                for _ in 1..cycles {
                    s.stream.tick(TICK_SECS);
                }
                let v = s.stream.tick(TICK_SECS);
                for (k, &j) in joints.iter().enumerate() {
                    dq[j] = v[k];
                }
                let stopping = s.finish && s.stream.at_rest();
                settle.finished(stopping, &state.dq, cycles)
            };
            let mut command = JointVelocities::new(dq);
            command.motion_finished = finished;
            motion
                .write_once(&command, None)
                .map_err(|e| device_error("sending the velocity command", &e))?;
            if finished {
                return Ok(());
            }
        }
    })();
    let mut s = lock(shared);
    s.running = false;
    // The stream's state belongs to the motion that ended: the next one
    // starts from rest (the robot's own motion start requires it).
    s.stream.reset_to_rest();
    if let Err(e) = result {
        tracing::error!("{e}");
        s.fault.get_or_insert(e);
    }
}

impl VelocityRobot for FrankaRobot {
    fn n_joints(&self) -> usize {
        self.config.joints.len()
    }

    fn joint_ids(&self) -> Vec<usize> {
        self.config.joints.clone()
    }

    fn limits(&self) -> JointLimits {
        self.limits.clone()
    }

    fn set_velocity_target(&mut self, qdot_rad_s: &[f64]) -> Result<(), DeviceError> {
        self.check_fault()?;
        lock(&self.shared).stream.set_target(qdot_rad_s)?;
        self.ensure_running()
    }

    fn advance(&mut self, duration_secs: f64) -> Result<(), DeviceError> {
        kspace_types::safety::check_duration(duration_secs)?;
        // Keep a steady period: wake `duration_secs` after the last wake,
        // or from now when the caller fell behind.
        let now = Instant::now();
        let step = Duration::from_secs_f64(duration_secs);
        let wake = match self.next_wake {
            Some(w) if w + step > now => w + step,
            _ => now + step,
        };
        std::thread::sleep(wake.saturating_duration_since(now));
        self.next_wake = Some(wake);
        self.check_fault()
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        {
            let mut s = lock(&self.shared);
            s.stream.request_stop();
            s.finish = true;
        }
        let deadline = Instant::now() + Duration::from_secs_f64(self.config.stop_timeout_secs);
        while lock(&self.shared).running {
            if Instant::now() > deadline {
                // Last resort: the robot's own stop command.
                let _ = self.robot.stop();
                return Err(DeviceError::Fault(format!(
                    "the arm did not come to rest within {} s; sent the robot's stop command",
                    self.config.stop_timeout_secs
                )));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.next_wake = None;
        self.check_fault()
    }
}

impl JointReadout for FrankaRobot {
    fn read_joints_rad(&mut self) -> Result<Vec<f64>, DeviceError> {
        {
            let s = lock(&self.shared);
            if s.running {
                return Ok(s.q_rad.to_vec());
            }
        }
        let state = self
            .robot
            .read_once()
            .map_err(|e| device_error("reading the robot state", &e))?;
        lock(&self.shared).q_rad = state.q;
        Ok(state.q.to_vec())
    }
}

impl Drop for FrankaRobot {
    fn drop(&mut self) {
        if let Err(e) = self.stop() {
            tracing::error!("stopping the Franka arm failed: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stop_ends_the_motion_only_once_the_measured_velocities_settle() {
        let mut settle = Settle::default();
        let moving = [0.0, 0.02, 0.0, -0.011, 0.0, 0.0, 0.0];
        let still = [0.0, 0.002, 0.0, -0.001, 0.0, 0.0, 0.009];
        // No stop asked for (or the stream still braking): never.
        assert!(!settle.finished(false, &still, 1));
        // Zero commanded but the arm still moving: hold.
        for _ in 0..100 {
            assert!(!settle.finished(true, &moving, 1));
        }
        assert!(settle.finished(true, &still, 1));
        // A new braking phase starts the count afresh.
        let mut settle = Settle::default();
        assert!(!settle.finished(true, &moving, 499));
        assert!(!settle.finished(false, &moving, 1));
        assert!(!settle.finished(true, &moving, 1));
        // The cap ends a motion that never settles (the arm's own
        // controller holds it from there).
        assert!(settle.finished(true, &moving, 499));
    }
}
