//! The study on the simulated Panda: trials planned on the joint-space,
//! learned and image-space roadmaps and servoed on the simulator, judged
//! from its ground truth, with typed results.
//!
//! * [`sim_run`]: one simulated run ([`sim_run::simulate_with`]): the
//!   servo or APF on a fresh simulator, seeing exact keypoints or through
//!   the rendered camera and a detector, judged in 3-D
//!   ([`kspace_sim::panda::judge`]) at every 1 kHz tick.
//! * [`rig_run`]: a run on a camera and robot other than the simulator's
//!   own pair (a detector on pictures; a real arm or a rehearsal).
//! * [`ablation`]: the study from the paper's conditions to ours, one
//!   change at a time, the learned and image roadmaps compared with
//!   intervals.
//! * [`spread`]: the study once a training seed of the learned distance,
//!   each figure's range over the trainings.
//! * [`charts`]: Fig. 5, a run's error over time and the ablation's
//!   differences, drawn with plotters.
//! * [`roadmaps`]: a roadmap and its metric, loaded for queries.
//! * [`schemas`]: the JSON Schemas of `results.json` and a run's outcome.
//! * [`stats`]: Wilson intervals, means and quantiles.
//!
//! The planner and the servo never see the simulator's truth; only the
//! judge and the trial set-up (which pairs an obstacle really blocks) do.

pub mod ablation;
pub mod body;
pub mod charts;
pub mod error;
pub mod failure;
pub mod paper;
pub mod queries;
pub mod report;
pub mod rig_run;
pub mod roadmaps;
pub mod schemas;
pub mod sim_run;
#[cfg(feature = "softarm")]
pub mod softarm_run;
#[cfg(feature = "softarm")]
pub mod softarm_study;
pub mod spread;
pub mod stats;

pub use error::StudyError;
pub use failure::RunFailure;

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;

/// The worked example of `docs/your-arm.md` (a toy arm collected,
/// planned around an obstacle and servoed), compiled and run as a doctest.
#[cfg(doctest)]
#[doc = include_str!("../../../docs/your-arm.md")]
pub struct YourArmDoctests;
