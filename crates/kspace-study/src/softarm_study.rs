//! The study on the soft arm (feature `softarm`): the paper's Tables I and
//! II on the second embodiment. Each seed draws start and goal nodes; each
//! pair is tried obstacle-free and with one disc where the tip would pass
//! moving the inputs straight from the start's to the goal's, kept where
//! the disc leaves a way round in the data ([`WayRound`]); each trial is
//! planned on every roadmap (image, learned, actuator space) and servoed
//! on a fresh simulated arm ([`crate::softarm_run::simulate`]), judged
//! from its true tube.
//!
//! Every trial is a typed record ([`SoftArmTrial`]); the tables are
//! computed from them: Table I, each roadmap's success per group with a
//! 95 % Wilson interval; Table II, each roadmap's planned and executed
//! input motion over the actuator-space roadmap's on the same trials
//! (the trials all three roadmaps planned and reached).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use collision_polygon::{CheckMode, Obstacle, PolygonChecker, Scene, Shape};
use kspace_sim::softarm::SoftArmSimConfig;
use kspace_types::{EdgeChecker, Interrupt, Metric, Sample};
use lazy_prm::{Endpoint, PrmError, Roadmap};

use metric_image::{ImageMetric, JointMetric};
use metric_learned::LearnedMetric;
use sampler_dataset::Dataset;

use crate::error::{Result, StudyError};
use crate::paper::Progress;
use crate::roadmaps::{BuildOptions, MetricKind, build_roadmap};
use crate::softarm_run::{servo_config, simulate};
use crate::stats::{Rate, quantile};

/// How the soft-arm study draws and runs its trials.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct SoftArmStudyConfig {
    /// The seeds: each draws its own pairs and the runs' marker noise.
    pub seeds: Vec<u64>,
    /// Start and goal pairs a seed draws; each is tried obstacle-free and
    /// with one obstacle.
    pub pairs_per_seed: usize,
    /// The fewest pixels between the start's and the goal's tip markers.
    pub min_tip_travel_px: f64,
    /// The disc's radius, pixels.
    pub obstacle_radius_px: f64,
    /// The scenes' safety margin, pixels. The keypoints lie on the tube's
    /// axis, so the margin holds the tube's half width (6 to 11 px, tip to
    /// mount) as well as the servo's tracking error: the default is 20.
    pub margin_px: f64,
    /// Gaussian noise on each marker coordinate, pixels.
    pub noise_px: f64,
    /// Keep only the pairs whose disc leaves a way round in the data: a
    /// chain of edges from the start to the goal clear of the inflated
    /// disc, in the image-space roadmap of the same nodes at four times
    /// the neighbours ([`WayRound`]). The paper ran its obstacle trials
    /// on problems it had planned; a disc that no edge of the data gets
    /// past is a wall, not a trial. Pairs drawn and dropped are counted
    /// in [`SoftArmStudy::pairs_without_way_round`].
    pub way_round_only: bool,
    /// Neighbours per node in the compared roadmaps. The default, 100, is
    /// four times the paper's 25: at 25 not even the actuator-space
    /// roadmap gets round the disc (1 or 2 of 100 trials planned), at
    /// 100 it plans 90 (`docs/softarm.md`).
    pub roadmap_k: usize,
}

impl Default for SoftArmStudyConfig {
    /// 10 seeds of 10 pairs: 200 trials a roadmap (100 a group).
    fn default() -> Self {
        Self {
            seeds: (1..=10).collect(),
            pairs_per_seed: 10,
            min_tip_travel_px: 120.0,
            obstacle_radius_px: 8.0,
            margin_px: 20.0,
            noise_px: 0.5,
            way_round_only: true,
            roadmap_k: 100,
        }
    }
}

impl SoftArmStudyConfig {
    /// Checks every value.
    ///
    /// # Errors
    /// [`StudyError::Config`] naming the value out of range.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(StudyError::Config(m));
        if self.seeds.is_empty() || self.pairs_per_seed == 0 {
            return bad("the soft-arm study needs at least one seed and one pair a seed".into());
        }
        if !(1..=1000).contains(&self.roadmap_k) {
            return bad(format!(
                "roadmap_k is {}; it must lie within 1..=1000",
                self.roadmap_k
            ));
        }
        for (name, v) in [
            ("min_tip_travel_px", self.min_tip_travel_px),
            ("obstacle_radius_px", self.obstacle_radius_px),
            ("margin_px", self.margin_px),
            ("noise_px", self.noise_px),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} is {v}; it must be 0 or more"));
            }
        }
        Ok(())
    }
}

/// Which table a trial belongs to.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum SoftArmGroup {
    /// No obstacle.
    Free,
    /// One disc where the tip would pass between start and goal.
    SingleObstacle,
}

impl SoftArmGroup {
    /// Both, in the tables' order.
    pub const ALL: [Self; 2] = [Self::Free, Self::SingleObstacle];

    /// "obstacle-free", "single obstacle".
    pub fn name(self) -> &'static str {
        match self {
            Self::Free => "obstacle-free",
            Self::SingleObstacle => "single obstacle",
        }
    }
}

/// A roadmap the study plans on, with the metric it was built with.
pub struct StudyRoadmap<'a> {
    /// Which metric weighs it.
    pub kind: MetricKind,
    /// The roadmap (every roadmap of a study has the same nodes).
    pub roadmap: &'a Roadmap<Sample>,
    /// Its metric.
    pub metric: &'a dyn Metric<Sample>,
}

/// One trial on one roadmap.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct SoftArmTrial {
    /// The seed that drew it.
    pub seed: u64,
    /// The pair's number within its seed.
    pub pair: usize,
    /// Its table.
    pub group: SoftArmGroup,
    /// The roadmap.
    pub roadmap: MetricKind,
    /// Start node.
    pub start: usize,
    /// Goal node.
    pub goal: usize,
    /// The obstacle (single-obstacle trials): centre and radius, pixels.
    pub obstacle: Option<([f64; 2], f64)>,
    /// Whether the roadmap gave a path.
    pub planned: bool,
    /// Why not, when it did not.
    pub no_path: Option<String>,
    /// The path's waypoints.
    pub waypoints: usize,
    /// The planned path's input motion: the sum over its steps of the
    /// nodes' true inputs' L1 change, m (ground truth).
    pub planned_input_m: f64,
    /// The goal reached with no contact.
    pub success: bool,
    /// Whether the true tube touched an obstacle or the table.
    pub collided: bool,
    /// Why the run failed, when it did.
    pub failure: Option<String>,
    /// The run's execution time, s.
    pub execution_secs: Option<f64>,
    /// The input motion executed, m (ground truth).
    pub executed_input_m: f64,
    /// The true markers' final distance from the goal's, pixels.
    pub true_final_error_px: f64,
    /// The least 3-D clearance of the true tube, m.
    pub min_clearance_m: f64,
}

/// Table I's row: one roadmap's success in one group.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct SuccessRow {
    /// The roadmap.
    pub roadmap: MetricKind,
    /// The group.
    pub group: SoftArmGroup,
    /// Trials planned.
    pub planned: usize,
    /// Trials that reached the goal with no contact, with the interval.
    pub success: Rate,
    /// Trials whose true tube touched an obstacle or the table.
    pub collisions: usize,
}

/// Table II's row: one roadmap's paths against the actuator-space
/// roadmap's on the trials all roadmaps reached.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct PathRow {
    /// The roadmap.
    pub roadmap: MetricKind,
    /// Trials compared.
    pub trials: usize,
    /// Median planned input motion over the actuator-space roadmap's.
    pub planned_ratio: f64,
    /// Median executed input motion over the actuator-space roadmap's.
    pub executed_ratio: f64,
    /// Median execution time, s.
    pub median_execution_secs: f64,
}

/// The study's records and tables.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct SoftArmStudy {
    /// How it was drawn and run.
    pub config: SoftArmStudyConfig,
    /// Nodes in the roadmaps.
    pub nodes: usize,
    /// Pairs drawn and dropped because their disc left no way round in the
    /// data (with [`SoftArmStudyConfig::way_round_only`]).
    pub pairs_without_way_round: usize,
    /// Every trial on every roadmap.
    pub trials: Vec<SoftArmTrial>,
    /// Table I.
    pub success: Vec<SuccessRow>,
    /// Table II (empty without the actuator-space roadmap).
    pub paths: Vec<PathRow>,
}

/// A pair's scene: none, or the disc centred at `disc_px`.
fn scene_of(group: SoftArmGroup, disc_px: [f64; 2], cfg: &SoftArmStudyConfig) -> Scene {
    let mut scene = Scene::empty([640, 480]);
    scene.safety_margin_px = cfg.margin_px;
    if group == SoftArmGroup::SingleObstacle {
        scene.obstacles.push(Obstacle {
            shape: Shape::Circle {
                center: disc_px,
                radius: cfg.obstacle_radius_px,
            },
            margin_px: None,
            name: Some("disc".into()),
        });
    }
    scene
}

/// A state's last keypoint (the tip).
fn tip(s: &Sample) -> [f64; 2] {
    s.image.point(s.image.n_keypoints() - 1)
}

/// Where a pair's disc goes: the tip marker of the node whose true inputs
/// lie nearest the middle of the start's and the goal's, where the arm
/// would pass moving its inputs straight from one to the other. (Half way
/// between the two tips it stood inside the sector the hanging arm sweeps,
/// and no roadmap found a way round: 0 of 100 planned.)
fn disc_at(nodes: &[Sample], start: usize, goal: usize) -> [f64; 2] {
    let inputs = |i: usize| nodes[i].joints_rad.as_ref().map(|q| q.as_slice().to_vec());
    let (Some(a), Some(b)) = (inputs(start), inputs(goal)) else {
        return tip(&nodes[start]);
    };
    let mid: Vec<f64> = a.iter().zip(&b).map(|(x, y)| (x + y) / 2.0).collect();
    let d = |i: usize| {
        inputs(i).map_or(f64::INFINITY, |q| {
            q.iter()
                .zip(&mid)
                .map(|(x, m)| (x - m).powi(2))
                .sum::<f64>()
        })
    };
    let nearest = (0..nodes.len())
        .min_by(|&i, &j| d(i).total_cmp(&d(j)))
        .unwrap_or(start);
    tip(&nodes[nearest])
}

/// The planned path's input motion, m.
fn input_motion(states: &[Sample]) -> f64 {
    states
        .windows(2)
        .map(|w| match (&w[0].joints_rad, &w[1].joints_rad) {
            (Some(a), Some(b)) => a
                .as_slice()
                .iter()
                .zip(b.as_slice())
                .map(|(x, y)| (y - x).abs())
                .sum(),
            _ => f64::NAN,
        })
        .sum()
}

/// The judge of whether a disc leaves a way round: the image-space
/// roadmap of the study's nodes at [`WAY_ROUND_FACTOR`] times the compared
/// roadmaps' neighbours. Its k-nearest take in the image roadmap's and many
/// more, so where it finds no way none of the compared roadmaps is likely
/// to; it is
/// none of them (a filter built from their edges would keep just the pairs
/// they plan). Denser graphs of the data judge worse, not better: on every
/// recorded frame (four times the nodes) a frame's 25 nearest lie along
/// its own sweep, and 98 % of drawn discs walled it off.
pub struct WayRound {
    roadmap: Roadmap<Sample>,
}

/// The way-round judge's neighbours per node over the compared roadmaps'.
pub const WAY_ROUND_FACTOR: usize = 4;

impl WayRound {
    /// Built on the nodes of `ds`, `k` neighbours a node.
    ///
    /// # Errors
    /// The build's.
    pub fn of(ds: &Dataset, k: usize) -> Result<Self> {
        let built = build_roadmap(
            ds.node_samples(),
            Some(ds.checksum()),
            MetricKind::Image,
            None,
            &BuildOptions {
                k,
                ..BuildOptions::default()
            },
        )?;
        Ok(Self {
            roadmap: built.roadmap,
        })
    }

    /// Whether the disc of `checker` leaves a way from node `start` to node
    /// `goal`.
    fn between(&self, start: usize, goal: usize, checker: &PolygonChecker) -> Result<bool> {
        if start.max(goal) >= self.roadmap.n_nodes() {
            return Err(StudyError::Config(
                "the way-round judge was built on other nodes than the roadmaps".into(),
            ));
        }
        way_round(&self.roadmap, start, goal, checker)
    }
}

/// Whether `roadmap` holds a chain of edges from `start` to `goal` that
/// `checker` passes: a breadth-first search that checks each edge it would
/// take.
fn way_round(
    roadmap: &Roadmap<Sample>,
    start: usize,
    goal: usize,
    checker: &PolygonChecker,
) -> Result<bool> {
    let nodes = roadmap.nodes();
    let free = |i: usize| checker.state_free(&nodes[i].image);
    if !free(start)? || !free(goal)? {
        return Ok(false);
    }
    let mut seen = vec![false; nodes.len()];
    seen[start] = true;
    let mut queue = std::collections::VecDeque::from([start]);
    while let Some(at) = queue.pop_front() {
        if at == goal {
            return Ok(true);
        }
        for (to, _) in roadmap.out_edges(at) {
            if !seen[to] && checker.edge_free(&nodes[at].image, &nodes[to].image)? {
                seen[to] = true;
                queue.push_back(to);
            }
        }
    }
    Ok(false)
}

/// A drawn pair: start node, goal node, the disc's centre (pixels).
type Pair = (usize, usize, [f64; 2]);

/// Draws a seed's pairs: start and goal nodes whose tip markers lie at
/// least `min_tip_travel_px` apart, both clear of the pair's disc
/// ([`disc_at`]), and, given `judge`, a way round the disc
/// ([`WayRound`]); with each its disc's centre, and the pairs dropped for
/// want of a way round.
fn draw_pairs(
    nodes: &[Sample],
    judge: Option<&WayRound>,
    seed: u64,
    cfg: &SoftArmStudyConfig,
) -> Result<(Vec<Pair>, usize)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut pairs = Vec::with_capacity(cfg.pairs_per_seed);
    let (mut tries, mut walled) = (0, 0);
    while pairs.len() < cfg.pairs_per_seed {
        tries += 1;
        if tries > 10_000 * cfg.pairs_per_seed || nodes.is_empty() {
            return Err(StudyError::Config(format!(
                "no start and goal {} px apart with both clear of the disc between them{}: the dataset's tips span too little",
                cfg.min_tip_travel_px,
                if judge.is_some() {
                    " and a way round it"
                } else {
                    ""
                }
            )));
        }
        let (s, g) = (
            rng.random_range(0..nodes.len()),
            rng.random_range(0..nodes.len()),
        );
        let (ts, tg) = (tip(&nodes[s]), tip(&nodes[g]));
        if (ts[0] - tg[0]).hypot(ts[1] - tg[1]) < cfg.min_tip_travel_px {
            continue;
        }
        let disc = disc_at(nodes, s, g);
        let scene = scene_of(SoftArmGroup::SingleObstacle, disc, cfg);
        let checker = PolygonChecker::new(&scene, CheckMode::Swept)?;
        if checker.state_hits(&nodes[s].image, 0.0) || checker.state_hits(&nodes[g].image, 0.0) {
            continue;
        }
        if let Some(j) = judge
            && !j.between(s, g, &checker)?
        {
            walled += 1;
            continue;
        }
        pairs.push((s, g, disc));
    }
    Ok((pairs, walled))
}

/// Runs the study on `roadmaps` (one to three, the same nodes) with the
/// soft arm of `sim` (its noise and seed set a trial at a time); `judge`
/// keeps the pairs whose disc leaves a way round (required with
/// [`SoftArmStudyConfig::way_round_only`]).
///
/// # Errors
/// [`StudyError::Config`] for a bad configuration, no roadmap, roadmaps
/// with other nodes or nodes without true inputs, no judge with
/// `way_round_only`; a planner or set-up error other than "no path"
/// (which is a trial's outcome).
pub fn run(
    roadmaps: &[StudyRoadmap<'_>],
    judge: Option<&WayRound>,
    sim: &SoftArmSimConfig,
    cfg: &SoftArmStudyConfig,
    progress: &dyn Progress,
    interrupt: Option<Interrupt>,
) -> Result<SoftArmStudy> {
    cfg.validate()?;
    let judge = judge.filter(|_| cfg.way_round_only);
    if cfg.way_round_only && judge.is_none() {
        return Err(StudyError::Config(
            "way_round_only needs the way-round judge of the roadmaps' nodes (WayRound::of)".into(),
        ));
    }
    let Some(first) = roadmaps.first() else {
        return Err(StudyError::Config(
            "the soft-arm study needs a roadmap".into(),
        ));
    };
    let nodes = first.roadmap.nodes();
    for r in roadmaps {
        let same = r.roadmap.n_nodes() == nodes.len()
            && r.roadmap.info().dataset_checksum == first.roadmap.info().dataset_checksum;
        if !same {
            return Err(StudyError::Config(format!(
                "the {} roadmap has other nodes than the {} one: build every roadmap from the same dataset",
                r.kind, first.kind
            )));
        }
    }
    if let Some(j) = judge
        && j.roadmap.info().dataset_checksum != first.roadmap.info().dataset_checksum
    {
        return Err(StudyError::Config(
            "the way-round judge was built on another dataset than the roadmaps".into(),
        ));
    }
    if nodes.iter().any(|n| n.joints_rad.is_none()) {
        return Err(StudyError::Config(
            "the soft-arm study places each run at its start node's true inputs: build the roadmaps from a simulated collection".into(),
        ));
    }
    if first.roadmap.n_keypoints() != sim.arm.n_markers() {
        return Err(StudyError::Config(format!(
            "the roadmaps' states have {} keypoints, the soft arm shows {} markers",
            first.roadmap.n_keypoints(),
            sim.arm.n_markers()
        )));
    }
    let servo = servo_config();
    let n_trials = cfg.seeds.len() * cfg.pairs_per_seed * SoftArmGroup::ALL.len() * roadmaps.len();
    progress.stage("soft-arm trials", n_trials);
    let interrupt = interrupt.unwrap_or_default();
    let mut trials = Vec::with_capacity(n_trials);
    let mut pairs_without_way_round = 0;
    for &seed in &cfg.seeds {
        let (pairs, walled) = draw_pairs(nodes, judge, seed, cfg)?;
        pairs_without_way_round += walled;
        for (pair, (start, goal, disc)) in pairs.into_iter().enumerate() {
            for group in SoftArmGroup::ALL {
                let scene = scene_of(group, disc, cfg);
                let checker = PolygonChecker::new(&scene, CheckMode::Swept)?;
                for r in roadmaps {
                    if interrupt.is_triggered() {
                        return Err(StudyError::Input(format!(
                            "interrupted after {} of {n_trials} trials",
                            trials.len()
                        )));
                    }
                    let obstacle = match &scene.obstacles.first().map(|o| &o.shape) {
                        Some(Shape::Circle { center, radius }) => Some((*center, *radius)),
                        _ => None,
                    };
                    let mut t = SoftArmTrial {
                        seed,
                        pair,
                        group,
                        roadmap: r.kind,
                        start,
                        goal,
                        obstacle,
                        planned: false,
                        no_path: None,
                        waypoints: 0,
                        planned_input_m: f64::NAN,
                        success: false,
                        collided: false,
                        failure: None,
                        execution_secs: None,
                        executed_input_m: f64::NAN,
                        true_final_error_px: f64::NAN,
                        min_clearance_m: f64::NAN,
                    };
                    let planned = r.roadmap.query(
                        &Endpoint::Node(start),
                        &Endpoint::Node(goal),
                        r.metric,
                        &checker,
                        &mut r.roadmap.edge_cache(),
                    );
                    match planned {
                        Ok(p) => {
                            t.planned = true;
                            t.waypoints = p.states.len();
                            t.planned_input_m = input_motion(&p.states);
                            let path: Vec<_> = p.states.into_iter().map(|s| s.image).collect();
                            let arm = SoftArmSimConfig {
                                noise_px: cfg.noise_px,
                                seed: seed.wrapping_mul(1_000).wrapping_add(pair as u64),
                                ..sim.clone()
                            };
                            let o = simulate(
                                &nodes[start],
                                &path,
                                &scene,
                                arm,
                                &servo,
                                Some(interrupt.clone()),
                            )?;
                            t.success = o.success;
                            t.collided = o.collided;
                            t.failure = o.failure.as_ref().map(ToString::to_string);
                            t.execution_secs = o.success.then_some(o.metrics.execution_secs);
                            t.executed_input_m = o.executed_input_m;
                            t.true_final_error_px = o.true_final_error_px;
                            t.min_clearance_m = o.min_clearance_m;
                        }
                        Err(PrmError::NoPath { reason, .. }) => {
                            t.no_path = Some(reason.to_string());
                        }
                        Err(e) => return Err(e.into()),
                    }
                    trials.push(t);
                    progress.step();
                }
            }
        }
    }
    let kinds: Vec<MetricKind> = roadmaps.iter().map(|r| r.kind).collect();
    let success = success_table(&trials, &kinds);
    let paths = path_table(&trials, &kinds);
    Ok(SoftArmStudy {
        config: cfg.clone(),
        nodes: nodes.len(),
        pairs_without_way_round,
        trials,
        success,
        paths,
    })
}

/// Builds the image, the actuator-space (benchmark) and, given `learned`,
/// the learned roadmap of `ds` (`roadmap_k` neighbours a node; the
/// learned one also joined to its image-space nearest, as `roadmap build`
/// does), and the way-round judge on the same nodes (with
/// `way_round_only`), and runs the study on them.
///
/// # Errors
/// As [`run`], and the builds' errors.
pub fn run_on_dataset(
    ds: &Dataset,
    learned: Option<&LearnedMetric>,
    sim: &SoftArmSimConfig,
    cfg: &SoftArmStudyConfig,
    progress: &dyn Progress,
    interrupt: Option<Interrupt>,
) -> Result<SoftArmStudy> {
    cfg.validate()?;
    let kinds: Vec<MetricKind> = MetricKind::ALL
        .into_iter()
        .filter(|k| *k != MetricKind::Learned || learned.is_some())
        .collect();
    progress.stage(
        "building the soft arm's roadmaps",
        kinds.len() + usize::from(cfg.way_round_only),
    );
    let mut built = Vec::with_capacity(kinds.len());
    for &kind in &kinds {
        let b = build_roadmap(
            ds.node_samples(),
            Some(ds.checksum()),
            kind,
            learned,
            &BuildOptions {
                k: cfg.roadmap_k,
                ..BuildOptions::default()
            },
        )?;
        built.push((kind, b.roadmap));
        progress.step();
    }
    let roadmaps: Vec<StudyRoadmap<'_>> = built
        .iter()
        .map(|(kind, rm)| StudyRoadmap {
            kind: *kind,
            roadmap: rm,
            metric: match (kind, learned) {
                (MetricKind::Learned, Some(l)) => l,
                (MetricKind::Joint, _) => &JointMetric,
                _ => &ImageMetric,
            },
        })
        .collect();
    let judge = if cfg.way_round_only {
        let j = WayRound::of(ds, WAY_ROUND_FACTOR * cfg.roadmap_k)?;
        progress.step();
        Some(j)
    } else {
        None
    };
    run(&roadmaps, judge.as_ref(), sim, cfg, progress, interrupt)
}

/// Table I from the records.
fn success_table(trials: &[SoftArmTrial], kinds: &[MetricKind]) -> Vec<SuccessRow> {
    let mut rows = Vec::new();
    for &kind in kinds {
        for group in SoftArmGroup::ALL {
            let mine: Vec<_> = trials
                .iter()
                .filter(|t| t.roadmap == kind && t.group == group)
                .collect();
            rows.push(SuccessRow {
                roadmap: kind,
                group,
                planned: mine.iter().filter(|t| t.planned).count(),
                success: Rate::wilson(mine.iter().filter(|t| t.success).count(), mine.len()),
                collisions: mine.iter().filter(|t| t.collided).count(),
            });
        }
    }
    rows
}

/// Table II from the records: ratios to the actuator-space roadmap on the
/// trials every roadmap reached.
fn path_table(trials: &[SoftArmTrial], kinds: &[MetricKind]) -> Vec<PathRow> {
    if !kinds.contains(&MetricKind::Joint) {
        return Vec::new();
    }
    let key = |t: &SoftArmTrial| (t.seed, t.pair, t.group);
    let find = |k: (u64, usize, SoftArmGroup), kind: MetricKind| {
        trials.iter().find(|t| key(t) == k && t.roadmap == kind)
    };
    let all_reached: Vec<_> = trials
        .iter()
        .filter(|t| t.roadmap == MetricKind::Joint)
        .map(key)
        .filter(|&k| {
            kinds
                .iter()
                .all(|&kind| find(k, kind).is_some_and(|t| t.success))
        })
        .collect();
    kinds
        .iter()
        .map(|&kind| {
            let (mut planned, mut executed, mut secs) = (Vec::new(), Vec::new(), Vec::new());
            for &k in &all_reached {
                let (Some(mine), Some(joint)) = (find(k, kind), find(k, MetricKind::Joint)) else {
                    continue;
                };
                planned.push(mine.planned_input_m / joint.planned_input_m);
                executed.push(mine.executed_input_m / joint.executed_input_m);
                secs.extend(mine.execution_secs);
            }
            let median = |mut v: Vec<f64>| {
                v.retain(|x| x.is_finite());
                v.sort_by(f64::total_cmp);
                if v.is_empty() {
                    f64::NAN
                } else {
                    quantile(&v, 0.5)
                }
            };
            PathRow {
                roadmap: kind,
                trials: planned.len(),
                planned_ratio: median(planned),
                executed_ratio: median(executed),
                median_execution_secs: median(secs),
            }
        })
        .collect()
}

impl SoftArmStudy {
    /// The tables as Markdown.
    pub fn markdown(&self) -> String {
        use std::fmt::Write;
        let mut md = String::new();
        let c = &self.config;
        let _ = writeln!(
            md,
            "# The soft arm's study\n\n{} seeds ({:?}) x {} pairs, each obstacle-free and with one disc of {} px (margin {} px) where the tip passes moving the inputs straight from start to goal; {} nodes, k = {}; marker noise {} px.\n",
            c.seeds.len(),
            c.seeds,
            c.pairs_per_seed,
            c.obstacle_radius_px,
            c.margin_px,
            self.nodes,
            c.roadmap_k,
            c.noise_px
        );
        if c.way_round_only {
            let _ = writeln!(
                md,
                "Pairs kept where the disc leaves a way round in the data (a chain of edges clear of the inflated disc in the image-space roadmap of the same nodes at {} times their k, none of the roadmaps compared); {} drawn pairs had none and were drawn again.\n",
                WAY_ROUND_FACTOR, self.pairs_without_way_round
            );
        }
        let _ = writeln!(
            md,
            "## Table I: reached the goal with no contact (95 % Wilson interval)\n\n| roadmap | group | planned | success | true collisions |\n|---|---|---|---|---|"
        );
        for r in &self.success {
            let _ = writeln!(
                md,
                "| {} | {} | {}/{} | {} | {} |",
                r.roadmap,
                r.group.name(),
                r.planned,
                r.success.trials,
                r.success.describe(),
                r.collisions
            );
        }
        if !self.paths.is_empty() {
            let _ = writeln!(
                md,
                "\n## Table II: input motion over the actuator-space roadmap's (medians, the trials every roadmap reached)\n\n| roadmap | trials | planned | executed | execution |\n|---|---|---|---|---|"
            );
            for r in &self.paths {
                let _ = writeln!(
                    md,
                    "| {} | {} | {:.3} | {:.3} | {:.1} s |",
                    r.roadmap, r.trials, r.planned_ratio, r.executed_ratio, r.median_execution_secs
                );
            }
        }
        md
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trial(
        pair: usize,
        group: SoftArmGroup,
        roadmap: MetricKind,
        success: bool,
        m: f64,
    ) -> SoftArmTrial {
        SoftArmTrial {
            seed: 1,
            pair,
            group,
            roadmap,
            start: 0,
            goal: 1,
            obstacle: None,
            planned: true,
            no_path: None,
            waypoints: 3,
            planned_input_m: m,
            success,
            collided: !success,
            failure: None,
            execution_secs: success.then_some(10.0 * m),
            executed_input_m: 2.0 * m,
            true_final_error_px: 1.0,
            min_clearance_m: 0.01,
        }
    }

    #[test]
    fn a_config_out_of_range_is_refused_naming_the_value() {
        assert!(SoftArmStudyConfig::default().validate().is_ok());
        for (cfg, name) in [
            (
                SoftArmStudyConfig {
                    roadmap_k: 0,
                    ..SoftArmStudyConfig::default()
                },
                "roadmap_k",
            ),
            (
                SoftArmStudyConfig {
                    margin_px: f64::NAN,
                    ..SoftArmStudyConfig::default()
                },
                "margin_px",
            ),
            (
                SoftArmStudyConfig {
                    seeds: Vec::new(),
                    ..SoftArmStudyConfig::default()
                },
                "seed",
            ),
        ] {
            let e = cfg.validate().expect_err(name).to_string();
            assert!(e.contains(name), "{e}");
        }
    }

    /// A two-keypoint arm hanging from (320, 0): a disc under its base
    /// blocks the swing from one side to the other, and a short pose whose
    /// tip stays above the disc gets round it; a disc that also covers that
    /// pose's tip is a wall.
    #[test]
    fn a_way_round_is_a_chain_of_edges_each_clear_of_the_disc() {
        let node = |tip: [f64; 2], q: f64| Sample {
            image: kspace_types::ImageState::new(&[[320.0, 0.0], tip]).expect("state"),
            joints_rad: Some(kspace_types::JointVector::new(vec![q]).expect("q")),
        };
        let nodes = vec![
            node([200.0, 300.0], -1.0),
            node([440.0, 300.0], 1.0),
            node([320.0, 200.0], 0.0),
        ];
        let built = build_roadmap(
            nodes,
            None,
            MetricKind::Image,
            None,
            &BuildOptions {
                k: 2,
                ..BuildOptions::default()
            },
        )
        .expect("roadmap");
        let checker = |radius: f64| {
            let cfg = SoftArmStudyConfig {
                obstacle_radius_px: radius,
                margin_px: 5.0,
                ..SoftArmStudyConfig::default()
            };
            let scene = scene_of(SoftArmGroup::SingleObstacle, [320.0, 260.0], &cfg);
            PolygonChecker::new(&scene, CheckMode::Swept).expect("checker")
        };
        let small = checker(10.0);
        let nodes = built.roadmap.nodes();
        assert!(
            !small
                .edge_free(&nodes[0].image, &nodes[1].image)
                .expect("edge")
        );
        assert!(way_round(&built.roadmap, 0, 1, &small).expect("search"));
        assert!(!way_round(&built.roadmap, 0, 1, &checker(70.0)).expect("search"));
    }

    #[test]
    fn the_tables_count_each_group_and_compare_paths_where_every_roadmap_reached() {
        use MetricKind::{Image, Joint, Learned};
        use SoftArmGroup::{Free, SingleObstacle};
        let trials = vec![
            trial(0, Free, Joint, true, 1.0),
            trial(0, Free, Learned, true, 1.1),
            trial(0, Free, Image, true, 1.5),
            trial(1, Free, Joint, true, 1.0),
            trial(1, Free, Learned, true, 1.3),
            // The image roadmap failed pair 1: it leaves Table II.
            trial(1, Free, Image, false, 9.0),
            trial(0, SingleObstacle, Joint, true, 2.0),
            trial(0, SingleObstacle, Learned, false, 2.0),
            trial(0, SingleObstacle, Image, true, 2.0),
        ];
        let kinds = [Joint, Learned, Image];
        let t1 = success_table(&trials, &kinds);
        assert_eq!(t1.len(), 6);
        let row = |k, g| t1.iter().find(|r| r.roadmap == k && r.group == g).unwrap();
        assert_eq!(row(Image, Free).success.successes, 1);
        assert_eq!(row(Image, Free).success.trials, 2);
        assert_eq!(row(Image, Free).collisions, 1);
        assert_eq!(row(Learned, SingleObstacle).success.successes, 0);
        let t2 = path_table(&trials, &kinds);
        let image = t2.iter().find(|r| r.roadmap == Image).unwrap();
        assert_eq!(
            image.trials, 1,
            "only pair 0 of the free group reached on every roadmap"
        );
        assert!((image.planned_ratio - 1.5).abs() < 1e-12, "{image:?}");
        assert!((image.executed_ratio - 1.5).abs() < 1e-12, "{image:?}");
        assert!((t2[0].planned_ratio - 1.0).abs() < 1e-12);
        // Without the actuator-space roadmap there is no Table II.
        assert!(path_table(&trials, &[Learned, Image]).is_empty());
    }
}
