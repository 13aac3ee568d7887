//! [`DryRun`]: a robot that takes every command and sends none, for
//! rehearsing a run with the camera, planner and controller live.

use crate::{DeviceError, JointLimits, VelocityRobot};

/// One command a [`DryRun`] held back.
#[derive(Debug, Clone, PartialEq)]
pub struct HeldCommand {
    /// Seconds on the robot's clock since the dry run began.
    pub t_secs: f64,
    /// The joint-velocity target, rad/s.
    pub qdot_rad_s: Vec<f64>,
}

/// Wraps a robot and never forwards a velocity target to it: each target
/// is checked against the robot's limits exactly as the robot would (a
/// refusal is still an error) and recorded instead. Time passes through
/// the robot's own [`VelocityRobot::advance`] (a simulator runs with no
/// target, so it stays at rest; hardware sleeps) and `stop` is forwarded,
/// so the robot stays at rest throughout.
#[derive(Debug)]
pub struct DryRun<R> {
    robot: R,
    t_secs: f64,
    held: Vec<HeldCommand>,
}

impl<R: VelocityRobot> DryRun<R> {
    /// Rehearses on `robot`.
    pub fn new(robot: R) -> Self {
        Self {
            robot,
            t_secs: 0.0,
            held: Vec::new(),
        }
    }

    /// The commands held back so far, in order.
    pub fn held(&self) -> &[HeldCommand] {
        &self.held
    }

    /// The wrapped robot.
    pub fn inner(&self) -> &R {
        &self.robot
    }

    /// Unwraps the robot.
    pub fn into_inner(self) -> R {
        self.robot
    }
}

impl<R: VelocityRobot> VelocityRobot for DryRun<R> {
    fn n_joints(&self) -> usize {
        self.robot.n_joints()
    }
    fn joint_ids(&self) -> Vec<usize> {
        self.robot.joint_ids()
    }
    fn limits(&self) -> JointLimits {
        self.robot.limits()
    }
    fn set_velocity_target(&mut self, qdot_rad_s: &[f64]) -> Result<(), DeviceError> {
        self.robot.limits().check_target(qdot_rad_s)?;
        self.held.push(HeldCommand {
            t_secs: self.t_secs,
            qdot_rad_s: qdot_rad_s.to_vec(),
        });
        Ok(())
    }
    fn advance(&mut self, duration_secs: f64) -> Result<(), DeviceError> {
        crate::safety::check_duration(duration_secs)?;
        self.robot.advance(duration_secs)?;
        self.t_secs += duration_secs;
        Ok(())
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        self.robot.stop()
    }
}

impl<R: crate::KeypointCamera> crate::KeypointCamera for DryRun<R> {
    fn n_keypoints(&self) -> usize {
        self.robot.n_keypoints()
    }
    fn image_size_px(&self) -> [u32; 2] {
        self.robot.image_size_px()
    }
    fn capture(&mut self) -> Result<crate::Observation, DeviceError> {
        self.robot.capture()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts what reaches it.
    struct Counter {
        targets: usize,
        advanced: f64,
    }
    impl VelocityRobot for Counter {
        fn n_joints(&self) -> usize {
            2
        }
        fn limits(&self) -> JointLimits {
            JointLimits::velocity_only(vec![1.0, 1.0]).unwrap()
        }
        fn set_velocity_target(&mut self, _: &[f64]) -> Result<(), DeviceError> {
            self.targets += 1;
            Ok(())
        }
        fn advance(&mut self, d: f64) -> Result<(), DeviceError> {
            self.advanced += d;
            Ok(())
        }
        fn stop(&mut self) -> Result<(), DeviceError> {
            Ok(())
        }
    }

    #[test]
    fn targets_are_checked_and_held_never_sent() {
        let mut d = DryRun::new(Counter {
            targets: 0,
            advanced: 0.0,
        });
        d.command_velocity(&[0.5, -0.5], 0.1).unwrap();
        d.command_velocity(&[0.2, 0.0], 0.1).unwrap();
        assert!(d.set_velocity_target(&[2.0, 0.0]).is_err());
        assert!(d.set_velocity_target(&[f64::NAN, 0.0]).is_err());
        assert!(d.set_velocity_target(&[0.0]).is_err());
        assert_eq!(d.held().len(), 2);
        assert!((d.held()[1].t_secs - 0.1).abs() < 1e-12);
        assert_eq!(d.held()[1].qdot_rad_s, vec![0.2, 0.0]);
        assert_eq!(d.inner().targets, 0);
        assert!((d.inner().advanced - 0.2).abs() < 1e-12);
    }
}
