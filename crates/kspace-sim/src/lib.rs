//! Simulated arms and cameras: the embedded default that every command
//! runs on without a robot, and the ground truth that scores a run.
//!
//! * [`panda`]: the Franka Panda (joints 2, 4 and 6 move), its 1 kHz loop
//!   through [`kspace_types::VelocityStream`] as on the real arm, a
//!   RealSense-like camera with profiles from `ideal` to `paper`, a
//!   software renderer of its real meshes, and the 3-D judge of its link
//!   shapes against obstacle bodies and the table.
//! * [`softarm`] (feature `softarm`): a soft continuum arm in MuJoCo,
//!   bent by tendon pairs, seen through its markers; no joint read-out.
//!
//! The planner and the servo see a simulator only through
//! [`kspace_types::VelocityRobot`] and [`kspace_types::KeypointCamera`];
//! its ground truth (joint angles, contacts, limits) comes out through
//! `ground_truth` methods and [`panda::GroundTruth`], for benchmarks and
//! scoring alone.

mod noise;
pub mod panda;
mod raster;
#[cfg(feature = "softarm")]
pub mod softarm;

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
