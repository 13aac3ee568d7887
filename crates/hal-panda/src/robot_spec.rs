//! [`RobotSpec`]: which robot a command drives (`sim`, `softarm` or
//! `franka:HOST`), and
//! [`check_motion`]: a short out-and-back motion through the streaming
//! interface that proves a robot moves, stops, and keeps its limits.

use std::time::Instant;

use kspace_types::{DeviceError, VelocityRobot};

/// A robot named on the command line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RobotSpec {
    /// The embedded simulated Panda.
    Sim,
    /// The simulated soft continuum arm in MuJoCo, seen through its
    /// markers (`kspace-sim`'s feature `softarm`).
    SoftArm,
    /// A Franka arm at this host (optionally `HOST:PORT`), through
    /// feature `franka`.
    Franka(String),
}

impl std::str::FromStr for RobotSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.split_once(':') {
            None if s == "sim" => Ok(Self::Sim),
            None if s == "softarm" => Ok(Self::SoftArm),
            Some(("franka", host)) if !host.is_empty() => Ok(Self::Franka(host.to_owned())),
            _ => Err(format!(
                "unknown robot {s:?}: use `sim`, `softarm` or `franka:HOST` (for example franka:172.16.0.2)"
            )),
        }
    }
}

impl std::fmt::Display for RobotSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Sim => f.write_str("sim"),
            Self::SoftArm => f.write_str("softarm"),
            Self::Franka(host) => write!(f, "franka:{host}"),
        }
    }
}

/// What [`check_motion`] saw.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionCheck {
    /// Control periods sent.
    pub n_periods: usize,
    /// Wall-clock seconds the motion took (simulated robots: near zero).
    pub wall_secs: f64,
}

/// Moves every commanded joint out at `speed_rad_s` (capped at 10 % of
/// its limit) for `secs`, back for as long, at 20 Hz, then stops. Any
/// error stops the robot and is returned.
///
/// # Errors
/// The robot's first refusal or fault.
pub fn check_motion(
    robot: &mut dyn VelocityRobot,
    speed_rad_s: f64,
    secs: f64,
) -> Result<MotionCheck, DeviceError> {
    let dt = 0.05;
    let limits = robot.velocity_limits_rad_s();
    let n_periods = (secs / dt).ceil() as usize;
    let t = Instant::now();
    let mut guard = kspace_types::StopGuard::new(robot);
    for k in 0..2 * n_periods {
        let sign = if k < n_periods { 1.0 } else { -1.0 };
        let target: Vec<f64> = limits
            .iter()
            .map(|l| sign * speed_rad_s.abs().min(0.1 * l))
            .collect();
        guard.command_velocity(&target, dt)?;
    }
    guard.stop()?;
    Ok(MotionCheck {
        n_periods: 2 * n_periods,
        wall_secs: t.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robot_specs_parse_and_bad_ones_say_what_is_expected() {
        assert_eq!("sim".parse::<RobotSpec>(), Ok(RobotSpec::Sim));
        assert_eq!(
            "franka:127.0.0.1:1337".parse::<RobotSpec>(),
            Ok(RobotSpec::Franka("127.0.0.1:1337".into()))
        );
        let err = "ur5:1.2.3.4".parse::<RobotSpec>().expect_err("unknown");
        assert!(err.contains("franka:HOST"), "{err}");
        assert!("franka:".parse::<RobotSpec>().is_err());
    }
}
