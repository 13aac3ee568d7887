//! What the study records and reports: each trial's record, the tables'
//! cells and means, Table I's times, Table II's lengths, the vision runs,
//! the figures' paths, and the whole [`Study`].

use super::*;

/// A planned path's measures (Table III).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct PathStats {
    /// Waypoints (states) along it.
    pub waypoints: usize,
    /// Joint distance over the path (ground truth), rad.
    pub joint_total_rad: f64,
    /// Keypoint distance over the path, px.
    pub px_total: f64,
    /// Mean joint distance between waypoints, rad.
    pub joint_between_waypoints_rad: f64,
    /// Mean keypoint distance between waypoints, px.
    pub px_between_waypoints: f64,
}

impl PathStats {
    pub(super) fn of(states: &[Sample]) -> Self {
        let joints: Vec<f64> = states
            .windows(2)
            .map(|w| joint_dist(&w[0], &w[1]))
            .collect();
        let px: Vec<f64> = states
            .windows(2)
            .map(|w| w[0].image.euclidean_px(&w[1].image).unwrap_or(f64::NAN))
            .collect();
        Self {
            waypoints: states.len(),
            joint_total_rad: joints.iter().sum(),
            px_total: px.iter().sum(),
            joint_between_waypoints_rad: mean(&joints),
            px_between_waypoints: mean(&px),
        }
    }
}

/// One trial of one method: the per-trial record of `results.json`.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct TrialRecord {
    /// The seed whose draw made the trial.
    pub seed: u64,
    /// Its table.
    pub group: Group,
    /// Its scene.
    pub scene: String,
    /// Start node.
    pub start: usize,
    /// Goal node.
    pub goal: usize,
    /// What drove it.
    pub method: Method,
    /// Whether a path was found (APF: always).
    pub planned: bool,
    /// The query's wall time, seconds (none for APF).
    pub plan_secs: Option<f64>,
    /// The planned path's measures.
    pub path: Option<PathStats>,
    /// Goal reached, no true collision, joints within limits.
    pub success: bool,
    /// Why not (written as its sentence).
    #[serde(serialize_with = "crate::failure::as_sentence")]
    #[schemars(with = "Option<String>")]
    pub failure: Option<RunFailure>,
    /// The failure with its numbers blanked, for counting alike ones.
    pub failure_kind: Option<String>,
    /// Whether the arm touched a body or the table (ground truth).
    pub collided: bool,
    /// The arm's least distance to the bodies and the table over the run,
    /// metres (none when nothing ran).
    pub min_clearance_m: Option<f64>,
    /// Which part came closest to what.
    pub nearest: Option<String>,
    /// Whether a joint hit its position limit.
    pub hit_joint_limit: bool,
    /// The paper's control metrics, simulated seconds (none when nothing
    /// ran).
    pub control: Option<ControlMetrics>,
    /// Final feature error, px: the norm of the servo's feature error at
    /// its last step that measured one, at the goal or where it stopped
    /// (none when nothing ran).
    pub final_error_px: Option<f64>,
    /// Joint motion executed (ground truth), rad.
    pub executed_joint_rad: Option<f64>,
    /// The camera delay the servo estimated, seconds.
    pub camera_delay_secs: Option<f64>,
    /// Control periods the joint envelope slowed a joint.
    pub envelope_clamps: Option<usize>,
}

/// Means of the control metrics over some runs (simulated seconds; each
/// over the runs that have it). The plain fields are ours (the remaining
/// path error, `servo_adaptive::score`); the `authors_` ones are the same
/// figures as the authors' script computes them, which the paper reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct ControlMeans {
    /// Runs averaged.
    pub runs: usize,
    /// System rise time.
    pub system_rise_secs: f64,
    /// System settling time.
    pub system_settling_secs: f64,
    /// End-effector rise time.
    pub ee_rise_secs: f64,
    /// End-effector settling time.
    pub ee_settling_secs: f64,
    /// Overshoot, percent.
    pub overshoot_pct: f64,
    /// Execution time.
    pub execution_secs: f64,
    /// System rise time, the authors' script.
    pub authors_system_rise_secs: f64,
    /// System settling time, the authors' script.
    pub authors_system_settling_secs: f64,
    /// End-effector rise time, the authors' script.
    pub authors_ee_rise_secs: f64,
    /// End-effector settling time, the authors' script.
    pub authors_ee_settling_secs: f64,
    /// Overshoot, percent, the authors' script.
    pub authors_overshoot_pct: f64,
}

impl ControlMeans {
    pub(super) fn of<'a>(runs: impl Iterator<Item = &'a ControlMetrics>) -> Self {
        let runs: Vec<&ControlMetrics> = runs.collect();
        let pick = |f: &dyn Fn(&ControlMetrics) -> Option<f64>| {
            mean(&runs.iter().filter_map(|m| f(m)).collect::<Vec<_>>())
        };
        Self {
            runs: runs.len(),
            system_rise_secs: pick(&|m| m.system.rise_secs),
            system_settling_secs: pick(&|m| m.system.settling_secs),
            ee_rise_secs: pick(&|m| m.end_effector.rise_secs),
            ee_settling_secs: pick(&|m| m.end_effector.settling_secs),
            overshoot_pct: pick(&|m| Some(m.system.overshoot_pct)),
            execution_secs: pick(&|m| Some(m.execution_secs)),
            authors_system_rise_secs: pick(&|m| m.authors.system.rise_secs),
            authors_system_settling_secs: pick(&|m| m.authors.system.settling_secs),
            authors_ee_rise_secs: pick(&|m| m.authors.end_effector.rise_secs),
            authors_ee_settling_secs: pick(&|m| m.authors.end_effector.settling_secs),
            authors_overshoot_pct: pick(&|m| Some(m.authors.system.overshoot_pct)),
        }
    }
}

/// Means of Table III's path measures over the planned paths.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct PathMeans {
    /// Paths averaged.
    pub paths: usize,
    /// Waypoints.
    pub waypoints: f64,
    /// Joint distance between waypoints, rad.
    pub joint_between_waypoints_rad: f64,
    /// Keypoint distance between waypoints, px.
    pub px_between_waypoints: f64,
    /// Joint distance over the path, rad.
    pub joint_total_rad: f64,
    /// Keypoint distance over the path, px.
    pub px_total: f64,
    /// Joint distance per 1000 px.
    pub rad_per_1000_px: f64,
}

impl PathMeans {
    pub(super) fn of<'a>(paths: impl Iterator<Item = &'a PathStats>) -> Self {
        let p: Vec<&PathStats> = paths.collect();
        let m = |f: &dyn Fn(&PathStats) -> f64| mean(&p.iter().map(|s| f(s)).collect::<Vec<_>>());
        let (jt, pt) = (m(&|s| s.joint_total_rad), m(&|s| s.px_total));
        Self {
            paths: p.len(),
            waypoints: m(&|s| s.waypoints as f64),
            joint_between_waypoints_rad: m(&|s| s.joint_between_waypoints_rad),
            px_between_waypoints: m(&|s| s.px_between_waypoints),
            joint_total_rad: jt,
            px_total: pt,
            rad_per_1000_px: 1000.0 * jt / pt,
        }
    }
}

/// Table V: the obstacle-free and single-obstacle trials parted by
/// whether the image-space roadmap's run succeeded, with each roadmap's
/// path measures (Table III's) over the trials of each part.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Table5 {
    /// The trials in which the image roadmap's run succeeded.
    pub image_succeeded: Table5Part,
    /// The trials in which it failed (not planned, or the run failed).
    pub image_failed: Table5Part,
}

/// One part of [`Table5`].
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Table5Part {
    /// Trials in the part.
    pub trials: usize,
    /// Each roadmap's path measures over its planned paths in these trials.
    pub paths: BTreeMap<MetricKind, PathMeans>,
}

/// Table V of `records`: a trial is its seed, scene, start and goal in the
/// obstacle-free and single-obstacle groups; each part takes the trials
/// by its image-roadmap record's success.
pub fn table5(records: &[TrialRecord]) -> Table5 {
    let in_scope = |r: &&TrialRecord| matches!(r.group, Group::ObstacleFree | Group::Obstacles);
    let key = |r: &TrialRecord| (r.seed, r.group, r.scene.clone(), r.start, r.goal);
    let image_ok: BTreeMap<_, bool> = records
        .iter()
        .filter(in_scope)
        .filter(|r| r.method == Method::Image)
        .map(|r| (key(r), r.success))
        .collect();
    let part = |ok: bool| Table5Part {
        trials: image_ok.values().filter(|&&s| s == ok).count(),
        paths: MetricKind::ALL
            .into_iter()
            .map(|k| {
                let paths = records
                    .iter()
                    .filter(in_scope)
                    .filter(|r| r.method.roadmap() == Some(k))
                    .filter(|r| image_ok.get(&key(r)) == Some(&ok))
                    .filter_map(|r| r.path.as_ref());
                (k, PathMeans::of(paths))
            })
            .collect(),
    };
    Table5 {
        image_succeeded: part(true),
        image_failed: part(false),
    }
}

/// One method in one group, over all seeds.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Cell {
    /// The table.
    pub group: Group,
    /// The method.
    pub method: Method,
    /// Trials in the cell.
    pub trials: usize,
    /// Trials a path was found for.
    pub planning: Rate,
    /// Successful trials out of all (a planning failure fails its trial).
    pub control: Rate,
    /// Successful trials out of those planned.
    pub control_when_planned: Rate,
    /// Runs with a true collision.
    pub collisions: usize,
    /// The least clearance of any run, metres.
    pub min_clearance_m: Option<f64>,
    /// The median over runs of each run's least clearance, metres.
    pub median_min_clearance_m: Option<f64>,
    /// Path measures over the planned paths.
    pub paths: PathMeans,
    /// Control means over every run that moved.
    pub all_runs: ControlMeans,
    /// Control means over the successful runs.
    pub successes: ControlMeans,
    /// Failures by kind.
    pub failures: BTreeMap<String, usize>,
}

/// Table I: building and querying the roadmaps.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Table1 {
    /// Build time of each roadmap, seconds (wall, this machine).
    pub build_secs: BTreeMap<MetricKind, f64>,
    /// Mean lazy query time over the study's trials, seconds.
    pub mean_query_secs: BTreeMap<MetricKind, f64>,
    /// Which k-nearest search built the learned roadmap.
    pub learned_search: &'static str,
    /// The exact learned search, when asked for.
    pub learned_exact: Option<ExactLearned>,
}

/// The exact learned k-nearest against the fast one.
#[derive(Debug, Clone, Copy, Serialize, schemars::JsonSchema)]
pub struct ExactLearned {
    /// Its time, seconds.
    pub knn_secs: f64,
    /// The fast search's recall@k against it.
    pub fast_recall: f64,
}

/// Table II: path length in joint space of obstacle-free plans.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Table2 {
    /// Pairs drawn (over all seeds).
    pub pairs: usize,
    /// Pairs each roadmap connected.
    pub planned: BTreeMap<MetricKind, Rate>,
    /// Mean joint distance over the pairs all three connected, rad.
    pub mean_joint_distance_rad: BTreeMap<MetricKind, f64>,
    /// Pairs all three connected.
    pub common_pairs: usize,
    /// Learned over joint-space mean.
    pub learned_over_joint: f64,
}

/// A trial that could not be drawn.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Skipped {
    /// The seed.
    pub seed: u64,
    /// Its table.
    pub group: Group,
    /// Its scene.
    pub scene: String,
    /// Methods it would have run.
    pub methods: usize,
    /// Why.
    pub reason: String,
}

/// A vision run beside its run on exact keypoints.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct VisionRecord {
    /// Its trial: the index of the exact-keypoint run in
    /// [`Study::trials`] (seed, scene, start, goal, roadmap).
    pub trial: usize,
    /// The same path on exact keypoints succeeded.
    pub exact_success: bool,
    /// Through the camera, it succeeded.
    pub vision_success: bool,
    /// Why not (written as its sentence).
    #[serde(serialize_with = "crate::failure::as_sentence")]
    #[schemars(with = "Option<String>")]
    pub failure: Option<RunFailure>,
    /// The failure with its numbers blanked.
    pub failure_kind: Option<String>,
    /// Whether it touched something.
    pub collided: bool,
    /// Its least clearance, metres.
    pub min_clearance_m: f64,
    /// Final feature error, px: the norm of the servo's feature error at
    /// its last step that measured one, at the goal or where it stopped.
    pub final_error_px: f64,
    /// Waypoints reached.
    pub waypoints_reached: usize,
    /// Waypoints.
    pub waypoints: usize,
    /// How far what the servo saw lay from the truth.
    pub seeing: SeeingError,
}

/// The vision part's results.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct VisionResults {
    /// The detector.
    pub detector: String,
    /// Its confidence threshold.
    pub min_confidence: f64,
    /// Wall time, seconds.
    pub secs: f64,
    /// Every run.
    pub runs: Vec<VisionRecord>,
}

/// A multi-obstacle or shelf scene with the first seed's planned paths,
/// for drawing.
#[derive(Debug, Clone)]
pub struct ScenePaths {
    /// The scene's name.
    pub name: String,
    /// The scene.
    pub scene: Scene,
    /// Each roadmap's path, as image states.
    pub paths: Vec<(MetricKind, Vec<ImageState>)>,
}

/// How the study ran.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Meta {
    /// Seeds.
    pub seeds: Vec<u64>,
    /// Roadmap nodes.
    pub nodes: usize,
    /// Roadmap neighbours.
    pub k: usize,
    /// The simulator profile.
    pub sim_profile: String,
    /// Keypoint noise setting, px.
    pub noise_px: f64,
    /// Servoed through the tracker.
    pub tracked: bool,
    /// The arm's radius around each chain segment the planner used,
    /// pixels (empty: a thin chain).
    pub body_radii_px: Vec<f64>,
    /// Every obstacle's margin beyond that, pixels (`None`: each scene's).
    pub margin_px: Option<f64>,
    /// The joint envelope's slack beyond the collection's range, rad
    /// (`None`: no envelope).
    pub envelope_slack_rad: Option<f64>,
    /// The planner was told of the table.
    pub table_in_scenes: bool,
    /// The conditions: the paper's (`authors`), the study's defaults
    /// (`ours`), or some of each (`mixed`).
    pub protocol: crate::ablation::Protocol,
    /// Control periods each Jacobian sample spanned.
    pub jacobian_stride: usize,
    /// The servo's camera delay: `None` estimated and compensated, else
    /// the delay it took (0: none compensated).
    pub camera_delay_secs: Option<f64>,
    /// The learned roadmap's image-space neighbours a node, beside its
    /// learned k-nearest (0: the paper's roadmap, the learned k-nearest
    /// alone).
    pub learned_image_neighbours: usize,
    /// Where Table VI's trials started.
    pub multi_starts: crate::paper::MultiStarts,
    /// The dataset's checksum.
    pub dataset_checksum: String,
    /// The model's checksum.
    pub model_checksum: String,
    /// Wall time, seconds.
    pub secs: f64,
    /// Simulated runs.
    pub runs: usize,
}

/// The study's results: `results.json`.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct Study {
    /// How it ran.
    pub meta: Meta,
    /// Table I.
    pub table1: Table1,
    /// Table II.
    pub table2: Table2,
    /// Tables III-VII: each method in each group.
    pub cells: Vec<Cell>,
    /// Table V: the paths parted by the image roadmap's outcome.
    pub table5: Table5,
    /// Fig. 5: per roadmap, edges by true joint displacement, 30 bins over
    /// [0, 1.5) rad.
    pub fig5_edge_joint_displacement: BTreeMap<MetricKind, Vec<usize>>,
    /// The vision runs.
    pub vision: Option<VisionResults>,
    /// Every trial.
    pub trials: Vec<TrialRecord>,
    /// Trials no start/goal pair could be drawn for (a scene too tight for
    /// the dataset's poses and the arm's width): not run, not counted.
    pub skipped: Vec<Skipped>,
    /// The three roadmaps.
    #[serde(skip)]
    pub roadmaps: Vec<(MetricKind, Roadmap<Sample>)>,
    /// The first seed's multi-obstacle and shelf scenes with their paths.
    #[serde(skip)]
    pub figures: Vec<ScenePaths>,
}

impl Study {
    /// The cell of `method` in `group`.
    pub fn cell(&self, group: Group, method: Method) -> Option<&Cell> {
        self.cells
            .iter()
            .find(|c| c.group == group && c.method == method)
    }
}

/// Every (group, method) cell of the records.
pub fn cells(records: &[TrialRecord]) -> Vec<Cell> {
    let mut out = Vec::new();
    for group in Group::ALL {
        for &method in group.methods() {
            let rs: Vec<&TrialRecord> = records
                .iter()
                .filter(|r| r.group == group && r.method == method)
                .collect();
            if rs.is_empty() {
                continue;
            }
            let planned = rs.iter().filter(|r| r.planned).count();
            let ok = rs.iter().filter(|r| r.success).count();
            let mut clear: Vec<f64> = rs.iter().filter_map(|r| r.min_clearance_m).collect();
            clear.sort_by(f64::total_cmp);
            let mut failures = BTreeMap::new();
            for r in &rs {
                if let Some(k) = &r.failure_kind {
                    *failures.entry(k.clone()).or_default() += 1;
                }
            }
            out.push(Cell {
                group,
                method,
                trials: rs.len(),
                planning: Rate::wilson(planned, rs.len()),
                control: Rate::wilson(ok, rs.len()),
                control_when_planned: Rate::wilson(ok, planned),
                collisions: rs.iter().filter(|r| r.collided).count(),
                min_clearance_m: clear.first().copied(),
                median_min_clearance_m: (!clear.is_empty())
                    .then(|| crate::stats::quantile(&clear, 0.5)),
                paths: PathMeans::of(rs.iter().filter_map(|r| r.path.as_ref())),
                all_runs: ControlMeans::of(rs.iter().filter_map(|r| r.control.as_ref())),
                successes: ControlMeans::of(
                    rs.iter()
                        .filter(|r| r.success)
                        .filter_map(|r| r.control.as_ref()),
                ),
                failures,
            });
        }
    }
    out
}

pub(super) fn table2(rows: &[BTreeMap<MetricKind, Option<f64>>]) -> Table2 {
    let common: Vec<&BTreeMap<MetricKind, Option<f64>>> = rows
        .iter()
        .filter(|r| r.values().all(Option::is_some))
        .collect();
    let mut planned = BTreeMap::new();
    let mut means = BTreeMap::new();
    for kind in MetricKind::ALL {
        let n = rows.iter().filter(|r| r[&kind].is_some()).count();
        planned.insert(kind, Rate::wilson(n, rows.len()));
        means.insert(
            kind,
            mean(&common.iter().filter_map(|r| r[&kind]).collect::<Vec<_>>()),
        );
    }
    Table2 {
        pairs: rows.len(),
        learned_over_joint: means[&MetricKind::Learned] / means[&MetricKind::Joint],
        planned,
        mean_joint_distance_rad: means,
        common_pairs: common.len(),
    }
}

/// Bin counts of the true joint displacement along every edge (each
/// undirected edge once), 30 bins over [0, 1.5) rad.
pub(super) fn edge_histogram(rm: &Roadmap<Sample>, nodes: &[Sample]) -> Vec<usize> {
    let mut bins = vec![0usize; 30];
    for (a, b, _) in rm.edges().filter(|&(a, b, _)| rm.is_directed() || a < b) {
        let d = joint_dist(&nodes[a], &nodes[b]);
        if d.is_finite() {
            bins[((d / 0.05) as usize).min(29)] += 1;
        }
    }
    bins
}
