//! Runs on devices other than the simulator's own pair: a camera that gives
//! pictures (seen through a keypoint detector), and a real arm or, in a
//! rehearsal, any robot that is never sent a command. Nothing but the
//! camera judges such a run. `planner-app run` and the page
//! (`kspace-ui`) both drive their rigs through here.

use crate::error::{Result, StudyError};

use collision_polygon::PolygonChecker;
use kspace_types::{ImageState, KeypointCamera, VelocityRobot};
use servo_adaptive::{
    ApfConfig, RunLog, ServoConfig, ServoError, StepLog, follow_apf, follow_path,
};

use crate::RunFailure;
use crate::sim_run::{Controller, Field};

/// Frames a run waits for one in which every keypoint is seen, at start.
pub const START_FRAMES: usize = 30;

/// The first of at most `frames` observations in which every keypoint is
/// seen.
///
/// # Errors
/// A camera fault, or no complete observation in `frames` (the message
/// names the keypoints the last one missed).
pub fn first_complete<C: KeypointCamera + ?Sized>(
    camera: &mut C,
    frames: usize,
) -> Result<ImageState> {
    let mut last_missing = Vec::new();
    for _ in 0..frames {
        let obs = camera.capture().map_err(StudyError::Camera)?;
        if let Some(s) = obs.complete_state() {
            return Ok(s);
        }
        last_missing = obs.missing();
    }
    Err(StudyError::Input(format!(
        "in {frames} frames the detector never found every keypoint (last frame missed {last_missing:?}): check the camera's view and --min-confidence"
    )))
}

/// How a run on a rig ended: its log, and why it stopped short if it did
/// (the robot was brought to rest either way).
#[derive(Debug, Clone)]
pub struct RigRun {
    /// Every control step.
    pub log: RunLog,
    /// The controller's or a device's error, `None` when the controller
    /// finished (which is not yet success: see [`RunLog::succeeded`]). A
    /// rehearsal ends with [`RunFailure::RehearsalEnded`].
    pub failure: Option<RunFailure>,
}

impl RigRun {
    /// The goal reached with no failure.
    pub fn succeeded(&self) -> bool {
        self.failure.is_none() && self.log.succeeded()
    }
}

/// Follows `path` with `controller` on `rig`, calling `on_step` after
/// every control step. With `dry_run_secs` (a rehearsal on a rig whose
/// robot drops its commands) the run ends after that many seconds.
///
/// # Errors
/// An empty path.
pub fn follow_on_rig<R: VelocityRobot + KeypointCamera>(
    rig: &mut R,
    path: &[ImageState],
    checker: &PolygonChecker,
    controller: Controller,
    cfg: &ServoConfig,
    dry_run_secs: Option<f64>,
    on_step: &mut dyn FnMut(&StepLog),
) -> Result<RigRun> {
    let Some(goal) = path.last() else {
        return Err(StudyError::Input("the path is empty".into()));
    };
    let mut rehearsed = None;
    let mut step = |s: &StepLog, _: &R| -> Result<(), ServoError> {
        on_step(s);
        match dry_run_secs {
            Some(secs) if s.t_secs >= secs => {
                let why = RunFailure::RehearsalEnded { secs };
                let e = ServoError::Halted(why.to_string());
                rehearsed = Some(why);
                Err(e)
            }
            _ => Ok(()),
        }
    };
    let result = match controller {
        Controller::Servo => follow_path(rig, path, cfg, &mut step),
        Controller::Apf => follow_apf(
            rig,
            goal,
            &Field(checker),
            cfg,
            &ApfConfig::default(),
            &mut step,
        ),
    };
    Ok(match result {
        Ok(log) => RigRun { log, failure: None },
        Err(f) => RigRun {
            log: f.log,
            failure: Some(RunFailure::of_servo(f.error, rehearsed)),
        },
    })
}

/// A rig run's outcome as `run --json` and the page's `result.json` write
/// it (camera-judged: no ground truth on a rig).
#[derive(Debug, Clone, serde::Serialize, schemars::JsonSchema)]
pub struct RigOutcome {
    /// Whether the goal was reached, as the camera sees it.
    pub success: bool,
    /// Why not, when it was not (written as its sentence).
    #[serde(serialize_with = "crate::failure::as_sentence")]
    #[schemars(with = "Option<String>")]
    pub failure: Option<RunFailure>,
    /// The control metrics of the run.
    pub metrics: servo_adaptive::score::ControlMetrics,
    /// Waypoints reached.
    pub waypoints_reached: usize,
    /// Waypoints on the path.
    pub waypoints: usize,
    /// Control periods the arm was held still (keypoints missing, stale
    /// frames).
    pub held_frames: usize,
    /// The camera delay the servo compensated, seconds.
    pub camera_delay_secs: f64,
    /// The robot.
    pub robot: String,
    /// The camera.
    pub camera: String,
}

impl RigOutcome {
    /// The outcome of `run` on `robot` and `camera`, scored at the
    /// controller's rate.
    pub fn of(run: &RigRun, rate_hz: f64, robot: &str, camera: &str) -> Self {
        Self {
            success: run.succeeded(),
            failure: run.failure.clone(),
            metrics: servo_adaptive::score::score(&run.log, rate_hz),
            waypoints_reached: run.log.reached_secs.len(),
            waypoints: run.log.n_waypoints,
            held_frames: run.log.held_frames,
            camera_delay_secs: run.log.camera_delay_secs,
            robot: robot.to_owned(),
            camera: camera.to_owned(),
        }
    }
}
