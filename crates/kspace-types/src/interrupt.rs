//! [`Interrupt`] and [`Interruptible`]: a user's stop request (Ctrl-C, a
//! stop button) that reaches any loop driving a robot, with no change to
//! the loop: the robot's next command fails, and the loop's [`StopGuard`]
//! brings it to rest.
//!
//! [`StopGuard`]: crate::StopGuard

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use crate::{DeviceError, JointLimits, KeypointCamera, Observation, VelocityRobot};

/// A shared stop request; clones see the same flag. Safe to trigger from a
/// signal handler or another thread.
#[derive(Debug, Clone, Default)]
pub struct Interrupt(Arc<AtomicBool>);

impl Interrupt {
    /// A request not yet made.
    pub fn new() -> Self {
        Self::default()
    }
    /// Makes the request.
    pub fn trigger(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
    /// Whether it was made.
    pub fn is_triggered(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

/// A robot that refuses every target and every wait once its
/// [`Interrupt`] is triggered ([`DeviceError::Interrupted`]); `stop` still
/// goes through, so the robot ends at rest.
#[derive(Debug)]
pub struct Interruptible<R> {
    robot: R,
    interrupt: Interrupt,
}

impl<R> Interruptible<R> {
    /// Wraps `robot`.
    pub fn new(robot: R, interrupt: Interrupt) -> Self {
        Self { robot, interrupt }
    }
    /// The wrapped robot.
    pub fn inner(&self) -> &R {
        &self.robot
    }
    /// The wrapped robot, mutably.
    pub fn inner_mut(&mut self) -> &mut R {
        &mut self.robot
    }
    fn check(&self) -> Result<(), DeviceError> {
        if self.interrupt.is_triggered() {
            Err(DeviceError::Interrupted)
        } else {
            Ok(())
        }
    }
}

impl<R: VelocityRobot> VelocityRobot for Interruptible<R> {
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
        self.check()?;
        self.robot.set_velocity_target(qdot_rad_s)
    }
    fn advance(&mut self, duration_secs: f64) -> Result<(), DeviceError> {
        self.check()?;
        self.robot.advance(duration_secs)?;
        self.check()
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        self.robot.stop()
    }
}

impl<R: KeypointCamera> KeypointCamera for Interruptible<R> {
    fn n_keypoints(&self) -> usize {
        self.robot.n_keypoints()
    }
    fn image_size_px(&self) -> [u32; 2] {
        self.robot.image_size_px()
    }
    fn capture(&mut self) -> Result<Observation, DeviceError> {
        self.check()?;
        self.robot.capture()
    }
}

impl<R: crate::JointReadout> crate::JointReadout for Interruptible<R> {
    fn read_joints_rad(&mut self) -> Result<Vec<f64>, DeviceError> {
        self.robot.read_joints_rad()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::StopGuard;

    #[derive(Default)]
    struct Probe {
        moving: bool,
        stops: usize,
    }
    impl VelocityRobot for Probe {
        fn n_joints(&self) -> usize {
            1
        }
        fn limits(&self) -> JointLimits {
            JointLimits::velocity_only(vec![1.0]).unwrap()
        }
        fn set_velocity_target(&mut self, q: &[f64]) -> Result<(), DeviceError> {
            self.moving = q[0] != 0.0;
            Ok(())
        }
        fn advance(&mut self, _: f64) -> Result<(), DeviceError> {
            Ok(())
        }
        fn stop(&mut self) -> Result<(), DeviceError> {
            self.moving = false;
            self.stops += 1;
            Ok(())
        }
    }

    #[test]
    fn a_triggered_interrupt_fails_the_next_command_and_the_guard_stops() {
        let stop = Interrupt::new();
        let mut robot = Interruptible::new(Probe::default(), stop.clone());
        let result = (|| {
            let mut g = StopGuard::new(&mut robot);
            for k in 0..100 {
                if k == 10 {
                    stop.trigger(); // as the Ctrl-C handler does
                }
                g.command_velocity(&[0.5], 0.01)?;
            }
            Ok::<(), DeviceError>(())
        })();
        assert!(matches!(result, Err(DeviceError::Interrupted)));
        assert!(!robot.inner().moving);
        assert_eq!(robot.inner().stops, 1);
    }
}
