//! `planner-app run`: plan (or read a plan) and servo the arm: the
//! simulated Panda by default (judged from its ground truth), the simulated
//! soft arm (`--robot softarm`, judged from its own), or a real arm
//! watched by a real camera (`--robot`, `--camera`, `--detector`); with
//! `--dry-run`, the camera, planner and controller run and the commands are
//! logged, never sent.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;

use crate::devices::DeviceArgs;
use crate::plan_cmd::QueryArgs;
use kspace_study::sim_run::Controller;

/// Which controller drives the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ControllerArg {
    /// Adaptive visual servoing along the planned path.
    Servo,
    /// The artificial potential field, straight at the goal.
    Apf,
}

impl From<ControllerArg> for Controller {
    fn from(c: ControllerArg) -> Self {
        match c {
            ControllerArg::Servo => Self::Servo,
            ControllerArg::Apf => Self::Apf,
        }
    }
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Roadmap, scene, edge test.
    #[command(flatten)]
    pub query: QueryArgs,
    /// Start node id (the simulator is placed at its recorded joints, the
    /// soft arm at its true inputs). Required on the simulators; with a
    /// real camera the start is what it sees now, and a node id given here
    /// is refused.
    #[arg(long)]
    pub start: Option<usize>,
    /// Goal node id.
    #[arg(long)]
    pub goal: usize,
    /// Follow this path file (from `plan`) instead of planning.
    #[arg(long)]
    pub path: Option<PathBuf>,
    /// The controller.
    #[arg(long, value_enum, default_value_t = ControllerArg::Servo)]
    pub controller: ControllerArg,
    /// Keypoint noise, pixels (standard deviation).
    #[arg(long, default_value_t = 0.5)]
    pub noise_px: f64,
    /// Seed of the keypoint noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Write the error log (CSV).
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Write the outcome and metrics (JSON).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Draw the planned and executed keypoint paths.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Plot the run's keypoint error over time (PNG).
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Robot, camera and keypoint detector.
    #[command(flatten)]
    pub devices: DeviceArgs,
    /// Rehearse: the camera, planning and the controller run live, every
    /// command is checked against the robot's limits and logged (--log),
    /// and none is sent; the arm stays at rest.
    #[arg(long)]
    pub dry_run: bool,
    /// How long a dry run lasts, seconds (robot clock).
    #[arg(long, default_value_t = 10.0)]
    pub dry_run_secs: f64,
    /// With a camera that gives pictures: use the detector's keypoints as
    /// they come, without the tracker (which rejects strays and fills
    /// missed or occluded keypoints from the roadmap's states).
    #[arg(long)]
    pub no_track: bool,
    /// The tracker loses a frame (the robot holds still) when fewer
    /// keypoints than this are seen.
    #[arg(long, default_value_t = 4, value_parser = crate::common::parse_keypoints)]
    pub min_seen: usize,
    /// The tracker's smoothing: weight of a new detection against the
    /// prediction (1 = none; lower is smoother and lags more).
    #[arg(long, default_value_t = 1.0)]
    pub track_alpha: f64,
    /// The simulator's fidelity: `ideal` (commands executed at once, exact
    /// frames), `limits` (Franka's rate limits, frames on time; noise from
    /// --noise-px) or `paper` (a 20 ms velocity lag, frames 67 ms late,
    /// 0.5 px noise, missed, stray and swapped keypoints, drifting joints).
    #[arg(long, default_value_t = kspace_sim::panda::SimProfile::Limits)]
    pub sim_profile: kspace_sim::panda::SimProfile,
}

/// Checks what every run needs, then runs on the simulator
/// ([`crate::run_sim`]) or on the devices given ([`crate::rig_run`]).
pub fn run(a: &RunArgs) -> Result<()> {
    crate::common::refuse_overwriting_inputs(
        &[a.query.inputs().as_slice(), &[a.path.as_deref()]].concat(),
        &[
            a.log.as_deref(),
            a.json.as_deref(),
            a.png.as_deref(),
            a.plot.as_deref(),
        ],
    )?;
    if a.dry_run
        && !(a.dry_run_secs.is_finite() && a.dry_run_secs > 0.0 && a.dry_run_secs <= 3600.0)
    {
        bail!("--dry-run-secs {} must lie in (0, 3600]", a.dry_run_secs);
    }
    a.devices.check_pairing(a.dry_run)?;
    if a.devices.robot == hal_panda::RobotSpec::SoftArm {
        return soft_arm(a);
    }
    if a.devices.is_sim() {
        crate::run_sim::run(a)
    } else {
        crate::rig_run::run(a)
    }
}

/// `run --robot softarm` ([`crate::run_softarm`]).
#[cfg(feature = "softarm")]
fn soft_arm(a: &RunArgs) -> Result<()> {
    crate::run_softarm::run(a)
}

#[cfg(not(feature = "softarm"))]
fn soft_arm(_: &RunArgs) -> Result<()> {
    bail!("this planner-app was built without the soft arm; rebuild with `--features softarm`")
}
