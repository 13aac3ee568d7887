//! The paper's study (its Tables I-VII and Fig. 5) on the simulator, over
//! many seeds, with every trial on record.
//!
//! # Protocol
//! For each seed: 100 obstacle-free start/goal pairs are planned on the
//! three roadmaps (Table II); then 16 obstacle-free and 10 single-obstacle
//! trials (Tables III-V), one trial in each of the four multi-obstacle
//! scenes (Table VI, with APF) and one in the shelf (Table VII) are
//! planned and servoed. A trial's start and goal are roadmap nodes whose
//! keypoints clear the inflated obstacles and whose arm clears the
//! obstacle bodies and the table in 3-D, at least 1 rad apart in joint
//! space; in an obstacle scene the straight joint-space motion between
//! them must really hit a body (judged in 3-D). Nothing filters on what
//! the planners can do: a planning failure is a failed trial.
//!
//! Every run is judged from the simulator's ground truth
//! ([`crate::sim_run`]): goal reached, no contact of the arm's link hulls
//! with a body or the table at any 1 kHz tick, joints within limits.
//! Success rates come with 95 % Wilson intervals; control means are given
//! over all runs that moved and over successes alone. Times of motion
//! are simulated seconds.
//!
//! Here: the study's configuration and its run, stage by stage; its
//! set-up before the first plan in `setup`, and what it records and
//! reports in `records`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use crate::error::{Result, StudyError};

use crate::RunFailure;
use crate::roadmaps::BuildOptions;
pub use crate::roadmaps::MetricKind;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use collision_polygon::{CheckMode, PolygonChecker, Scene};
use kspace_sim::panda::SimProfile;
use kspace_sim::panda::judge::Judge;
use kspace_types::{ImageState, KNearest, Metric, Sample};
use lazy_prm::{Endpoint, PathResult, Roadmap};
use metric_image::{ImageMetric, JointMetric};
use metric_learned::{LearnedExactKnn, LearnedFastKnn, LearnedMetric};
use sampler_dataset::Dataset;
use servo_adaptive::ServoConfig;
use servo_adaptive::score::ControlMetrics;

use crate::body::full_q;
use crate::sim_run::{
    Controller, RunOutcome, SeeingError, SimRunOptions, Vision, judge_of, simulate_with,
};
use crate::stats::{Rate, mean};

mod records;
mod setup;

pub use records::*;
pub use setup::table_obstacles;
use setup::*;
pub(crate) use setup::{Prepared, Trial, World, metric_of, prepare, roadmap_of};

/// What drives a trial: the servo along a roadmap's path, or APF.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Servo along the joint-space roadmap's path.
    Joint,
    /// Servo along the learned roadmap's path.
    Learned,
    /// Servo along the image-space roadmap's path.
    Image,
    /// The artificial potential field, straight at the goal.
    Apf,
}

impl Method {
    /// The roadmap it plans on (none for APF).
    pub fn roadmap(self) -> Option<MetricKind> {
        match self {
            Self::Joint => Some(MetricKind::Joint),
            Self::Learned => Some(MetricKind::Learned),
            Self::Image => Some(MetricKind::Image),
            Self::Apf => None,
        }
    }

    /// "joint", "learned", "image", "apf".
    pub fn name(self) -> &'static str {
        match self {
            Self::Apf => "apf",
            m => m.roadmap().map_or("apf", MetricKind::name),
        }
    }
}

/// Which table a trial belongs to.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Group {
    /// Tables III-V, no obstacles.
    ObstacleFree,
    /// Tables III-V, one obstacle.
    Obstacles,
    /// Table VI, the multi-obstacle scenes.
    Multi,
    /// Table VII, the shelf.
    Shelf,
}

impl Group {
    /// All, in the paper's order.
    pub const ALL: [Self; 4] = [
        Self::ObstacleFree,
        Self::Obstacles,
        Self::Multi,
        Self::Shelf,
    ];

    /// The methods tried in this group.
    pub fn methods(self) -> &'static [Method] {
        match self {
            Self::ObstacleFree | Self::Obstacles => {
                &[Method::Joint, Method::Learned, Method::Image]
            }
            Self::Multi => &[Method::Learned, Method::Image, Method::Apf],
            Self::Shelf => &[Method::Learned, Method::Image],
        }
    }
}

/// The single-obstacle scenes, taken in turn.
const SINGLES: [&str; 3] = ["rectangle", "triangle", "circle"];
/// The multi-obstacle scenes.
const MULTIS: [&str; 4] = ["multi-1", "multi-2", "multi-3", "multi-4"];

/// What the study runs.
#[derive(Debug, Clone)]
pub struct StudyConfig {
    /// One full set of trials per seed.
    pub seeds: Vec<u64>,
    /// Roadmap neighbours.
    pub k: usize,
    /// Table II's obstacle-free pairs per seed.
    pub table2_pairs: usize,
    /// Obstacle-free trials per seed (Tables III-V).
    pub free_trials: usize,
    /// Single-obstacle trials per seed.
    pub obstacle_trials: usize,
    /// Keypoint noise during control, pixels (the `paper` profile sets
    /// its own).
    pub noise_px: f64,
    /// How faithfully the simulator lags and errs.
    pub profile: SimProfile,
    /// Servo through the tracker (strays rejected, misses filled from the
    /// roadmap's nodes), as on a camera.
    pub tracked: bool,
    /// The servo's settings.
    pub servo: ServoConfig,
    /// Runs at once.
    pub workers: usize,
    /// Also time the exact (all-pairs) learned k-nearest and the fast
    /// search's recall against it.
    pub exact_learned: bool,
    /// Also servo the first seed's Tables IV-V trials of the learned and
    /// image roadmaps through the rendered camera and this detector.
    pub vision: Option<VisionStudy>,
    /// How wide the planner takes the arm to be around its chain.
    pub body: BodyWidth,
    /// Every obstacle's safety margin beyond the arm's width, pixels,
    /// replacing the scenes' own (`None`: the scenes' margins, which were
    /// drawn for a chain of zero width).
    pub margin_px: Option<f64>,
    /// Keep the joints within the range the collection commanded, widened
    /// by this, rad, by dead reckoning from the servo's own commands
    /// ([`servo_adaptive::JointEnvelope`]; `None`: no such guard).
    pub envelope_slack_rad: Option<f64>,
    /// Tell the planner of the table, as a user draws it into a scene:
    /// the image below the table's edge in the arm's plane, less a notch
    /// where the base stands ([`table_obstacles`]). The judge knows the
    /// table either way.
    pub table_in_scenes: bool,
    /// The learned roadmap's image-space neighbours a node, weighted by
    /// the learned distance ([`BuildOptions::image_neighbours`]; `None`:
    /// `k`, the image roadmap's edges kept as candidates; `Some(0)`: the
    /// paper's roadmap, its learned k-nearest alone).
    pub learned_image_neighbours: Option<usize>,
    /// Where Table VI's trials start.
    pub multi_starts: MultiStarts,
}

/// Where the multi-obstacle trials (Table VI) start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum MultiStarts {
    /// Anywhere free (ours): the pair drawn as the single-obstacle trials'.
    #[default]
    Anywhere,
    /// With the tool between two of the scene's obstacles, as the paper
    /// starts them ("the robot started between closely spaced
    /// obstacles"): the tip keypoint projects onto the middle three fifths
    /// of the segment joining two obstacles' centres, at most a third of
    /// its length off it.
    BetweenObstacles,
}

/// How wide the planner takes the arm around its keypoint chain.
#[derive(Debug, Clone, PartialEq)]
pub enum BodyWidth {
    /// A chain of zero width (the paper's check): only the scene's margin
    /// keeps the links' volume off the obstacles.
    Thin,
    /// Measured from this many pictures of the dataset's poses
    /// ([`crate::body::measure_body_radii`]).
    Measured(usize),
    /// These radii, pixels, one a chain segment.
    Given(Vec<f64>),
}

impl Default for StudyConfig {
    fn default() -> Self {
        Self {
            seeds: (7..17).collect(),
            k: 25,
            table2_pairs: 100,
            free_trials: 16,
            obstacle_trials: 10,
            noise_px: 0.5,
            profile: SimProfile::Paper,
            tracked: true,
            servo: ServoConfig::default(),
            workers: 2,
            exact_learned: false,
            vision: None,
            body: BodyWidth::Measured(200),
            margin_px: Some(10.0),
            envelope_slack_rad: Some(0.1),
            table_in_scenes: true,
            learned_image_neighbours: None,
            multi_starts: MultiStarts::Anywhere,
        }
    }
}

/// The vision part of the study.
#[derive(Debug, Clone)]
pub struct VisionStudy {
    /// The TorchScript keypoint detector.
    pub detector: PathBuf,
    /// Detections below this confidence count as missing.
    pub min_confidence: f64,
}

/// What the study reads.
#[derive(Debug)]
pub struct Inputs {
    /// The dataset: roadmap nodes with their recorded joint angles.
    pub dataset: Dataset,
    /// The learned distance's TorchScript model.
    pub model: PathBuf,
    /// The folder of scene fixtures (`empty.json`, `rectangle.json`, ...).
    pub scenes: PathBuf,
}

/// Reports progress of long stages.
pub trait Progress: Sync {
    /// A stage of `total` steps begins.
    fn stage(&self, what: &str, total: usize);
    /// One step done.
    fn step(&self);
}

/// Progress that goes nowhere.
pub struct Quiet;

impl Progress for Quiet {
    fn stage(&self, _: &str, _: usize) {}
    fn step(&self) {}
}

/// Runs the study. See the [module docs](self).
///
/// # Errors
/// On unreadable inputs, a dataset without joint angles, a scene where no
/// trial can be drawn, or a bad configuration; a run's own failure is a
/// result, not an error.
#[tracing::instrument(name = "study", level = "info", skip_all)]
pub fn run(cfg: &StudyConfig, inputs: &Inputs, progress: &dyn Progress) -> Result<Study> {
    if cfg.seeds.is_empty() {
        return Err(StudyError::Config(
            "the study needs at least one seed".into(),
        ));
    }
    if !(1..=16).contains(&cfg.workers) {
        return Err(StudyError::Config(format!(
            "workers {} must lie in 1..=16",
            cfg.workers
        )));
    }
    let t_all = Instant::now();
    let ds = &inputs.dataset;
    let Prepared {
        learned,
        nodes,
        roadmaps,
        build_secs,
        learned_exact,
        body_radii_px,
        worlds,
        table2_pairs,
        trials,
        skipped,
    } = prepare(cfg, inputs, progress)?;
    let (commanded, envelope_range) = commanded_ranges(ds, cfg);
    let setup = Setup {
        nodes: &nodes,
        roadmaps: &roadmaps,
        learned: &learned,
    };
    let t2_lengths = table2_lengths(&setup, &table2_pairs, &worlds, progress)?;
    let Planned {
        mut records,
        jobs,
        planned_states,
        query_secs,
    } = plan_trials(&setup, &trials, &worlds, progress)?;
    let outcomes = servo_trials(
        cfg,
        &nodes,
        &records,
        &jobs,
        &worlds,
        (envelope_range.as_ref(), &commanded),
        progress,
    )?;
    let mut exact_success = vec![false; records.len()];
    for (job, o) in jobs.iter().zip(&outcomes) {
        let rec = &mut records[job.trial];
        fill(rec, o);
        exact_success[job.trial] = o.success;
    }
    let figures = scene_figures(cfg, &trials, &worlds, &records, &planned_states);
    let vision = match &cfg.vision {
        Some(v) => Some(vision_runs(
            cfg,
            v,
            &nodes,
            &records,
            &jobs,
            &exact_success,
            &worlds,
            (envelope_range.as_ref(), &commanded),
            progress,
        )?),
        None => None,
    };

    let cells = cells(&records);
    let table2 = table2(&t2_lengths);
    let fig5 = roadmaps
        .iter()
        .map(|(k, rm)| (*k, edge_histogram(rm, &nodes)))
        .collect();
    let meta = Meta {
        seeds: cfg.seeds.clone(),
        nodes: nodes.len(),
        k: cfg.k,
        sim_profile: cfg.profile.to_string(),
        noise_px: cfg.noise_px,
        tracked: cfg.tracked,
        body_radii_px,
        margin_px: cfg.margin_px,
        envelope_slack_rad: cfg.envelope_slack_rad,
        table_in_scenes: cfg.table_in_scenes,
        protocol: crate::ablation::Protocol::of(cfg),
        jacobian_stride: cfg.servo.jacobian_stride,
        camera_delay_secs: cfg.servo.camera_delay_secs,
        learned_image_neighbours: BuildOptions {
            k: cfg.k,
            image_neighbours: cfg.learned_image_neighbours,
            ..BuildOptions::default()
        }
        .image_neighbours_for(MetricKind::Learned),
        multi_starts: cfg.multi_starts,
        dataset_checksum: format!("{:016x}", ds.checksum()),
        model_checksum: format!("{:016x}", learned.checksum()),
        secs: t_all.elapsed().as_secs_f64(),
        runs: outcomes.len() + vision.as_ref().map_or(0, |v| v.runs.len()),
    };
    Ok(Study {
        meta,
        table1: Table1 {
            build_secs,
            mean_query_secs: query_secs.iter().map(|(k, v)| (*k, mean(v))).collect(),
            learned_search: "fast: image-space candidates re-ranked by the network",
            learned_exact,
        },
        table2,
        table5: table5(&records),
        cells,
        fig5_edge_joint_displacement: fig5,
        vision,
        trials: records,
        skipped,
        roadmaps,
        figures,
    })
}

/// Lowest and highest commanded position of each moving joint, rad.
type Range = (Vec<f64>, Vec<f64>);

/// The servo's settings with the joint envelope of a run from a node
/// whose commanded position is `start` (none without a range or a start).
fn guarded(servo: &ServoConfig, range: Option<&Range>, start: Option<&[f64]>) -> ServoConfig {
    let envelope = match (range, start) {
        (Some((lo, hi)), Some(start)) => Some(servo_adaptive::JointEnvelope {
            low_rad: lo.clone(),
            high_rad: hi.clone(),
            start_rad: start.to_vec(),
        }),
        _ => None,
    };
    ServoConfig {
        envelope,
        ..servo.clone()
    }
}

fn fill(rec: &mut TrialRecord, o: &RunOutcome) {
    rec.success = o.success;
    rec.failure = o.failure_reason();
    rec.failure_kind = rec.failure.as_ref().map(RunFailure::kind);
    rec.collided = o.collided;
    rec.min_clearance_m = o.min_clearance_m.is_finite().then_some(o.min_clearance_m);
    rec.nearest = (!o.nearest.is_empty()).then(|| o.nearest.clone());
    rec.hit_joint_limit = o.hit_joint_limit;
    rec.control = Some(o.metrics);
    rec.final_error_px = Some(o.final_error_px);
    rec.executed_joint_rad = Some(o.executed_joint_rad);
    rec.camera_delay_secs = Some(o.log.camera_delay_secs);
    rec.envelope_clamps = Some(o.log.envelope_clamps);
}

fn build(
    ds: &Dataset,
    kind: MetricKind,
    learned: &LearnedMetric,
    k: usize,
    learned_image_neighbours: Option<usize>,
) -> Result<(Roadmap<Sample>, f64)> {
    let built = crate::roadmaps::build_roadmap(
        ds.node_samples(),
        Some(ds.checksum()),
        kind,
        Some(learned),
        &BuildOptions {
            k,
            image_neighbours: learned_image_neighbours,
            ..BuildOptions::default()
        },
    )?;
    Ok((built.roadmap, built.build_secs))
}

/// The joint displacement the collection commanded at each node, and
/// the range it commanded widened by the envelope's slack (when the study
/// keeps the servo inside it).
fn commanded_ranges(ds: &Dataset, cfg: &StudyConfig) -> (Vec<Option<Vec<f64>>>, Option<Range>) {
    // The range the collection commanded, and each node's place in it.
    let commanded: Vec<Option<Vec<f64>>> = ds
        .node_frames()
        .iter()
        .map(|&i| {
            ds.frames()[i]
                .commanded_rad
                .as_ref()
                .map(|q| q.as_slice().to_vec())
        })
        .collect();
    let envelope_range = cfg.envelope_slack_rad.and_then(|slack| {
        let all: Vec<&[f64]> = ds
            .frames()
            .iter()
            .filter_map(|f| f.commanded_rad.as_ref().map(|q| q.as_slice()))
            .collect();
        let n = all.first()?.len();
        let lo: Vec<f64> = (0..n)
            .map(|j| all.iter().map(|q| q[j]).fold(f64::INFINITY, f64::min) - slack)
            .collect();
        let hi: Vec<f64> = (0..n)
            .map(|j| all.iter().map(|q| q[j]).fold(f64::NEG_INFINITY, f64::max) + slack)
            .collect();
        Some((lo, hi))
    });

    (commanded, envelope_range)
}

/// Table II: each pair's joint length on each roadmap, `None` unplanned.
#[tracing::instrument(name = "study_table2", level = "info", skip_all)]
fn table2_lengths(
    setup: &Setup<'_>,
    table2_pairs: &[(usize, usize)],
    worlds: &[World],
    progress: &dyn Progress,
) -> Result<Vec<BTreeMap<MetricKind, Option<f64>>>> {
    progress.stage("table II: obstacle-free queries", table2_pairs.len());
    let mut t2_lengths: Vec<BTreeMap<MetricKind, Option<f64>>> = Vec::new();
    for &(s, g) in table2_pairs {
        let mut row = BTreeMap::new();
        for kind in MetricKind::ALL {
            let (p, _) = setup.plan(kind, s, g, &worlds[0].checker)?;
            row.insert(
                kind,
                p.ok().map(|p| {
                    p.states
                        .windows(2)
                        .map(|w| joint_dist(&w[0], &w[1]))
                        .sum::<f64>()
                }),
            );
        }
        t2_lengths.push(row);
        progress.step();
    }

    Ok(t2_lengths)
}

/// Every trial planned: its record, the job that servoes it, its path's
/// states, and each roadmap's query times.
struct Planned {
    records: Vec<TrialRecord>,
    jobs: Vec<Job>,
    planned_states: Vec<Option<Vec<Sample>>>,
    query_secs: BTreeMap<MetricKind, Vec<f64>>,
}

/// Plans every trial with every method of its group (the learned metric
/// runs here, on this thread).
#[tracing::instrument(name = "study_plan", level = "info", skip_all)]
fn plan_trials(
    setup: &Setup<'_>,
    trials: &[Trial],
    worlds: &[World],
    progress: &dyn Progress,
) -> Result<Planned> {
    let nodes = setup.nodes;
    let n_plans: usize = trials.iter().map(|t| t.group.methods().len()).sum();
    progress.stage("planning the trials", n_plans);
    let mut records: Vec<TrialRecord> = Vec::new();
    let mut jobs: Vec<Job> = Vec::new();
    let mut planned_states: Vec<Option<Vec<Sample>>> = Vec::new();
    let mut query_secs: BTreeMap<MetricKind, Vec<f64>> = BTreeMap::new();
    for (ti, t) in trials.iter().enumerate() {
        let w = &worlds[t.world];
        for (mi, &method) in t.group.methods().iter().enumerate() {
            let mut rec = TrialRecord {
                seed: t.seed,
                group: t.group,
                scene: w.name.clone(),
                start: t.start,
                goal: t.goal,
                method,
                planned: true,
                plan_secs: None,
                path: None,
                success: false,
                failure: None,
                failure_kind: None,
                collided: false,
                min_clearance_m: None,
                nearest: None,
                hit_joint_limit: false,
                control: None,
                final_error_px: None,
                executed_joint_rad: None,
                camera_delay_secs: None,
                envelope_clamps: None,
            };
            let run_seed = t
                .seed
                .wrapping_mul(1_000_003)
                .wrapping_add((ti * 4 + mi) as u64);
            let mut states = None;
            match method.roadmap() {
                Some(kind) => {
                    let (p, secs) = setup.plan(kind, t.start, t.goal, &w.checker)?;
                    rec.plan_secs = Some(secs);
                    query_secs.entry(kind).or_default().push(secs);
                    match p {
                        Ok(p) => {
                            rec.path = Some(PathStats::of(&p.states));
                            jobs.push(Job {
                                trial: records.len(),
                                world: t.world,
                                path: p.states.iter().map(|s| s.image.clone()).collect(),
                                seed: run_seed,
                            });
                            states = Some(p.states);
                        }
                        Err(f) => {
                            rec.planned = false;
                            rec.failure_kind = Some(f.kind());
                            rec.failure = Some(f);
                        }
                    }
                }
                None => jobs.push(Job {
                    trial: records.len(),
                    world: t.world,
                    path: vec![nodes[t.goal].image.clone()],
                    seed: run_seed,
                }),
            }
            records.push(rec);
            planned_states.push(states);
            progress.step();
        }
    }

    Ok(Planned {
        records,
        jobs,
        planned_states,
        query_secs,
    })
}

/// Servoes every planned trial on a simulator of its own, `cfg.workers`
/// at once.
#[tracing::instrument(name = "study_servo", level = "info", skip_all)]
fn servo_trials(
    cfg: &StudyConfig,
    nodes: &[Sample],
    records: &[TrialRecord],
    jobs: &[Job],
    worlds: &[World],
    (envelope_range, commanded): (Option<&Range>, &[Option<Vec<f64>>]),
    progress: &dyn Progress,
) -> Result<Vec<RunOutcome>> {
    let base = SimRunOptions {
        profile: cfg.profile,
        track_exact: cfg.tracked.then(|| {
            (
                nodes
                    .iter()
                    .map(|n| n.image.clone())
                    .collect::<Vec<_>>()
                    .into(),
                kspace_vision::TrackerConfig::default(),
            )
        }),
        ..SimRunOptions::default()
    };
    progress.stage("servoing the trials on the simulator", jobs.len());
    parallel(cfg.workers, jobs, progress, |job| {
        let rec = &records[job.trial];
        let w = &worlds[job.world];
        let opts = SimRunOptions {
            judge: Some(w.judge.clone()),
            ..base.clone()
        };
        let controller = if rec.method == Method::Apf {
            Controller::Apf
        } else {
            Controller::Servo
        };
        simulate_with(
            &nodes[rec.start],
            &job.path,
            &w.checker,
            controller,
            cfg.noise_px,
            job.seed,
            &guarded(&cfg.servo, envelope_range, commanded[rec.start].as_deref()),
            &opts,
        )
    })
}

/// The first seed's multi-obstacle and shelf paths, for pictures.
#[tracing::instrument(name = "study_figures", level = "info", skip_all)]
fn scene_figures(
    cfg: &StudyConfig,
    trials: &[Trial],
    worlds: &[World],
    records: &[TrialRecord],
    planned_states: &[Option<Vec<Sample>>],
) -> Vec<ScenePaths> {
    let mut figures = Vec::new();
    for t in trials
        .iter()
        .filter(|t| t.seed == cfg.seeds[0] && matches!(t.group, Group::Multi | Group::Shelf))
    {
        let w = &worlds[t.world];
        let paths = records
            .iter()
            .zip(planned_states)
            .filter(|(r, _)| r.seed == t.seed && r.scene == w.name && r.start == t.start)
            .filter_map(|(r, s)| Some((r.method.roadmap()?, s.as_ref()?)))
            .map(|(k, s)| (k, s.iter().map(|x| x.image.clone()).collect()))
            .collect();
        figures.push(ScenePaths {
            name: w.name.clone(),
            scene: w.scene.clone(),
            paths,
        });
    }
    figures
}

/// Runs `f` on every job, `workers` threads at once, in order.
fn parallel<J: Sync, T: Send>(
    workers: usize,
    jobs: &[J],
    progress: &dyn Progress,
    f: impl Fn(&J) -> Result<T> + Sync,
) -> Result<Vec<T>> {
    let next = std::sync::atomic::AtomicUsize::new(0);
    let slots: Vec<std::sync::Mutex<Option<Result<T>>>> =
        jobs.iter().map(|_| std::sync::Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..workers.min(jobs.len()).max(1) {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    let Some(job) = jobs.get(k) else { break };
                    let r = f(job);
                    if let Ok(mut slot) = slots[k].lock() {
                        *slot = Some(r);
                    }
                    progress.step();
                }
            });
        }
    });
    slots
        .into_iter()
        .map(|s| {
            s.into_inner()
                .ok()
                .flatten()
                .ok_or(StudyError::Unfinished)?
        })
        .collect()
}

#[allow(clippy::too_many_arguments)]
#[tracing::instrument(name = "study_vision", level = "info", skip_all)]
fn vision_runs(
    cfg: &StudyConfig,
    v: &VisionStudy,
    nodes: &[Sample],
    records: &[TrialRecord],
    jobs: &[Job],
    exact_success: &[bool],
    worlds: &[World],
    (envelope, commanded): (Option<&Range>, &[Option<Vec<f64>>]),
    progress: &dyn Progress,
) -> Result<VisionResults> {
    let n_kp = nodes.first().map_or(0, |n| n.image.n_keypoints());
    // Fail early on a detector that does not fit.
    kspace_vision::TorchDetector::load(&v.detector, n_kp, [640, 480]).map_err(|source| {
        StudyError::Detector {
            path: v.detector.clone(),
            source,
        }
    })?;
    let picked: Vec<&Job> = jobs
        .iter()
        .filter(|j| {
            let r = &records[j.trial];
            r.seed == cfg.seeds[0]
                && matches!(r.group, Group::ObstacleFree | Group::Obstacles)
                && matches!(r.method, Method::Learned | Method::Image)
        })
        .collect();
    let vision = Vision {
        detector: v.detector.clone(),
        min_confidence: v.min_confidence,
        track_states: Some(nodes.iter().map(|n| n.image.clone()).collect()),
        tracker: kspace_vision::TrackerConfig::default(),
        render: kspace_sim::panda::render::RenderConfig {
            seed: cfg.seeds[0],
            ..kspace_sim::panda::render::RenderConfig::default()
        },
    };
    if cfg.workers > 1 {
        metric_learned::set_threads(1);
    }
    let t = Instant::now();
    progress.stage("vision: servoing through the rendered camera", picked.len());
    let outcomes = parallel(cfg.workers, &picked, progress, |job| {
        let rec = &records[job.trial];
        let w = &worlds[job.world];
        simulate_with(
            &nodes[rec.start],
            &job.path,
            &w.checker,
            Controller::Servo,
            0.0,
            job.seed,
            &guarded(&cfg.servo, envelope, commanded[rec.start].as_deref()),
            &SimRunOptions {
                vision: Some(vision.clone()),
                profile: cfg.profile,
                judge: Some(w.judge.clone()),
                ..SimRunOptions::default()
            },
        )
    })?;
    let runs = picked
        .iter()
        .zip(outcomes)
        .map(|(job, o)| {
            let failure = o.failure_reason();
            VisionRecord {
                trial: job.trial,
                exact_success: exact_success[job.trial],
                vision_success: o.success,
                failure_kind: failure.as_ref().map(RunFailure::kind),
                failure,
                collided: o.collided,
                min_clearance_m: o.min_clearance_m,
                final_error_px: o.final_error_px,
                waypoints_reached: o.waypoints_reached,
                waypoints: o.waypoints,
                seeing: o.seeing,
            }
        })
        .collect();
    Ok(VisionResults {
        detector: v.detector.display().to_string(),
        min_confidence: v.min_confidence,
        secs: t.elapsed().as_secs_f64(),
        runs,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(group: Group, method: Method, planned: bool, success: bool) -> TrialRecord {
        TrialRecord {
            seed: 1,
            group,
            scene: "empty".into(),
            start: 0,
            goal: 1,
            method,
            planned,
            plan_secs: Some(0.01),
            path: planned.then_some(PathStats {
                waypoints: 5,
                joint_total_rad: 2.0,
                px_total: 1000.0,
                joint_between_waypoints_rad: 0.5,
                px_between_waypoints: 250.0,
            }),
            success,
            failure: (!success).then_some(RunFailure::GoalNotReached),
            failure_kind: (!success).then(|| "goal not reached".into()),
            collided: false,
            min_clearance_m: planned.then_some(0.1),
            nearest: None,
            hit_joint_limit: false,
            control: None,
            final_error_px: None,
            executed_joint_rad: None,
            camera_delay_secs: None,
            envelope_clamps: None,
        }
    }

    /// A planning failure fails its trial: it counts in the control rate's
    /// denominator and among the failures.
    #[test]
    fn planning_failures_count_against_control() {
        let rs = vec![
            record(Group::Obstacles, Method::Image, true, true),
            record(Group::Obstacles, Method::Image, true, true),
            record(Group::Obstacles, Method::Image, false, false),
            record(Group::Obstacles, Method::Image, true, false),
        ];
        let cells = cells(&rs);
        assert_eq!(cells.len(), 1);
        let c = &cells[0];
        assert_eq!((c.control.successes, c.control.trials), (2, 4));
        assert_eq!((c.planning.successes, c.planning.trials), (3, 4));
        assert_eq!(
            (
                c.control_when_planned.successes,
                c.control_when_planned.trials
            ),
            (2, 3)
        );
        assert_eq!(c.failures["goal not reached"], 2);
        assert_eq!(c.paths.paths, 3);
        assert!((c.paths.rad_per_1000_px - 2.0).abs() < 1e-12);
    }

    /// Table V parts the trials by the image roadmap's run: a trial's
    /// every roadmap goes where its image record's success sends it; the
    /// multi-obstacle trials and APF stay out.
    #[test]
    fn table5_parts_trials_by_the_image_roadmaps_outcome() {
        let trial = |goal: usize, image_ok: bool, waypoints: usize| {
            [Method::Joint, Method::Learned, Method::Image, Method::Apf].map(|m| {
                let mut r = record(Group::ObstacleFree, m, true, m != Method::Image || image_ok);
                r.goal = goal;
                if let Some(p) = r.path.as_mut() {
                    p.waypoints = waypoints;
                }
                r
            })
        };
        let mut rs: Vec<TrialRecord> = [trial(1, true, 4), trial(2, true, 6), trial(3, false, 11)]
            .into_iter()
            .flatten()
            .collect();
        // The image roadmap found no path in one more failed trial.
        let mut unplanned = trial(4, false, 20);
        unplanned[2] = record(Group::ObstacleFree, Method::Image, false, false);
        unplanned[2].goal = 4;
        rs.extend(unplanned);
        // A multi-obstacle trial is not Table V's.
        let mut multi = record(Group::Multi, Method::Image, true, false);
        multi.goal = 5;
        rs.push(multi);
        let t = table5(&rs);
        assert_eq!((t.image_succeeded.trials, t.image_failed.trials), (2, 2));
        let ok = &t.image_succeeded.paths;
        assert_eq!(ok[&MetricKind::Learned].paths, 2);
        assert!((ok[&MetricKind::Joint].waypoints - 5.0).abs() < 1e-12);
        let failed = &t.image_failed.paths;
        assert_eq!(failed[&MetricKind::Joint].paths, 2);
        assert!((failed[&MetricKind::Joint].waypoints - 15.5).abs() < 1e-12);
        // The image roadmap's own paths: only the one it planned.
        assert_eq!(failed[&MetricKind::Image].paths, 1);
        assert!((failed[&MetricKind::Image].waypoints - 11.0).abs() < 1e-12);
    }

    /// The drawn table: below row ~405 (the table top in the arm's plane),
    /// with a notch around the base, which it leaves free.
    #[test]
    fn the_table_is_drawn_below_its_edge_around_the_base() {
        let table = table_obstacles(50.0);
        assert_eq!(table.len(), 2);
        let scene = Scene {
            image_size: [640, 480],
            safety_margin_px: 0.0,
            obstacles: table,
        };
        let checker = PolygonChecker::new(&scene, CheckMode::Swept).expect("valid");
        let at = |p: [f64; 2], q: [f64; 2]| {
            checker.state_hits(&ImageState::new(&[p, q]).expect("state"), 0.0)
        };
        // Just above the edge: clear; just below, left and right: the
        // table; the base's own column: the notch.
        assert!(!at([20.0, 400.0], [600.0, 400.0]));
        assert!(at([20.0, 410.0], [30.0, 410.0]));
        assert!(at([600.0, 410.0], [610.0, 410.0]));
        assert!(!at([232.0, 470.0], [232.0, 300.0]));
    }

    #[test]
    fn table2_compares_pairs_every_roadmap_connected() {
        let row = |j: Option<f64>, l: Option<f64>, i: Option<f64>| {
            BTreeMap::from([
                (MetricKind::Joint, j),
                (MetricKind::Learned, l),
                (MetricKind::Image, i),
            ])
        };
        let t = table2(&[
            row(Some(1.0), Some(1.2), Some(2.0)),
            row(Some(3.0), Some(3.0), Some(4.0)),
            row(Some(1.0), None, Some(9.0)),
        ]);
        assert_eq!(t.pairs, 3);
        assert_eq!(t.common_pairs, 2);
        assert_eq!(t.planned[&MetricKind::Learned].successes, 2);
        assert!((t.mean_joint_distance_rad[&MetricKind::Joint] - 2.0).abs() < 1e-12);
        assert!((t.mean_joint_distance_rad[&MetricKind::Image] - 3.0).abs() < 1e-12);
        assert!((t.learned_over_joint - 1.05).abs() < 1e-12);
    }
}
