//! Servoing the simulated Panda along a planned path, judged from the
//! simulator's ground truth (collisions with bare obstacles, joint limits).
//! The controller itself never sees that truth.

use std::path::Path;

use crate::error::{Result, StudyError};
use serde::Serialize;

use collision_polygon::{PolygonChecker, Scene};
use kspace_sim::panda::judge::{Body, Judge};
use kspace_sim::panda::render::{RenderConfig, RenderedSim};
use kspace_sim::panda::{SimConfig, SimPanda};
use kspace_types::{
    DetectingCamera, DryRun, ImageState, Interrupt, Interruptible, KeypointCamera, Sample,
    VelocityRobot,
};
use kspace_vision::{TrackedCamera, Tracker, TrackerConfig};

use crate::RunFailure;
use servo_adaptive::{
    ApfConfig, ObstacleField, RunLog, ServoConfig, ServoError, follow_apf, follow_path, score,
};

/// Which controller drives the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Controller {
    /// Adaptive visual servoing along the planned path.
    Servo,
    /// The artificial potential field, straight at the goal.
    Apf,
}

/// The outcome of one simulated run.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct RunOutcome {
    /// Goal reached, no collision with a bare obstacle, joints within limits.
    pub success: bool,
    /// Why not, when it failed (written as its sentence).
    #[serde(serialize_with = "crate::failure::as_sentence")]
    #[schemars(with = "Option<String>")]
    pub failure: Option<RunFailure>,
    /// The paper's metrics (meaningful for successes).
    pub metrics: servo_adaptive::score::ControlMetrics,
    /// Final feature error, pixels: the norm of the feature error (observed
    /// minus target, over the servo's feature keypoints) at the last servo
    /// step that measured one, whether the run ended at its goal or
    /// stopped; NaN when no step did.
    pub final_error_px: f64,
    /// Waypoints reached / in the path.
    pub waypoints_reached: usize,
    /// Waypoints in the path.
    pub waypoints: usize,
    /// Joint motion actually executed (ground truth), rad.
    pub executed_joint_rad: f64,
    /// Whether the arm touched a bare obstacle or the table (ground truth:
    /// the 3-D judge's link hulls, or the keypoint polyline in the image).
    pub collided: bool,
    /// The 3-D judge's smallest distance between the arm's link hulls and
    /// the obstacle bodies or the table over the run, metres (0 after a
    /// contact; NaN when the run had no judge).
    pub min_clearance_m: f64,
    /// Which part of the arm came closest to what, e.g. "hand - table".
    pub nearest: String,
    /// Whether a joint hit its position limit (ground truth).
    pub hit_joint_limit: bool,
    /// How far the states the controller saw lay from the truth (exact
    /// keypoints with noise, or the detector and tracker), pixels.
    pub seeing: SeeingError,
    /// The log.
    #[serde(skip)]
    pub log: RunLog,
    /// The true (noise-free) keypoints at every step, for drawings.
    #[serde(skip)]
    pub executed: Vec<ImageState>,
    /// The simulator's true angles of the moving joints after every step
    /// (ground truth: for judging and outside tools, never the controller).
    #[serde(skip)]
    pub true_joints_rad: Vec<Vec<f64>>,
    /// The moving joints' true velocities when the run ended, rad/s
    /// (ground truth): zero when the controller brought the arm to rest,
    /// whichever way the run ended.
    pub final_qdot_rad_s: Vec<f64>,
    /// All seven true joint angles when the run ended, rad (ground truth:
    /// where a caller that keeps the simulated world puts the arm next).
    #[serde(skip)]
    pub final_q_rad: [f64; hal_panda::kinematics::N_JOINTS],
}

/// What a [`StepObserver`] is shown after every control step of a run.
#[derive(Debug)]
pub struct LiveStep<'a> {
    /// The step the controller logged (its time, error, command and the
    /// state it saw).
    pub step: &'a servo_adaptive::StepLog,
    /// Waypoints in the path being followed.
    pub n_waypoints: usize,
    /// All seven true joint angles after the step, rad (ground truth: for
    /// drawing the arm as the world has it, never for the controller).
    pub true_q_rad: &'a [f64; hal_panda::kinematics::N_JOINTS],
    /// The moving joints' true velocities after the step, rad/s (ground
    /// truth, likewise).
    pub true_qdot_rad_s: &'a [f64],
}

/// Watches a run step by step (a live display), on the run's own thread:
/// whatever it does between steps, such as sleeping to pace a simulated
/// run in real time, the run waits for.
#[derive(Clone)]
pub struct StepObserver(pub std::sync::Arc<dyn Fn(&LiveStep<'_>) + Send + Sync>);

impl std::fmt::Debug for StepObserver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("StepObserver")
    }
}

/// The distance between each observed keypoint and its true projection
/// over a run, pixels (NaN when nothing was compared).
#[derive(Debug, Clone, Default, Serialize, schemars::JsonSchema)]
pub struct SeeingError {
    /// Median over all keypoints and steps.
    pub median_px: f64,
    /// 95th percentile.
    pub p95_px: f64,
    /// Largest.
    pub max_px: f64,
    /// Each keypoint's median.
    pub median_px_per_keypoint: Vec<f64>,
}

use crate::stats::quantile;

impl SeeingError {
    /// Compares each step's observation with the truth recorded before it
    /// (the judge sees the truth after a step's command, which is what the
    /// next step observes).
    fn of(log: &RunLog, truths: &[Option<ImageState>]) -> Self {
        let n = log.steps.first().map_or(0, |s| s.state.n_keypoints());
        let mut per: Vec<Vec<f64>> = vec![Vec::new(); n];
        for (step, truth) in log.steps.iter().skip(1).zip(truths) {
            let Some(truth) = truth else { continue };
            if truth.n_keypoints() != n || step.state.n_keypoints() != n {
                continue;
            }
            for (k, errs) in per.iter_mut().enumerate() {
                let (a, b) = (step.state.point(k), truth.point(k));
                errs.push((a[0] - b[0]).hypot(a[1] - b[1]));
            }
        }
        let sort = |v: &mut Vec<f64>| v.sort_by(f64::total_cmp);
        let mut all: Vec<f64> = per.iter().flatten().copied().collect();
        sort(&mut all);
        Self {
            median_px: quantile(&all, 0.5),
            p95_px: quantile(&all, 0.95),
            max_px: all.last().copied().unwrap_or(f64::NAN),
            median_px_per_keypoint: per
                .iter_mut()
                .map(|v| {
                    sort(v);
                    quantile(v, 0.5)
                })
                .collect(),
        }
    }
}

impl RunOutcome {
    /// Why the run failed ([`RunFailure::GoalNotReached`] when it stopped
    /// without a reason short of the goal); `None` for a success.
    pub fn failure_reason(&self) -> Option<RunFailure> {
        self.failure
            .clone()
            .or_else(|| (!self.success).then_some(RunFailure::GoalNotReached))
    }
}

/// The scene's obstacles as the APF controller's repulsive field.
pub struct Field<'a>(pub &'a PolygonChecker);

impl ObstacleField for Field<'_> {
    fn nearest(&self, point_px: [f64; 2]) -> Option<(f64, [f64; 2])> {
        self.0.nearest_obstacle(point_px)
    }
}

/// What reaches the simulator inside the wrappers a run may put around it
/// (dry run, Ctrl-C), for judging from its ground truth.
pub trait SimAccess {
    /// The simulator.
    fn sim(&self) -> &SimPanda;
}

impl SimAccess for SimPanda {
    fn sim(&self) -> &SimPanda {
        self
    }
}

impl<R: SimAccess + VelocityRobot> SimAccess for DryRun<R> {
    fn sim(&self) -> &SimPanda {
        self.inner().sim()
    }
}

impl<D: kspace_types::KeypointDetector> SimAccess for DetectingCamera<RenderedSim, D> {
    fn sim(&self) -> &SimPanda {
        self.source().sim()
    }
}

impl<C: SimAccess + KeypointCamera> SimAccess for TrackedCamera<C> {
    fn sim(&self) -> &SimPanda {
        self.camera().sim()
    }
}

impl<R: SimAccess> SimAccess for Interruptible<R> {
    fn sim(&self) -> &SimPanda {
        self.inner().sim()
    }
}

/// How a simulated run is driven beyond the controller's own settings.
#[derive(Debug, Clone, Default)]
pub struct SimRunOptions {
    /// Rehearse for this many seconds: commands are checked and logged,
    /// never sent, so the arm stays at rest.
    pub dry_run_secs: Option<f64>,
    /// Stops the run at the next control step when triggered (Ctrl-C).
    pub interrupt: Option<Interrupt>,
    /// See through the rendered camera and this detector instead of the
    /// simulator's exact keypoints.
    pub vision: Option<Vision>,
    /// How faithfully the simulator lags and errs (`paper` sets its own
    /// keypoint noise; the rendered camera shows the current pose).
    pub profile: kspace_sim::panda::SimProfile,
    /// Track the simulator's own (noisy, stray, swapped) keypoints too,
    /// filling from these states; the rendered path always tracks.
    pub track_exact: Option<(std::sync::Arc<[ImageState]>, TrackerConfig)>,
    /// Judge the arm's real link shapes in 3-D against the scene's bodies
    /// and the table at every 1 kHz tick ([`judge_of`]); the bodies hide
    /// keypoints from the simulator's camera as well
    /// ([`SimConfig::occlusion_miss_prob`](kspace_sim::panda::SimConfig)).
    pub judge: Option<std::sync::Arc<Judge>>,
    /// Shown every control step ([`LiveStep`]).
    pub observer: Option<StepObserver>,
}

/// How far in front of and behind the arm's plane of motion an obstacle's
/// body reaches, metres (the Panda's links are some 0.1 m either side).
pub const OBSTACLE_HALF_DEPTH_M: f64 = 0.3;

/// The 3-D judge of `scene` on the default simulator: each obstacle (each
/// convex piece of it) is the solid its bare outline shows the camera,
/// within [`OBSTACLE_HALF_DEPTH_M`] of the arm's plane, and the table top
/// is the plane z = 0 the arm stands on.
///
/// # Errors
/// When an obstacle makes no solid (a degenerate outline).
pub fn judge_of(scene: &Scene) -> Result<Judge> {
    let bodies = obstacle_bodies(scene, &SimConfig::default().camera)?;
    Ok(Judge::new(bodies, Some(0.0))?)
}

/// The solids `camera` sees as `scene`'s bare obstacle outlines (each
/// convex piece of each), within [`OBSTACLE_HALF_DEPTH_M`] of the depth of
/// the world's origin, which lies in the arm's plane of motion (the
/// Panda's base, the soft arm's mount line).
///
/// # Errors
/// When an obstacle makes no solid (a degenerate outline).
pub fn obstacle_bodies(scene: &Scene, camera: &kspace_types::CameraModel) -> Result<Vec<Body>> {
    let plane = camera.depth_of(&nalgebra::Point3::origin());
    let depth = [plane - OBSTACLE_HALF_DEPTH_M, plane + OBSTACLE_HALF_DEPTH_M];
    let mut bodies = Vec::new();
    for (i, o) in scene.obstacles.iter().enumerate() {
        let name = o
            .name
            .clone()
            .unwrap_or_else(|| format!("{} {}", o.shape.kind(), i + 1));
        for piece in o.shape.convex_pieces() {
            bodies.push(Body::from_outline(camera, &name, &piece, depth)?);
        }
    }
    Ok(bodies)
}

/// The pixel path on the simulator: rendered frames, a detector, a tracker.
#[derive(Debug, Clone)]
pub struct Vision {
    /// The TorchScript heatmap detector.
    pub detector: std::path::PathBuf,
    /// Detections below this confidence are missing.
    pub min_confidence: f64,
    /// States the tracker fills from (`None`: no tracking).
    pub track_states: Option<Vec<ImageState>>,
    /// The tracker's settings.
    pub tracker: TrackerConfig,
    /// What the frames look like.
    pub render: RenderConfig,
}

/// Runs `controller` on a fresh simulator placed at `start`'s recorded
/// joints, towards `path` (servo) or its last state (APF), with the
/// options (a dry run, an interrupt, the rendered camera, the profile).
#[allow(clippy::too_many_arguments)]
pub fn simulate_with(
    start: &Sample,
    path: &[ImageState],
    checker: &PolygonChecker,
    controller: Controller,
    noise_px: f64,
    seed: u64,
    cfg: &ServoConfig,
    opts: &SimRunOptions,
) -> Result<RunOutcome> {
    let Some(q0) = &start.joints_rad else {
        return Err(StudyError::Input(
            "the simulator must start at a roadmap node with recorded joint angles".into(),
        ));
    };
    let mut sim = SimPanda::new(opts.profile.apply(SimConfig {
        noise_px,
        seed,
        ..SimConfig::default()
    }))?;
    sim.set_moving_joints(q0.as_slice())
        .map_err(StudyError::Place)?;
    if let Some(judge) = &opts.judge {
        sim.record_trail();
        // The judged bodies are in the world: they hide what is behind
        // them from the simulator's keypoint camera too.
        sim.set_occluders(judge.bodies().to_vec());
    }
    let interrupt = opts.interrupt.clone().unwrap_or_default();
    let run = Drive {
        q0: q0.as_slice(),
        path,
        checker,
        controller,
        cfg,
        dry_run_secs: None,
        judge: opts.judge.as_deref(),
        observer: opts.observer.as_ref(),
    };
    if let Some(v) = &opts.vision {
        if opts.dry_run_secs.is_some() {
            return Err(StudyError::Config(
                "--dry-run with the rendered camera: leave out --dry-run, the simulator moves nothing real".into(),
            ));
        }
        let n = sim.n_keypoints();
        let size = sim.image_size_px();
        let rendered = RenderedSim::new(sim, v.render.clone())?;
        let detector =
            kspace_vision::TorchDetector::load(&v.detector, n, size).map_err(|source| {
                StudyError::Detector {
                    path: v.detector.clone(),
                    source,
                }
            })?;
        let camera = DetectingCamera::new(rendered, detector, v.min_confidence);
        return match &v.track_states {
            Some(states) => {
                let tracker = Tracker::new(states, v.tracker.clone())?;
                run.on(&mut Interruptible::new(
                    TrackedCamera::new(camera, tracker)?,
                    interrupt,
                ))
            }
            None => run.on(&mut Interruptible::new(camera, interrupt)),
        };
    }
    match (opts.dry_run_secs, &opts.track_exact) {
        (Some(secs), _) => Drive {
            dry_run_secs: Some(secs),
            ..run
        }
        .on(&mut Interruptible::new(DryRun::new(sim), interrupt)),
        (None, Some((states, tcfg))) => {
            let tracked = TrackedCamera::new(sim, Tracker::new(states, tcfg.clone())?)?;
            run.on(&mut Interruptible::new(tracked, interrupt))
        }
        (None, None) => run.on(&mut Interruptible::new(sim, interrupt)),
    }
}

/// What a run drives, whichever wrappers stand around the simulator.
#[derive(Clone, Copy)]
struct Drive<'a> {
    q0: &'a [f64],
    path: &'a [ImageState],
    checker: &'a PolygonChecker,
    controller: Controller,
    cfg: &'a ServoConfig,
    /// Rehearse for this long: commands checked and logged, never sent.
    dry_run_secs: Option<f64>,
    judge: Option<&'a Judge>,
    observer: Option<&'a StepObserver>,
}

impl Drive<'_> {
    /// Runs the controller on `rig`, judged from the simulator inside it.
    fn on<R: VelocityRobot + KeypointCamera + SimAccess>(self, rig: &mut R) -> Result<RunOutcome> {
        let mut w = Watch::new(self.q0, self.judge.is_some());
        let mut judge = |step: &servo_adaptive::StepLog, rig: &R| -> Result<(), ServoError> {
            w.step(&self, step, rig.sim()).map_err(|why| {
                let e = ServoError::Halted(why.to_string());
                w.halted = Some(why);
                e
            })
        };
        let result = match self.controller {
            Controller::Servo => follow_path(rig, self.path, self.cfg, &mut judge),
            Controller::Apf => {
                let goal = self
                    .path
                    .last()
                    .ok_or_else(|| StudyError::Input("the path is empty".into()))?;
                follow_apf(
                    rig,
                    goal,
                    &Field(self.checker),
                    self.cfg,
                    &ApfConfig::default(),
                    &mut judge,
                )
            }
        };
        let end = rig.sim().ground_truth();
        let hit_joint_limit = end.hit_joint_limit;
        let (log, failure) = match result {
            Ok(log) => (log, None),
            Err(f) => (f.log, Some(RunFailure::of_servo(f.error, w.halted.take()))),
        };
        let final_error_px = log.final_error_px();
        Ok(RunOutcome {
            success: failure.is_none() && log.succeeded() && !w.collided && !hit_joint_limit,
            failure,
            seeing: SeeingError::of(&log, &w.truths),
            metrics: score::score(&log, self.cfg.rate_hz),
            final_error_px,
            waypoints_reached: log.reached_secs.len(),
            waypoints: log.n_waypoints,
            executed_joint_rad: w.joint_len,
            collided: w.collided,
            min_clearance_m: w.min_clearance,
            nearest: w.nearest,
            hit_joint_limit,
            log,
            executed: w.executed,
            true_joints_rad: w.true_joints,
            final_qdot_rad_s: end.moving_qdot_rad_s,
            final_q_rad: end.q_rad,
        })
    }
}

/// What a run's judge keeps from step to step: the ground truth's trail
/// as far as judged, the clearance, contacts, the joints' path and the
/// true image states.
struct Watch {
    executed: Vec<ImageState>,
    collided: bool,
    /// The 3-D judge's place in the simulator's trail and its clearance
    /// there.
    judged: usize,
    end_clearance: Option<f64>,
    min_clearance: f64,
    nearest: String,
    joint_len: f64,
    last_q: Vec<f64>,
    truths: Vec<Option<ImageState>>,
    true_joints: Vec<Vec<f64>>,
    /// Why the judge halted the run, when it did.
    halted: Option<RunFailure>,
}

impl Watch {
    fn new(q0: &[f64], judged_in_3d: bool) -> Self {
        Self {
            executed: Vec::new(),
            collided: false,
            judged: 0,
            end_clearance: None,
            min_clearance: if judged_in_3d {
                f64::INFINITY
            } else {
                f64::NAN
            },
            nearest: String::new(),
            joint_len: 0.0,
            last_q: q0.to_vec(),
            truths: Vec::new(),
            true_joints: Vec::new(),
            halted: None,
        }
    }

    /// Judges one step from the simulator's ground truth: `Err` with the
    /// reason when the run must halt (a contact in 3-D or of the bare
    /// chain, a joint limit, the rehearsal's end).
    fn step(
        &mut self,
        drive: &Drive<'_>,
        step: &servo_adaptive::StepLog,
        sim: &SimPanda,
    ) -> Result<(), RunFailure> {
        let truth = sim.ground_truth();
        if let Some(observer) = drive.observer {
            (observer.0)(&LiveStep {
                step,
                n_waypoints: drive.path.len(),
                true_q_rad: &truth.q_rad,
                true_qdot_rad_s: &truth.moving_qdot_rad_s,
            });
        }
        if let Some(judge) = drive.judge {
            self.judge_3d(judge, sim.trail())?;
        }
        self.joint_len += truth
            .moving_q_rad
            .iter()
            .zip(&self.last_q)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt();
        self.last_q.clone_from(&truth.moving_q_rad);
        self.true_joints.push(truth.moving_q_rad.clone());
        let points: Option<Vec<[f64; 2]>> =
            sim.project_keypoints(&truth.q_rad).into_iter().collect();
        let state = points.and_then(|p| ImageState::new(&p).ok());
        self.truths.push(state.clone());
        if let Some(state) = state {
            let hit = drive.checker.state_hits_bare(&state);
            self.executed.push(state);
            if hit {
                self.collided = true;
                return Err(RunFailure::ChainContact);
            }
        }
        if let Some(j) = truth.first_limit_joint {
            return Err(RunFailure::JointLimit { joint: j });
        }
        if let Some(secs) = drive.dry_run_secs
            && step.t_secs >= secs
        {
            return Err(RunFailure::RehearsalEnded { secs });
        }
        Ok(())
    }

    /// Sweeps the 3-D judge over the trail since the last step.
    fn judge_3d(
        &mut self,
        judge: &Judge,
        trail: &[[f64; hal_panda::kinematics::N_JOINTS]],
    ) -> Result<(), RunFailure> {
        let from = self.judged.saturating_sub(1);
        if trail.len() <= from {
            return Ok(());
        }
        let sweep = judge.sweep(
            &trail[from..],
            self.end_clearance.filter(|_| self.judged > 0),
        );
        self.judged = trail.len();
        self.end_clearance = Some(sweep.end_clearance_m);
        if sweep.min_clearance.distance_m < self.min_clearance {
            self.min_clearance = sweep.min_clearance.distance_m;
            self.nearest = format!(
                "{} - {}",
                sweep.min_clearance.part, sweep.min_clearance.body
            );
        }
        if let Some(c) = sweep.contact {
            self.collided = true;
            self.min_clearance = 0.0;
            self.nearest = format!("{} - {}", c.part, c.body);
            return Err(RunFailure::Contact {
                part: c.part.to_string(),
                body: (c.body != "table").then(|| c.body.to_string()),
            });
        }
        Ok(())
    }
}

/// Writes the error log as CSV: one row per step. `true_joints_rad`, when
/// given (a simulated run), adds the simulator's true joint angles after
/// each step in columns named `true_q{j}_rad` (ground truth, which the
/// controller never saw), so outside tools can re-judge the run.
pub fn write_csv(path: &Path, log: &RunLog, true_joints_rad: Option<&[Vec<f64>]>) -> Result<()> {
    kspace_types::container::write_atomic(path, &csv_bytes(log, true_joints_rad)?).map_err(
        |source| StudyError::Write {
            path: path.to_owned(),
            source,
        },
    )
}

/// The CSV [`write_csv`] writes, in memory (to send rather than save).
///
/// # Errors
/// When the CSV writer fails (it writes to memory, so only on a bug).
pub fn csv_bytes(log: &RunLog, true_joints_rad: Option<&[Vec<f64>]>) -> Result<Vec<u8>> {
    let n_joints = log.steps.first().map_or(0, |s| s.qdot_rad_s.len());
    // A run the judge stopped has one truth more than logged steps.
    let truth = true_joints_rad.filter(|t| t.len() >= log.steps.len());
    let n_true = truth.and_then(|t| t.first()).map_or(0, Vec::len);
    let mut header: Vec<String> = ["t_secs", "waypoint", "error_px", "ee_error_px"]
        .map(str::to_owned)
        .to_vec();
    header.extend((0..n_joints).map(|j| format!("qdot{j}_rad_s")));
    header.extend((0..n_true).map(|j| format!("true_q{j}_rad")));
    let mut csv = csv::Writer::from_writer(Vec::new());
    csv.write_record(&header)?;
    for (k, s) in log.steps.iter().enumerate() {
        let mut row = vec![
            format!("{:.2}", s.t_secs),
            s.waypoint
                .map_or_else(|| "init".to_owned(), |w| w.to_string()),
            format!("{:.3}", s.error_px),
            format!("{:.3}", s.ee_error_px),
        ];
        row.extend(s.qdot_rad_s.iter().map(|q| format!("{q:.5}")));
        if let Some(t) = truth {
            row.extend(t[k].iter().map(|q| format!("{q:.5}")));
        }
        csv.write_record(&row)?;
    }
    csv.into_inner()
        .map_err(|e| StudyError::Csv(e.into_error().into()))
}
