//! A run on the simulated soft arm (feature `softarm`): the arm placed at
//! a roadmap node's true inputs, servoed along a path of image states by
//! the same adaptive controller as the Panda, and judged from the
//! simulator's ground truth: its true tube against the scene's obstacle
//! bodies and the table at every physics step, and its true markers
//! against the goal's. The truth and the judge are for scoring alone: the
//! servo sees the markers the camera gives.

use std::sync::Arc;

use serde::Serialize;

use collision_polygon::Scene;
use kspace_sim::softarm::{RenderedSoftArm, SoftArm, SoftArmJudge, SoftArmLook, SoftArmSimConfig};
use kspace_types::{
    DetectingCamera, ImageState, Interrupt, KeypointCamera, KeypointDetector, Sample, VelocityRobot,
};
use kspace_vision::{TrackedCamera, Tracker, TrackerConfig};
use servo_adaptive::{RunLog, ServoConfig, ServoError, follow_path, score};

use crate::RunFailure;
use crate::error::{Result, StudyError};
use crate::sim_run::obstacle_bodies;

/// The servo's settings for the soft arm: the middle to the tip markers
/// as features (the mount's barely move), an exploratory amplitude that
/// moves each input well past its drive's play (0.008 m/s: 3.1 to 6.6 mm
/// peak to peak over the start's sine periods of 1.2 to 2.6 s, against
/// 1.5 mm of play; at 0.003 m/s, 1.1 to 2.5 mm, the first input's inside
/// it, and 13-16 % of the study's obstacle-free runs set off the wrong
/// way), and a top speed of 0.01 m/s.
pub fn servo_config() -> ServoConfig {
    ServoConfig {
        feature_keypoints: vec![2, 3, 4, 5, 6],
        init_amplitude_rad_s: 0.008,
        max_speed_rad_s: 0.01,
        densify_px: 10.0,
        ..ServoConfig::default()
    }
}

/// The outcome of one run on the soft arm.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct SoftArmRunOutcome {
    /// The goal reached with no contact.
    pub success: bool,
    /// Why not, when it failed (written as its sentence).
    #[serde(serialize_with = "crate::failure::as_sentence")]
    #[schemars(with = "Option<String>")]
    pub failure: Option<RunFailure>,
    /// The paper's metrics (meaningful for successes).
    pub metrics: score::ControlMetrics,
    /// Final feature error as the servo saw it, pixels (as
    /// [`crate::sim_run::RunOutcome::final_error_px`]).
    pub final_error_px: f64,
    /// The true markers' distance from the goal's at the end (the
    /// simulator's noise-free projection; RMS over the features), pixels.
    pub true_final_error_px: f64,
    /// Waypoints reached.
    pub waypoints_reached: usize,
    /// Waypoints in the path.
    pub waypoints: usize,
    /// Whether the true tube touched an obstacle body or the table.
    pub collided: bool,
    /// The smallest distance between the true tube and the obstacle
    /// bodies or the table over the run, metres (0 after a contact).
    pub min_clearance_m: f64,
    /// Which piece of the tube came closest to what, e.g. "tube piece 21 -
    /// circle 1".
    pub nearest: String,
    /// Physics steps the judge checked.
    pub judged_steps: usize,
    /// Input motion actually executed (ground truth), m.
    pub executed_input_m: f64,
    /// The log.
    #[serde(skip)]
    pub log: RunLog,
    /// The true inputs after every control step, m (ground truth; the
    /// log's `true_q` columns).
    #[serde(skip)]
    pub true_inputs_m: Vec<Vec<f64>>,
}

/// Seeing the soft arm through its rendered camera ([`RenderedSoftArm`])
/// and a keypoint detector (the marker detector, or a heatmap model),
/// instead of its exact markers.
pub struct SoftArmVision {
    /// How the pictures look.
    pub look: SoftArmLook,
    /// The detector, for the arm's markers in order.
    pub detector: Box<dyn KeypointDetector + Send>,
    /// Detections below this confidence count as missing.
    pub min_confidence: f64,
    /// Track the detections across frames against these states (the
    /// roadmap's), filling a marker the detector missed; `None`: no
    /// tracker.
    pub track_states: Option<Vec<ImageState>>,
    /// The tracker's settings.
    pub tracker: TrackerConfig,
}

impl std::fmt::Debug for SoftArmVision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SoftArmVision")
            .field("look", &self.look)
            .field("min_confidence", &self.min_confidence)
            .field("tracked", &self.track_states.is_some())
            .finish_non_exhaustive()
    }
}

/// The simulated soft arm inside whatever camera and wrappers see it, for
/// the run's ground truth.
trait ArmAccess {
    fn arm(&self) -> &SoftArm;
    fn arm_mut(&mut self) -> &mut SoftArm;
}

impl ArmAccess for SoftArm {
    fn arm(&self) -> &SoftArm {
        self
    }
    fn arm_mut(&mut self) -> &mut SoftArm {
        self
    }
}

impl<D: KeypointDetector> ArmAccess for DetectingCamera<RenderedSoftArm, D> {
    fn arm(&self) -> &SoftArm {
        self.source().arm()
    }
    fn arm_mut(&mut self) -> &mut SoftArm {
        self.source_mut().arm_mut()
    }
}

impl<C: ArmAccess + KeypointCamera> ArmAccess for TrackedCamera<C> {
    fn arm(&self) -> &SoftArm {
        self.camera().arm()
    }
    fn arm_mut(&mut self) -> &mut SoftArm {
        self.camera_mut().arm_mut()
    }
}

/// Runs the adaptive servo on a fresh soft arm placed at `start`'s true
/// inputs (its recorded joint angles: the simulated collection writes the
/// true inputs there) and settled for 6 s, along `path`, judged against
/// `scene`'s obstacles; seen through its exact markers, or through
/// `vision`'s rendered camera and detector.
///
/// # Errors
/// [`StudyError::Input`] for a start without true inputs or an empty
/// path; the arm's, the renderer's, the tracker's and the judge's set-up
/// errors. A run that fails is an outcome, not an error.
pub fn simulate(
    start: &Sample,
    path: &[ImageState],
    scene: &Scene,
    sim: SoftArmSimConfig,
    cfg: &ServoConfig,
    interrupt: Option<Interrupt>,
) -> Result<SoftArmRunOutcome> {
    simulate_seen(start, path, scene, sim, cfg, interrupt, None)
}

/// [`simulate`], seen through `vision` when given.
///
/// # Errors
/// As [`simulate`].
pub fn simulate_seen(
    start: &Sample,
    path: &[ImageState],
    scene: &Scene,
    sim: SoftArmSimConfig,
    cfg: &ServoConfig,
    interrupt: Option<Interrupt>,
    vision: Option<SoftArmVision>,
) -> Result<SoftArmRunOutcome> {
    let Some(inputs) = &start.joints_rad else {
        return Err(StudyError::Input(
            "the soft arm must start at a roadmap node with its true inputs recorded (a simulated collection)".into(),
        ));
    };
    let Some(goal) = path.last() else {
        return Err(StudyError::Input("the path is empty".into()));
    };
    let bodies = obstacle_bodies(scene, &sim.camera)?;
    let mut arm = SoftArm::new(sim.clone()).map_err(StudyError::SoftArm)?;
    arm.place(inputs.as_slice(), 6.0)
        .map_err(StudyError::PlaceSoftArm)?;
    arm.watch(Arc::new(SoftArmJudge::new(bodies, Some(0.0))));
    let interrupt = interrupt.unwrap_or_default();
    let Some(v) = vision else {
        return drive(
            &mut arm,
            inputs.as_slice(),
            goal,
            path,
            &sim,
            cfg,
            &interrupt,
        );
    };
    let rendered = RenderedSoftArm::new(arm, v.look).map_err(StudyError::SoftArm)?;
    let mut camera = DetectingCamera::new(rendered, v.detector, v.min_confidence);
    match &v.track_states {
        Some(states) => {
            let tracker = Tracker::new(states, v.tracker)?;
            let mut tracked = TrackedCamera::new(camera, tracker)?;
            drive(
                &mut tracked,
                inputs.as_slice(),
                goal,
                path,
                &sim,
                cfg,
                &interrupt,
            )
        }
        None => drive(
            &mut camera,
            inputs.as_slice(),
            goal,
            path,
            &sim,
            cfg,
            &interrupt,
        ),
    }
}

/// Servos `rig` (the placed, watched arm inside its camera) along `path`
/// and scores the run from the arm's ground truth.
fn drive<R: VelocityRobot + KeypointCamera + ArmAccess>(
    rig: &mut R,
    inputs: &[f64],
    goal: &ImageState,
    path: &[ImageState],
    sim: &SoftArmSimConfig,
    cfg: &ServoConfig,
    interrupt: &Interrupt,
) -> Result<SoftArmRunOutcome> {
    let mut true_inputs = Vec::new();
    let mut halted = None;
    let result = follow_path(rig, path, cfg, |_, rig| {
        let arm = rig.arm();
        true_inputs.push(arm.inputs_m().to_vec());
        if interrupt.is_triggered() {
            return Err(ServoError::Interrupted);
        }
        if let Some(c) = arm.watched().and_then(|w| w.contact.as_ref()) {
            let why = RunFailure::Contact {
                part: format!("tube piece {}", c.piece),
                body: (c.body != "table").then(|| c.body.clone()),
            };
            let e = ServoError::Halted(why.to_string());
            halted = Some(why);
            return Err(e);
        }
        Ok(())
    });
    let truth = rig.arm_mut().ground_truth();
    let (log, failure) = match result {
        Ok(log) => (log, None),
        Err(f) => (f.log, Some(RunFailure::of_servo(f.error, halted))),
    };
    let seen = rig.arm().watched().cloned();
    let collided = seen.as_ref().is_some_and(|w| w.contact.is_some());
    let final_error_px = log.final_error_px();
    let true_final_error_px = true_error_px(&truth.markers_m, goal, sim, cfg);
    let mut executed_input_m = 0.0;
    let mut last = inputs;
    for now in &true_inputs {
        executed_input_m += last
            .iter()
            .zip(now)
            .map(|(a, b)| (b - a).abs())
            .sum::<f64>();
        last = now;
    }
    let failure = failure.or_else(|| (!log.succeeded()).then_some(RunFailure::GoalNotReached));
    Ok(SoftArmRunOutcome {
        success: failure.is_none() && !collided,
        failure,
        metrics: score::score(&log, cfg.rate_hz),
        final_error_px,
        true_final_error_px,
        waypoints_reached: log.reached_secs.len(),
        waypoints: log.n_waypoints,
        collided,
        min_clearance_m: seen
            .as_ref()
            .map_or(f64::NAN, |w| w.min_clearance.distance_m),
        nearest: seen.as_ref().map_or_else(String::new, |w| {
            format!(
                "tube piece {} - {}",
                w.min_clearance.piece, w.min_clearance.body
            )
        }),
        judged_steps: seen.as_ref().map_or(0, |w| w.checks),
        executed_input_m,
        log,
        true_inputs_m: true_inputs,
    })
}

/// The norm of the true markers' error from `goal` over the servo's
/// features, pixels, as the camera would see them without noise (NaN when
/// a feature marker leaves the image).
fn true_error_px(
    markers_m: &[[f64; 3]],
    goal: &ImageState,
    sim: &SoftArmSimConfig,
    cfg: &ServoConfig,
) -> f64 {
    let mut sq = 0.0;
    for &k in &cfg.feature_keypoints {
        let (Some(m), true) = (markers_m.get(k), k < goal.n_keypoints()) else {
            return f64::NAN;
        };
        let Some(px) = sim.camera.project(&nalgebra::Point3::from(*m)) else {
            return f64::NAN;
        };
        let g = goal.point(k);
        sq += (px[0] - g[0]).powi(2) + (px[1] - g[1]).powi(2);
    }
    sq.sqrt()
}
