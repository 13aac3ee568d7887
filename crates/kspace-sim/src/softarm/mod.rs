//! A soft continuum arm in MuJoCo (feature `softarm`): the second
//! embodiment, an arm nobody writes a model of.
//!
//! The arm ([`SoftArmConfig`], [`model::mjcf`]) is a chain of short
//! capsules hanging from a mount, joined by hinges with springs and
//! damping, under gravity, in 3 sections by default, each bent by an
//! antagonistic tendon pair. The tendons run through sites along the chain
//! from the mount, so a distal section's tendons also bend the sections
//! before it; they only pull (a tendon whose target is longer than it goes
//! slack), slide with Coulomb friction, and their drives lag the command.
//!
//! [`SoftArmRenderer`] draws it as a camera sees it (a tapered tube with
//! a coloured band at each marker), for the marker detector and the
//! heatmap detector; [`RenderedSoftArm`] is the arm and that camera.
//!
//! [`SoftArm`] is a [`kspace_types::VelocityRobot`] whose joints are its
//! actuator inputs (a tendon displacement per section, m, rate-, range-
//! and jerk-limited through [`kspace_types::VelocityStream`]) and a
//! [`kspace_types::KeypointCamera`] that sees its coloured markers. It has
//! no joint read-out: the arm has none to give. Its ground truth
//! ([`SoftArm::ground_truth`]: the true shape, the tendons' pulls) is for
//! benchmarks and scoring alone, and so is [`SoftArmJudge`], which checks
//! the true shape against obstacle bodies at every physics step.
//!
//! MuJoCo 3.9.0 comes from the PyPI wheel (`cargo xtask setup` unpacks it
//! into `.cache/mujoco`), through the `mujoco-rs` bindings.

mod arm;
mod collect;
pub mod judge;
pub mod model;
pub mod render;

pub use arm::{SoftArm, SoftArmSimConfig, SoftArmTruth, default_camera};
pub use collect::{SWEEP_MARGIN_M, SoftArmCollect};
pub use judge::{SoftArmJudge, TubeClearance, TubeContact, TubeWatch};
pub use model::SoftArmConfig;
pub use render::{RenderedSoftArm, SoftArmLook, SoftArmRenderer};

/// Why a soft arm could not be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SoftArmError {
    /// A configuration value is out of range.
    #[error("invalid soft arm configuration: {0}")]
    InvalidConfig(String),
    /// MuJoCo refused the model.
    #[error("MuJoCo refused the soft arm's model: {0}")]
    Model(String),
    /// A limit or stream setting the robot side refused.
    #[error(transparent)]
    Device(#[from] kspace_types::DeviceError),
}
