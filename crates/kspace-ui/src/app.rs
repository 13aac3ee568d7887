//! What the page works on, without HTTP: the simulated world (the arm at
//! rest between runs, the boxes the camera sees), the scene being drawn,
//! the goal, the last plan, the run in progress and who controls it.
//! Every method returns a [`UiError`] the page can show as it is.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use tokio::sync::broadcast;

use collision_polygon::{
    CheckMode, DetectConfig, PolygonChecker, Scene, obstacles_from_difference,
};
use hal_panda::kinematics::N_JOINTS;
use kspace_sim::panda::render::Renderer;
use kspace_sim::panda::{SimConfig, SimPanda};
use kspace_study::StudyError;
use kspace_study::rig_run::{RigOutcome, RigRun};
use kspace_study::roadmaps::AnyMetric;
use kspace_study::sim_run::{
    Controller, LiveStep, SimRunOptions, StepObserver, Vision, csv_bytes, judge_of, simulate_with,
};
use kspace_types::{ImageState, Interrupt, JointVector, KeypointCamera, KeypointDetector, Sample};
use kspace_vision::TorchDetector;
use lazy_prm::{Endpoint, PathStep, Roadmap};
use servo_adaptive::{ServoConfig, StepLog};

use crate::api::{
    Control, Event, Goal, Info, Observed, Placed, Proposed, RoadmapInfo, Robot, RunConfirmation,
    RunSummary, SceneSaved, Started, State, Stopping,
};
use crate::error::PageError;
use crate::rig::{Motion, RigConfig, RigWorker, RunJob};
use crate::security::Confirmation;

mod edit;
mod run;

/// How far from a click a dataset state's tool tip may lie for the click
/// to pick it as the goal, pixels.
pub const GOAL_PICK_RADIUS_PX: f64 = 30.0;

/// Checked edges a plan's answer draws at most (the rest are counted).
pub const MAX_DRAWN_EDGES: usize = 20_000;

/// On a rig, how far (pixels, any keypoint) the arm may seem to have moved
/// between planning and running before the page asks for a new plan: a
/// live camera's keypoints never come twice the same.
pub const RIG_START_TOLERANCE_PX: f64 = 10.0;

/// What the page sees and drives.
pub enum Devices {
    /// The simulated Panda and the simulator's exact keypoints.
    Simulator,
    /// The simulated Panda seen through its rendered camera and a keypoint
    /// detector: the start is what the detector finds, runs servo on
    /// detected (tracked) keypoints.
    SimulatorVision(Vision),
    /// A camera that gives pictures and a robot, real or rehearsing
    /// ([`crate::rig`]).
    Rig(RigConfig),
}

/// The simulator's eyes, or the rig's worker.
// One per page server, never moved after start: the size does not matter.
#[allow(clippy::large_enum_variant)]
enum Eyes {
    Sim {
        renderer: Renderer,
        empty: Renderer,
        /// The rendered camera's detector, and how runs see.
        vision: Option<(Vision, Mutex<TorchDetector>)>,
    },
    Rig(RigWorker),
}

/// An error the page shows, with the HTTP status it travels with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum UiError {
    /// The request itself is malformed (400).
    BadInput(String),
    /// Well formed, but cannot be done (422): no path, a goal outside the
    /// dataset's coverage, an arm the camera cannot see.
    Refused(String),
    /// Not now or not by this page (409): another page controls the
    /// robot, a run is in progress.
    Conflict(String),
    /// Too many requests of this kind (429): come back later.
    TooMany(String),
    /// The server failed (500).
    Internal(String),
}

impl UiError {
    /// The message.
    pub fn message(&self) -> &str {
        match self {
            Self::BadInput(m)
            | Self::Refused(m)
            | Self::Conflict(m)
            | Self::TooMany(m)
            | Self::Internal(m) => m,
        }
    }
}

impl std::fmt::Display for UiError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.message())
    }
}

impl std::error::Error for UiError {}

fn internal(e: impl std::fmt::Display) -> UiError {
    UiError::Internal(e.to_string())
}

/// A roadmap the page can plan on.
pub struct LoadedRoadmap {
    /// How the page names it ("image (image.kspr)").
    pub name: String,
    /// The roadmap.
    pub roadmap: Roadmap<Sample>,
    /// Its metric (the learned model loaded and checked).
    pub metric: AnyMetric,
}

/// How the page's world and runs are set up.
#[derive(Debug, Clone)]
pub struct WorldConfig {
    /// How faithfully the simulator lags and errs.
    pub profile: kspace_sim::panda::SimProfile,
    /// The simulated Panda and camera, `profile` applied (its noise and
    /// seed are the runs' too).
    pub sim: SimConfig,
    /// What frames look like, the boxes in the world included.
    pub render: kspace_sim::panda::render::RenderConfig,
    /// The node of the first roadmap the arm starts at.
    pub start_node: usize,
    /// The edge test.
    pub check: CheckMode,
    /// The arm's radius around each segment of its chain, pixels.
    pub body_radii_px: Vec<f64>,
    /// The controller's settings.
    pub servo: ServoConfig,
    /// Real-time factor of simulated runs (1: as fast as the real arm).
    pub speed: f64,
    /// Where the page's scene is saved (and was loaded from).
    pub scene_path: Option<std::path::PathBuf>,
}

/// A plan the page asked for, kept to run and to show watchers.
#[derive(Debug, Clone, Serialize)]
pub struct PlanView {
    /// The plan's own id: a real arm's run is confirmed for it.
    pub id: String,
    /// Index of the roadmap it was planned on.
    pub roadmap: usize,
    /// The goal node.
    pub goal: usize,
    /// Every waypoint's keypoints, start first.
    pub waypoints: Vec<Vec<[f64; 2]>>,
    /// The roadmap node of each waypoint (none for the start state).
    pub nodes: Vec<Option<usize>>,
    /// Sum of the edge weights (the roadmap's metric).
    pub cost: f64,
    /// Edge collision checks the lazy search made.
    pub edges_checked: usize,
    /// Node collision checks.
    pub nodes_checked: usize,
    /// Edges found in collision.
    pub edges_invalidated: usize,
    /// Graph searches run.
    pub searches: usize,
    /// Planning time, milliseconds (wall clock).
    pub planning_ms: f64,
    /// The checked roadmap edges as tool-tip segments `[x0, y0, x1, y1,
    /// collides (0 or 1)]`, at most [`MAX_DRAWN_EDGES`].
    pub checked: Vec<[f64; 5]>,
    /// The start state the plan left from (a run needs the arm still there).
    #[serde(skip)]
    pub from: ImageState,
}

/// A finished run, for the page and its downloads.
#[derive(Debug, Clone)]
pub struct Finished {
    /// What the page shows.
    pub summary: RunSummary,
    /// The run's log, CSV (`run --log`'s columns).
    pub csv: Vec<u8>,
    /// The outcome, JSON (`run --json`'s fields).
    pub json: Vec<u8>,
}

struct Running {
    interrupt: Interrupt,
    thread: Option<std::thread::JoinHandle<()>>,
}

struct Inner {
    scene: Scene,
    /// The world's arm at rest (between runs): the moving joints, rad.
    moving_q: Vec<f64>,
    /// The arm now (during a run, after its last step), all joints, rad.
    q_rad: [f64; N_JOINTS],
    /// Its moving joints' true velocities now, rad/s.
    qdot_rad_s: Vec<f64>,
    /// What the camera saw of the arm at rest.
    observed: ImageState,
    /// The camera did not see the arm where the last run left it, so
    /// `observed` is stale until the arm is placed again.
    lost_sight: bool,
    goal: Option<usize>,
    plan: Option<PlanView>,
    run: Option<Running>,
    last_run: Option<Finished>,
    /// The pages with a live event stream: each one's secret id and its
    /// seat (the number other pages know it by).
    pages: std::collections::BTreeMap<String, u64>,
    /// The controlling page's secret id (always one of `pages`).
    controller: Option<String>,
    /// The next page's seat.
    next_seat: u64,
    /// A real arm's run the controlling page confirmed, waiting for it.
    confirmation: Option<Confirmation>,
    /// Frames rendered (their noise seeds).
    frame_seq: u64,
}

/// The page's server state. See the [module docs](self).
pub struct App {
    roadmaps: Mutex<Vec<LoadedRoadmap>>,
    names: Vec<String>,
    metric_names: Vec<String>,
    coverage: Vec<[f64; 2]>,
    n_keypoints: usize,
    image_size: [u32; 2],
    world: WorldConfig,
    eyes: Eyes,
    inner: Mutex<Inner>,
    events: broadcast::Sender<Arc<str>>,
    /// One obstacle proposal at a time, not too often.
    detect_gate: crate::security::DetectGate,
}

impl App {
    /// The world with `roadmaps` (the first one's nodes are the goals a
    /// click picks and, on the simulator, its `start_node` is where the arm
    /// starts), `scene` (obstacles drawn so far) and `devices`.
    ///
    /// # Errors
    /// No roadmap, roadmaps of different keypoint counts, a camera that
    /// tracks another count, a start node without joint angles, a scene
    /// for another image size, a renderer that cannot load its meshes, a
    /// detector or device that cannot be opened.
    pub fn new(
        roadmaps: Vec<LoadedRoadmap>,
        scene: Option<Scene>,
        world: WorldConfig,
        devices: Devices,
    ) -> crate::Result<Self> {
        let n_keypoints = Self::check_roadmaps(&roadmaps, &world)?;
        let first = &roadmaps[0];
        let (eyes, image_size, seen_keypoints) = Self::eyes(devices, &world)?;
        if seen_keypoints != n_keypoints {
            return Err(PageError::Setup(format!(
                "the roadmaps have {n_keypoints} keypoints, the camera tracks {seen_keypoints}"
            )));
        }
        let scene = scene.unwrap_or_else(|| Scene::empty(image_size));
        if scene.image_size != image_size {
            return Err(PageError::Setup(format!(
                "the scene is drawn on {}x{} images, the camera's are {}x{}",
                scene.image_size[0], scene.image_size[1], image_size[0], image_size[1]
            )));
        }
        let q0 = match &eyes {
            Eyes::Rig(_) => None,
            Eyes::Sim { .. } => Some(Self::start_joints(first, world.start_node)?),
        };
        let coverage = first
            .roadmap
            .nodes()
            .iter()
            .filter_map(|n| n.image.points().last())
            .collect();
        // Until the camera has seen the arm: a placeholder, never planned from.
        let placeholder = first
            .roadmap
            .nodes()
            .first()
            .map(|n| n.image.clone())
            .ok_or_else(|| PageError::Setup(format!("{} has no nodes", first.name)))?;
        let names = roadmaps.iter().map(|r| r.name.clone()).collect();
        let metric_names = roadmaps
            .iter()
            .map(|r| r.roadmap.metric_name().to_owned())
            .collect();
        let mut app = Self {
            roadmaps: Mutex::new(roadmaps),
            names,
            metric_names,
            coverage,
            n_keypoints,
            image_size,
            world,
            eyes,
            inner: Mutex::new(Inner {
                scene,
                moving_q: Vec::new(),
                q_rad: [0.0; N_JOINTS],
                qdot_rad_s: Vec::new(),
                observed: placeholder,
                lost_sight: false,
                goal: None,
                plan: None,
                run: None,
                last_run: None,
                pages: std::collections::BTreeMap::new(),
                controller: None,
                next_seat: 1,
                confirmation: None,
                frame_seq: 0,
            }),
            events: broadcast::channel(1024).0,
            detect_gate: crate::security::DetectGate::default(),
        };
        app.first_look(q0)?;
        Ok(app)
    }

    /// The roadmaps' common keypoint count, checked against each other and
    /// the body radii.
    fn check_roadmaps(roadmaps: &[LoadedRoadmap], world: &WorldConfig) -> crate::Result<usize> {
        let Some(first) = roadmaps.first() else {
            return Err(PageError::Setup(
                "the page needs at least one roadmap".into(),
            ));
        };
        let n_keypoints = first.roadmap.n_keypoints();
        if let Some(other) = roadmaps
            .iter()
            .find(|r| r.roadmap.n_keypoints() != n_keypoints)
        {
            return Err(PageError::Setup(format!(
                "{} has {} keypoints, {} has {n_keypoints}: the roadmaps must come from one camera and arm",
                other.name,
                other.roadmap.n_keypoints(),
                first.name
            )));
        }
        let radii = world.body_radii_px.len();
        if radii != 0 && radii + 1 != n_keypoints {
            return Err(PageError::Setup(format!(
                "{radii} body radii for a chain of {n_keypoints} keypoints: give one radius per segment ({}), or none",
                n_keypoints - 1
            )));
        }
        Ok(n_keypoints)
    }

    /// The moving joints of `first`'s node `start_node`, where the
    /// simulated arm starts.
    fn start_joints(first: &LoadedRoadmap, start_node: usize) -> crate::Result<Vec<f64>> {
        let Some(start) = first.roadmap.nodes().get(start_node) else {
            return Err(PageError::Setup(format!(
                "start node {start_node} does not exist ({} has {} nodes)",
                first.name,
                first.roadmap.n_nodes()
            )));
        };
        let Some(q0) = &start.joints_rad else {
            return Err(PageError::Setup(format!(
                "node {start_node} of {} has no recorded joint angles to place the simulated arm at",
                first.name
            )));
        };
        Ok(q0.clone().into())
    }

    /// What the camera sees first: the simulated arm placed at `q0`, or
    /// the rig's camera now (an arm it does not see whole is noted, not an
    /// error: the page waits for it).
    fn first_look(&mut self, q0: Option<Vec<f64>>) -> crate::Result<()> {
        match q0 {
            Some(q0) => {
                let (observed, q_rad) = self
                    .look(&q0)
                    .map_err(|e| PageError::Setup(e.to_string()))?;
                let inner = self
                    .inner
                    .get_mut()
                    .map_err(|_| PageError::Setup("the page's state is poisoned".into()))?;
                inner.moving_q = q0;
                inner.q_rad = q_rad;
                inner.observed = observed;
            }
            None => {
                let seen = self.rig().map(RigWorker::look);
                let inner = self
                    .inner
                    .get_mut()
                    .map_err(|_| PageError::Setup("the page's state is poisoned".into()))?;
                match seen {
                    Some(Ok(observed)) => inner.observed = observed,
                    Some(Err(e)) => {
                        tracing::warn!("the camera does not see the whole arm yet: {e}");
                        inner.lost_sight = true;
                    }
                    None => {}
                }
            }
        }
        Ok(())
    }

    /// What the page sees through: the simulator's eyes (its camera and
    /// renderers, a detector when it sees through one) or a rig's worker;
    /// with the image size and the keypoints the camera tracks.
    fn eyes(devices: Devices, world: &WorldConfig) -> crate::Result<(Eyes, [u32; 2], usize)> {
        Ok(match devices {
            Devices::Rig(cfg) => {
                let (worker, size, n) = RigWorker::start(cfg)?;
                (Eyes::Rig(worker), size, n)
            }
            sim => {
                let panda = SimPanda::new(world.sim.clone())?;
                let renderer = Renderer::new(world.sim.camera.clone(), world.render.clone())?;
                let empty = renderer.with_config(kspace_sim::panda::render::RenderConfig {
                    boxes: Vec::new(),
                    ..world.render.clone()
                });
                let size = panda.image_size_px();
                let vision = match sim {
                    Devices::SimulatorVision(v) => {
                        let d = TorchDetector::load(&v.detector, panda.n_keypoints(), size)
                            .map_err(|source| StudyError::Detector {
                                path: v.detector.clone(),
                                source,
                            })?;
                        Some((v, Mutex::new(d)))
                    }
                    _ => None,
                };
                (
                    Eyes::Sim {
                        renderer,
                        empty,
                        vision,
                    },
                    size,
                    panda.n_keypoints(),
                )
            }
        })
    }

    /// The rig's worker, when the page drives a rig.
    fn rig(&self) -> Option<&RigWorker> {
        match &self.eyes {
            Eyes::Rig(w) => Some(w),
            Eyes::Sim { .. } => None,
        }
    }

    /// On a rig, a fresh complete observation becomes the observed state
    /// (or the camera has lost sight of the arm); on the simulator, which
    /// sees the arm only where it was placed or stopped, nothing.
    fn look_again(&self) -> Result<(), UiError> {
        let Some(w) = self.rig() else {
            return Ok(());
        };
        let seen = w.look();
        let mut inner = self.lock();
        match seen {
            Ok(state) => {
                inner.observed = state;
                inner.lost_sight = false;
                Ok(())
            }
            Err(e) => {
                inner.lost_sight = true;
                Err(UiError::Refused(format!("{}: {e}", w.camera)))
            }
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        // A panic while holding the lock leaves plain data behind; keep serving.
        self.inner
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Sends `event` to every page.
    fn broadcast(&self, event: &Event) {
        // No page listening is not an error.
        let text = serde_json::to_string(event).unwrap_or_default();
        let _ = self.events.send(Arc::from(text));
    }

    /// Every page's event stream (JSON texts).
    pub fn subscribe(&self) -> broadcast::Receiver<Arc<str>> {
        self.events.subscribe()
    }

    /// The arm placed at `moving_q` as the camera sees it at rest: its
    /// observed state (the detector's, through the rendered camera) and
    /// all its joints.
    fn look(&self, moving_q: &[f64]) -> Result<(ImageState, [f64; N_JOINTS]), UiError> {
        let Eyes::Sim {
            renderer, vision, ..
        } = &self.eyes
        else {
            return Err(UiError::Refused(
                "the page places only the simulated arm".into(),
            ));
        };
        let mut sim = SimPanda::new(self.world.sim.clone()).map_err(internal)?;
        sim.set_moving_joints(moving_q)
            .map_err(|e| UiError::Refused(format!("cannot place the arm there: {e}")))?;
        let q_rad = sim.ground_truth().q_rad;
        // A camera that misses keypoints now and then gets a few tries.
        for attempt in 0..20u64 {
            let state = match vision {
                None => sim.capture().map_err(internal)?.complete_state(),
                Some((v, detector)) => {
                    let frame = renderer.render(attempt, 0.0, &q_rad, &[0.0; N_JOINTS]);
                    let found = detector
                        .lock()
                        .map_err(internal)?
                        .detect(&frame)
                        .map_err(internal)?;
                    let points: Option<Vec<[f64; 2]>> = found
                        .iter()
                        .map(|d| d.filter(|d| d.confidence >= v.min_confidence).map(|d| d.px))
                        .collect();
                    points.and_then(|p| ImageState::new(&p).ok())
                }
            };
            if let Some(state) = state {
                return Ok((state, q_rad));
            }
        }
        Err(UiError::Refused(
            "the camera does not see every keypoint of the arm at this pose".into(),
        ))
    }

    // ----- pages and control -----

    /// A page joins with its event stream: it gets a secret id (its
    /// `x-client` header, told to it alone) and a seat (what other pages
    /// know it by), and controls the robot when no other page does.
    /// Returns its id and the hello event it gets first.
    ///
    /// # Errors
    /// [`UiError::Internal`] when the system gives no randomness.
    pub fn join(&self) -> Result<(String, Event), UiError> {
        let id = crate::security::secret().map_err(UiError::Internal)?;
        let mut inner = self.lock();
        let seat = inner.next_seat;
        inner.next_seat += 1;
        inner.pages.insert(id.clone(), seat);
        if inner.controller.is_none() {
            inner.controller = Some(id.clone());
        }
        let hello = Event::Hello {
            client: id.clone(),
            seat,
            controller: Self::controller_seat(&inner),
            running: inner.run.is_some(),
        };
        drop(inner);
        self.broadcast_status("a page joined");
        Ok((id, hello))
    }

    /// The controlling page's seat.
    fn controller_seat(inner: &Inner) -> Option<u64> {
        inner
            .controller
            .as_ref()
            .and_then(|c| inner.pages.get(c).copied())
    }

    /// A page left (closed, or its event stream was lost). When it was the
    /// controlling page, a run in progress stops at once, whoever started
    /// it, and a confirmation it gave lapses.
    pub fn leave(&self, id: &str) {
        let mut inner = self.lock();
        inner.pages.remove(id);
        if inner.controller.as_deref() != Some(id) {
            return;
        }
        inner.controller = None;
        inner.confirmation = None;
        let stopped = inner.run.as_ref().map(|r| r.interrupt.trigger()).is_some();
        drop(inner);
        self.broadcast_status(if stopped {
            "the controlling page went away: the run was stopped"
        } else {
            "the controlling page went away: any page may take control"
        });
    }

    /// The page `id` takes control when no page has it. Only a page with a
    /// live event stream can: an id the server never issued, or one whose
    /// page went away, is refused.
    ///
    /// # Errors
    /// [`UiError::Conflict`] when another page controls the robot or `id`
    /// names no live page.
    pub fn take_control(&self, id: Option<&str>) -> Result<Control, UiError> {
        let mut inner = self.lock();
        let Some(id) = id.filter(|id| inner.pages.contains_key(*id)) else {
            return Err(UiError::Conflict(
                "this page has no live event stream (open /api/events first): only a connected page can take control".into(),
            ));
        };
        match &inner.controller {
            Some(c) if !crate::security::same_secret(c, id) => {
                return Err(UiError::Conflict(
                    "another page controls the robot; this one watches".into(),
                ));
            }
            _ => inner.controller = Some(id.to_owned()),
        }
        let seat = inner.pages.get(id).copied().unwrap_or_default();
        drop(inner);
        self.broadcast_status("control taken");
        Ok(Control { controller: seat })
    }

    fn require_control(&self, inner: &Inner, id: Option<&str>) -> Result<(), UiError> {
        match (&inner.controller, id) {
            (Some(c), Some(id)) if crate::security::same_secret(c, id) => Ok(()),
            (None, _) => Err(UiError::Conflict(
                "no page controls the robot: take control first".into(),
            )),
            _ => Err(UiError::Conflict(
                "another page controls the robot; this one watches".into(),
            )),
        }
    }

    /// The planner's and the run's checker for `scene`.
    fn checker(&self, scene: &Scene) -> Result<PolygonChecker, UiError> {
        PolygonChecker::new(scene, self.world.check)
            .and_then(|c| c.with_body_radii(self.world.body_radii_px.clone()))
            .map_err(|e| UiError::BadInput(e.to_string()))
    }

    /// Refuses to plan or run from where the camera lost sight of the arm
    /// (its last observed state is from before the run).
    fn require_seen(inner: &Inner) -> Result<(), UiError> {
        if inner.lost_sight {
            Err(UiError::Refused(
                "the camera does not see every keypoint of the arm: place it where it does".into(),
            ))
        } else {
            Ok(())
        }
    }

    fn require_idle(inner: &Inner) -> Result<(), UiError> {
        if inner.run.is_some() {
            Err(UiError::Conflict(
                "a run is in progress: stop it first".into(),
            ))
        } else {
            Ok(())
        }
    }

    fn broadcast_status(&self, message: &str) {
        let inner = self.lock();
        let status = Event::Status {
            message: message.to_owned(),
            controller: Self::controller_seat(&inner),
            pages: inner.pages.len(),
            running: inner.run.is_some(),
        };
        drop(inner);
        self.broadcast(&status);
    }

    // ----- what the page reads -----

    /// What the page needs once: image size, roadmaps, the dataset's
    /// coverage (every node's tool tip), limits, and what it drives.
    pub fn info(&self) -> Info {
        let (robot, camera, live, confirm, rehearsal) = match &self.eyes {
            Eyes::Sim { vision, .. } => (
                "simulated Panda".to_owned(),
                match vision {
                    None => "simulated camera (exact keypoints)".to_owned(),
                    Some((v, _)) => format!(
                        "rendered camera, detector {}",
                        v.detector.display()
                    ),
                },
                false,
                None,
                false,
            ),
            Eyes::Rig(w) => (
                w.robot.clone(),
                w.camera.clone(),
                w.live,
                (w.motion == Motion::Real).then(|| {
                    format!(
                        "This run moves the real robot ({}). Is its workspace clear and the emergency stop at hand?",
                        w.robot
                    )
                }),
                matches!(w.motion, Motion::Rehearsal { .. }),
            ),
        };
        Info {
            image_size: self.image_size,
            n_keypoints: self.n_keypoints,
            roadmaps: self
                .names
                .iter()
                .zip(&self.metric_names)
                .map(|(n, m)| RoadmapInfo {
                    name: n.clone(),
                    metric: m.clone(),
                })
                .collect(),
            coverage: self.coverage.clone(),
            goal_pick_radius_px: GOAL_PICK_RADIUS_PX,
            speed: self.world.speed,
            robot,
            camera,
            simulated: self.rig().is_none(),
            live,
            confirm,
            rehearsal,
            scene_path: self
                .world
                .scene_path
                .as_ref()
                .map(|p| p.display().to_string()),
        }
    }

    /// What the camera sees of the arm now (a live camera's latest complete
    /// view between runs): the small part of [`App::state`] a page polls.
    pub fn observed(&self) -> Observed {
        let seen = self.rig().map(RigWorker::seen);
        let inner = self.lock();
        Self::observed_of(&inner, seen)
    }

    /// The state the page shows as observed: a live camera's latest
    /// complete view, between runs; on a rig that has lost sight of the
    /// arm, none (not the stale state).
    fn shown_state<'a>(
        inner: &'a Inner,
        seen: Option<&'a crate::rig::Seen>,
    ) -> Option<&'a ImageState> {
        match seen {
            Some(s) if inner.run.is_none() => s
                .state
                .as_ref()
                .or((!inner.lost_sight).then_some(&inner.observed)),
            Some(_) if inner.lost_sight => None,
            _ => Some(&inner.observed),
        }
    }

    /// Whether `plan` still leaves from `observed`: exactly, on the
    /// simulator; within [`RIG_START_TOLERANCE_PX`] on a rig, whose live
    /// keypoints never come twice the same.
    fn plan_starts_at(&self, plan: &PlanView, observed: &ImageState) -> bool {
        match self.rig() {
            None => plan.from == *observed,
            Some(_) => max_deviation(&plan.from, observed) <= RIG_START_TOLERANCE_PX,
        }
    }

    fn observed_of(inner: &Inner, seen: Option<crate::rig::Seen>) -> Observed {
        let observed = Self::shown_state(inner, seen.as_ref());
        Observed {
            observed: observed.map(|o| o.points().collect()).unwrap_or_default(),
            lost_sight: inner.lost_sight,
            missing: seen.as_ref().map(|s| s.missing.clone()),
            camera_error: seen.and_then(|s| s.error),
            running: inner.run.is_some(),
        }
    }

    /// The state of everything the page draws: the observed keypoints,
    /// the goal, the plan, the run, the last run's summary.
    pub fn state(&self) -> State {
        let seen = self.rig().map(RigWorker::seen);
        let inner = self.lock();
        let goal = inner.goal.and_then(|g| {
            self.node_points(g)
                .map(|keypoints| Goal { node: g, keypoints })
        });
        let current = !inner.lost_sight
            && inner.plan.as_ref().is_some_and(|p| {
                Self::shown_state(&inner, seen.as_ref()).is_some_and(|o| self.plan_starts_at(p, o))
            });
        State {
            seen: Self::observed_of(&inner, seen),
            goal,
            plan: inner.plan.clone(),
            plan_is_current: current,
            controller: Self::controller_seat(&inner),
            last_run: inner.last_run.as_ref().map(|r| r.summary.clone()),
        }
    }

    /// The robot: running, and its joint velocities (on the simulator its
    /// true ones, ground truth; on a rig the last commanded ones, zero once
    /// stopped).
    pub fn robot(&self) -> Robot {
        let inner = self.lock();
        let peak = inner.qdot_rad_s.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let name = self.rig().map_or("simulated Panda", |w| w.robot.as_str());
        Robot {
            robot: name.to_owned(),
            running: inner.run.is_some(),
            qdot_rad_s: inner.qdot_rad_s.clone(),
            at_rest: inner.run.is_none() && peak < 1e-6,
            ground_truth: self.rig().is_none(),
        }
    }

    fn node_points(&self, node: usize) -> Option<Vec<[f64; 2]>> {
        let rms = self.roadmaps.lock().ok()?;
        Some(
            rms.first()?
                .roadmap
                .nodes()
                .get(node)?
                .image
                .points()
                .collect(),
        )
    }

    /// The scene being drawn.
    pub fn scene(&self) -> Scene {
        self.lock().scene.clone()
    }

    /// The camera's frame now (the rendered world, or the rig camera's
    /// latest frame), JPEG.
    ///
    /// # Errors
    /// When the frame cannot be encoded, or a rig's camera has given none.
    pub fn frame_jpeg(&self) -> Result<Vec<u8>, UiError> {
        let frame = match &self.eyes {
            Eyes::Sim { renderer, .. } => {
                let (q, seq) = {
                    let mut inner = self.lock();
                    inner.frame_seq += 1;
                    (inner.q_rad, inner.frame_seq)
                };
                renderer.render(seq, seq as f64 / 30.0, &q, &[0.0; N_JOINTS])
            }
            Eyes::Rig(w) => match w.latest.get() {
                Some((_, f)) => f,
                None => {
                    return Err(UiError::Refused(format!(
                        "{} has given no frame yet",
                        w.camera
                    )));
                }
            },
        };
        jpeg(&frame).map_err(internal)
    }

    // ----- what the controlling page changes -----
}

/// A goal pick: a node, or a click on the image.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
pub enum GoalPick {
    /// A node of the first roadmap.
    Node {
        /// Its id.
        node: usize,
    },
    /// A click, pixels: the node whose tool tip lies nearest.
    At {
        /// Column.
        x: f64,
        /// Row.
        y: f64,
    },
}

/// The largest distance between corresponding keypoints of two states,
/// pixels (infinite for different counts).
fn max_deviation(a: &ImageState, b: &ImageState) -> f64 {
    if a.n_keypoints() != b.n_keypoints() {
        return f64::INFINITY;
    }
    a.points()
        .zip(b.points())
        .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
        .fold(0.0, f64::max)
}

/// A frame as a JPEG (quality 85), in pure Rust.
///
/// # Errors
/// A frame too large for the format (over 65,535 px a side).
fn jpeg(frame: &kspace_types::Frame) -> Result<Vec<u8>, String> {
    let side = |v: u32| u16::try_from(v).map_err(|_| format!("a frame {v} px wide or high"));
    let (w, h) = (side(frame.width())?, side(frame.height())?);
    let mut out = Vec::with_capacity(frame.rgb().len() / 8);
    jpeg_encoder::Encoder::new(&mut out, 85)
        .encode(frame.rgb(), w, h, jpeg_encoder::ColorType::Rgb)
        .map_err(|e| e.to_string())?;
    Ok(out)
}

/// JSON has no NaN: an undefined number travels as null.
fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}
