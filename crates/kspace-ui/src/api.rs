//! The JSON the page's API answers and its event stream carries, as types
//! (`docs/ui.md` lists the routes). A number that has no value (NaN: the
//! error before the first waypoint) travels as `null`.

use serde::Serialize;

use crate::app::PlanView;

/// `GET /api/info`: what the page needs once.
#[derive(Debug, Clone, Serialize)]
pub struct Info {
    /// Width and height of the camera's images, pixels.
    pub image_size: [u32; 2],
    /// Keypoints per image state.
    pub n_keypoints: usize,
    /// The roadmaps the page plans on, by index.
    pub roadmaps: Vec<RoadmapInfo>,
    /// Every node's tool tip (of the first roadmap): the dataset's
    /// coverage, where a click picks a goal.
    pub coverage: Vec<[f64; 2]>,
    /// How far from a tool tip a click may land to pick it, pixels.
    pub goal_pick_radius_px: f64,
    /// Real-time factor of simulated runs.
    pub speed: f64,
    /// The robot, in words.
    pub robot: String,
    /// The camera, in words.
    pub camera: String,
    /// Whether the arm is the simulator's (it can be placed; its joint
    /// velocities are ground truth).
    pub simulated: bool,
    /// Whether the camera streams (the page polls its frames).
    pub live: bool,
    /// The question a run of a real robot must be confirmed with (none
    /// when nothing real moves).
    pub confirm: Option<String>,
    /// Whether runs are rehearsals (commands checked, never sent).
    pub rehearsal: bool,
    /// Where the scene is saved, if anywhere.
    pub scene_path: Option<String>,
}

/// One loaded roadmap.
#[derive(Debug, Clone, Serialize)]
pub struct RoadmapInfo {
    /// How the page names it ("image (image.kspr)").
    pub name: String,
    /// Its metric: `image`, `learned` or `joint`.
    pub metric: String,
}

/// `GET /api/observed`: what the camera sees of the arm now.
#[derive(Debug, Clone, Serialize)]
pub struct Observed {
    /// The observed keypoints, base to tip.
    pub observed: Vec<[f64; 2]>,
    /// The camera does not see every keypoint: nothing is planned or run
    /// until it does.
    pub lost_sight: bool,
    /// On a rig, the keypoints its last observation missed.
    pub missing: Option<Vec<usize>>,
    /// On a rig, the camera's last fault.
    pub camera_error: Option<String>,
    /// Whether a run is in progress.
    pub running: bool,
}

/// `GET /api/state`: everything the page draws.
#[derive(Debug, Clone, Serialize)]
pub struct State {
    /// What the camera sees.
    #[serde(flatten)]
    pub seen: Observed,
    /// The goal picked, if any.
    pub goal: Option<Goal>,
    /// The last plan.
    pub plan: Option<PlanView>,
    /// Whether the plan still starts where the arm is.
    pub plan_is_current: bool,
    /// The controlling page's seat.
    pub controller: Option<u64>,
    /// The last run's summary.
    pub last_run: Option<RunSummary>,
}

/// A goal: a node of the first roadmap and its keypoints.
#[derive(Debug, Clone, Serialize)]
pub struct Goal {
    /// The node.
    pub node: usize,
    /// Its keypoints, base to tip.
    pub keypoints: Vec<[f64; 2]>,
}

/// `GET /api/robot`.
#[derive(Debug, Clone, Serialize)]
pub struct Robot {
    /// The robot, in words.
    pub robot: String,
    /// Whether a run is in progress.
    pub running: bool,
    /// The moving joints' velocities, rad/s: the simulator's true ones, or
    /// a rig's last commanded ones (zero once stopped).
    pub qdot_rad_s: Vec<f64>,
    /// Not running and every velocity zero.
    pub at_rest: bool,
    /// Whether the velocities are the simulator's ground truth.
    pub ground_truth: bool,
}

/// How a run ended, as the page shows it.
#[derive(Debug, Clone, Default, Serialize)]
pub struct RunSummary {
    /// Whether the goal was reached.
    pub success: bool,
    /// Why not, when it was not.
    pub failure: Option<String>,
    /// Whether it was a rehearsal.
    pub rehearsal: bool,
    /// The keypoint error at the end, pixels.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_error_px: Option<f64>,
    /// Waypoints reached (absent when the run never started).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub waypoints_reached: Option<usize>,
    /// Waypoints on the path.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub waypoints: Option<usize>,
    /// The run's duration, seconds of its clock.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub execution_secs: Option<f64>,
    /// On a rig, control periods the arm was held still.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub held_frames: Option<usize>,
    /// On the simulator, the least 3-D clearance, metres (ground truth).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_clearance_m: Option<f64>,
    /// On the simulator, which part of the arm came closest to what.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub nearest: Option<String>,
    /// On the simulator, whether the arm touched an obstacle or the table.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub collided: Option<bool>,
    /// On the simulator, the true joint velocities at the end, rad/s.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_qdot_rad_s: Option<Vec<f64>>,
    /// Whether the arm was left at rest.
    pub at_rest: bool,
}

/// `PUT /api/scene`.
#[derive(Debug, Clone, Serialize)]
pub struct SceneSaved {
    /// Obstacles in the scene now.
    pub obstacles: usize,
    /// Where it was written, if anywhere.
    pub saved_to: Option<String>,
}

/// `POST /api/scene/detect`: obstacles proposed, not applied.
#[derive(Debug, Clone, Serialize)]
pub struct Proposed {
    /// In the scene JSON's obstacle format.
    pub obstacles: Vec<collision_polygon::Obstacle>,
}

/// `POST /api/place`.
#[derive(Debug, Clone, Serialize)]
pub struct Placed {
    /// The node the simulated arm was placed at.
    pub placed_at: usize,
}

/// `POST /api/run`.
#[derive(Debug, Clone, Serialize)]
pub struct Started {
    /// Always `true`: a run that cannot start is an error instead.
    pub started: bool,
    /// Waypoints on the path.
    pub waypoints: usize,
}

/// `POST /api/stop`.
#[derive(Debug, Clone, Serialize)]
pub struct Stopping {
    /// Whether a run was asked to stop.
    pub stopping: bool,
    /// Why not, when nothing was running.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
}

/// `POST /api/control`.
#[derive(Debug, Clone, Serialize)]
pub struct Control {
    /// The seat of the page that controls the robot now.
    pub controller: u64,
}

/// `POST /api/run/confirm`: a real arm's run confirmed once, by this
/// page, for this plan.
#[derive(Debug, Clone, Serialize)]
pub struct RunConfirmation {
    /// What `POST /api/run` takes back as `{"confirm": ...}`.
    pub confirmation: String,
    /// The plan it confirms.
    pub plan: String,
    /// How long it waits for the run, seconds.
    pub expires_in_secs: u64,
}

/// An error answer, with a 400, 409, 422 or 500 status.
#[derive(Debug, Clone, Serialize)]
pub struct ErrorAnswer {
    /// What went wrong, for the page to show.
    pub error: String,
}

/// What `GET /api/events` streams, one JSON object per event, told apart
/// by `type`.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Event {
    /// The first event a page gets: its id, told to it alone.
    Hello {
        /// The page's secret id (its `x-client` header).
        client: String,
        /// The page's seat: what the other pages know it by.
        seat: u64,
        /// The controlling page's seat.
        controller: Option<u64>,
        /// Whether a run is in progress.
        running: bool,
    },
    /// Pages, control or the run changed.
    Status {
        /// What happened.
        message: String,
        /// The controlling page's seat.
        controller: Option<u64>,
        /// Pages connected.
        pages: usize,
        /// Whether a run is in progress.
        running: bool,
    },
    /// A control step of the run.
    Step {
        /// The run's clock, seconds.
        t: f64,
        /// The waypoint being servoed to (none while the Jacobian is
        /// estimated).
        waypoint: Option<usize>,
        /// Waypoints on the path.
        n_waypoints: usize,
        /// The keypoint error, pixels.
        error_px: Option<f64>,
        /// The tool tip's error, pixels.
        ee_error_px: Option<f64>,
        /// The command, rad/s.
        qdot: Vec<f64>,
        /// The keypoints the controller saw.
        keypoints: Vec<[f64; 2]>,
    },
    /// A run started.
    RunStart {
        /// Waypoints on the path.
        waypoints: usize,
    },
    /// A run ended.
    RunEnd {
        /// How.
        summary: RunSummary,
    },
    /// The scene changed.
    Scene,
    /// The goal changed.
    Goal,
    /// A plan was made.
    Plan,
    /// The arm was placed.
    Moved,
}
