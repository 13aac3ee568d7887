//! `planner-app experiment paper`: the paper's study on the simulator:
//! joint-space vs learned vs image-space roadmaps, with fixed seeds.

// The three roadmaps are indexed in parallel arrays throughout.
#![allow(clippy::needless_range_loop)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use serde_json::{Value, json};

use collision_polygon::{CheckMode, PolygonChecker, Scene};
use hal_panda::{SimConfig, SimPanda};
use kspace_types::{KNearest, Metric, Sample};
use lazy_prm::{Endpoint, PathResult, Roadmap};
use metric_image::{ImageMetric, JointMetric};
use metric_learned::{LearnedExactKnn, LearnedFastKnn, LearnedMetric};
use sampler_dataset::Dataset;
use servo_adaptive::ServoConfig;

use crate::draw::Canvas;
use crate::roadmap_cmd::{KnnKind, MetricKind, build_from};
use kspace_study::sim_run::{Controller, RunOutcome, simulate_with};

#[derive(Debug, Args)]
pub struct ExperimentArgs {
    /// Which study (only `paper`).
    pub which: String,
    /// Output folder: report.md, results.json, figures, roadmaps.
    #[arg(long)]
    pub out: PathBuf,
    /// Dataset folder (or file).
    #[arg(long, default_value = "data/dataset")]
    pub dataset: PathBuf,
    /// The learned model.
    #[arg(long, default_value = "data/model.pt")]
    pub model: PathBuf,
    /// Folder of scene fixtures.
    #[arg(long, default_value = "fixtures/scenes")]
    pub scenes: PathBuf,
    /// Seed of the start/goal draws and the keypoint noise.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Keypoint noise during control, pixels.
    #[arg(long, default_value_t = 0.5)]
    pub noise_px: f64,
    /// Also build the learned roadmap with exact (all-pairs) k-nearest,
    /// for Table I and the fast search's recall (about a minute).
    #[arg(long)]
    pub exact_learned: bool,
    /// Also servo the Table IV-V trials of the learned and image roadmaps
    /// through the rendered camera and the keypoint detector (tracked),
    /// beside the same trials with exact keypoints.
    #[arg(long)]
    pub vision: bool,
    /// The keypoint detector of `--vision`.
    #[arg(long, default_value = "fixtures/detector/panda-sim.pt")]
    pub detector: PathBuf,
    /// Detections below this confidence count as missing (`--vision`).
    #[arg(long, default_value_t = crate::devices::DEFAULT_MIN_CONFIDENCE)]
    pub min_confidence: f64,
    /// Simulated runs at once in `--vision` (each renders and detects on
    /// one core).
    #[arg(long, default_value_t = 2)]
    pub workers: usize,
    /// Control periods each Jacobian sample spans (the servo's
    /// `jacobian_stride`), for every run.
    #[arg(long, default_value_t = ServoConfig::default().jacobian_stride)]
    pub jacobian_stride: usize,
    /// Straight-line targets between waypoints wherever a feature keypoint
    /// would move farther than this (the servo's `densify_px`; 0: none).
    #[arg(long, default_value_t = ServoConfig::default().densify_px)]
    pub densify_px: f64,
    /// The simulator's fidelity for every run: ideal, limits or paper
    /// (`run --help`; `paper` sets its own keypoint noise).
    #[arg(long, default_value_t = hal_panda::SimProfile::Limits)]
    pub sim_profile: hal_panda::SimProfile,
    /// Servo on the simulator's keypoints as the camera gives them, not
    /// through the tracker (which rejects strays and fills misses from the
    /// roadmap's nodes, as `run` does on a camera and the vision runs
    /// always do).
    #[arg(long)]
    pub no_track: bool,
}

const NAMES: [&str; 3] = ["joint", "learned", "image"];

struct Setup {
    nodes: Vec<Sample>,
    roadmaps: Vec<Roadmap<Sample>>,
    learned: LearnedMetric,
}

impl Setup {
    /// A lazy query on roadmap `i` between two nodes, with a fresh cache.
    fn plan(
        &self,
        i: usize,
        start: usize,
        goal: usize,
        checker: &PolygonChecker,
    ) -> Result<PathResult<Sample>, lazy_prm::PrmError> {
        let rm = &self.roadmaps[i];
        rm.query(
            &Endpoint::Node(start),
            &Endpoint::Node(goal),
            self.metric(i),
            checker,
            &mut rm.edge_cache(),
        )
    }

    fn metric(&self, i: usize) -> &dyn Metric<Sample> {
        match i {
            0 => &JointMetric,
            1 => &self.learned,
            _ => &ImageMetric,
        }
    }
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

fn joint_dist(a: &Sample, b: &Sample) -> f64 {
    match (&a.joints_rad, &b.joints_rad) {
        (Some(x), Some(y)) => x.distance(y).unwrap_or(f64::NAN),
        _ => f64::NAN,
    }
}

/// Path statistics of Table III.
#[derive(Debug, Clone, Default, Serialize)]
struct PathStats {
    waypoints: f64,
    joint_between_waypoints_rad: f64,
    px_between_waypoints: f64,
    joint_total_rad: f64,
    px_total: f64,
    rad_per_1000_px: f64,
}

fn path_stats(paths: &[&PathResult<Sample>]) -> PathStats {
    let mut s = PathStats::default();
    if paths.is_empty() {
        return s;
    }
    let (mut jw, mut pw, mut jt, mut pt, mut wp) = (vec![], vec![], vec![], vec![], vec![]);
    for p in paths {
        let joints: Vec<f64> = p
            .states
            .windows(2)
            .map(|w| joint_dist(&w[0], &w[1]))
            .collect();
        let px: Vec<f64> = p
            .states
            .windows(2)
            .map(|w| w[0].image.euclidean_px(&w[1].image).unwrap_or(f64::NAN))
            .collect();
        wp.push(p.states.len() as f64);
        jw.push(mean(&joints));
        pw.push(mean(&px));
        jt.push(joints.iter().sum());
        pt.push(px.iter().sum());
    }
    s.waypoints = mean(&wp);
    s.joint_between_waypoints_rad = mean(&jw);
    s.px_between_waypoints = mean(&pw);
    s.joint_total_rad = mean(&jt);
    s.px_total = mean(&pt);
    s.rad_per_1000_px = 1000.0 * s.joint_total_rad / s.px_total;
    s
}

/// Control statistics of Tables IV-VII.
#[derive(Debug, Clone, Default, Serialize)]
struct ControlStats {
    successes: usize,
    trials: usize,
    system_rise_secs: f64,
    system_settling_secs: f64,
    ee_rise_secs: f64,
    ee_settling_secs: f64,
    overshoot_pct: f64,
    execution_secs: f64,
    failures: Vec<String>,
}

fn control_stats(runs: &[RunOutcome]) -> ControlStats {
    let ok: Vec<&RunOutcome> = runs.iter().filter(|r| r.success).collect();
    let pick = |f: &dyn Fn(&RunOutcome) -> Option<f64>| {
        mean(&ok.iter().filter_map(|r| f(r)).collect::<Vec<_>>())
    };
    ControlStats {
        successes: ok.len(),
        trials: runs.len(),
        system_rise_secs: pick(&|r| r.metrics.system.rise_secs),
        system_settling_secs: pick(&|r| r.metrics.system.settling_secs),
        ee_rise_secs: pick(&|r| r.metrics.end_effector.rise_secs),
        ee_settling_secs: pick(&|r| r.metrics.end_effector.settling_secs),
        overshoot_pct: pick(&|r| Some(r.metrics.system.overshoot_pct)),
        execution_secs: pick(&|r| Some(r.metrics.execution_secs)),
        failures: runs.iter().filter_map(RunOutcome::failure_reason).collect(),
    }
}

/// Draws start/goal node pairs: both clear of the (inflated) obstacles and,
/// when `blocked`, with an obstacle across the straight joint-space motion
/// between them (judged on the simulator: benchmark set-up only).
fn pick_pairs(
    setup: &Setup,
    checker: &PolygonChecker,
    n: usize,
    blocked: bool,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<(usize, usize)>> {
    pick_pairs_where(setup, checker, n, blocked, rng, &|_| true)
}

/// As [`pick_pairs`], with starts that also satisfy `start_ok`.
fn pick_pairs_where(
    setup: &Setup,
    checker: &PolygonChecker,
    n: usize,
    blocked: bool,
    rng: &mut ChaCha8Rng,
    start_ok: &dyn Fn(&Sample) -> bool,
) -> Result<Vec<(usize, usize)>> {
    let sim = SimPanda::new(SimConfig::default())?;
    let free = PolygonChecker::new(&Scene::empty([640, 480]), CheckMode::Swept)?;
    let nodes = &setup.nodes;
    let mut pairs = Vec::new();
    for _ in 0..200_000 {
        if pairs.len() == n {
            break;
        }
        let (s, g) = (
            rng.random_range(0..nodes.len()),
            rng.random_range(0..nodes.len()),
        );
        if s == g
            || !start_ok(&nodes[s])
            || checker.state_hits(&nodes[s].image, 0.0)
            || checker.state_hits(&nodes[g].image, 0.0)
        {
            continue;
        }
        let (Some(qs), Some(qg)) = (&nodes[s].joints_rad, &nodes[g].joints_rad) else {
            bail!("the experiment needs a dataset with recorded joint angles");
        };
        if qs.distance(qg).unwrap_or(0.0) < 1.0 {
            continue;
        }
        if blocked {
            let in_way = (1..20).any(|k| {
                let t = f64::from(k) / 20.0;
                let q: Vec<f64> = qs
                    .as_slice()
                    .iter()
                    .zip(qg.as_slice())
                    .map(|(a, b)| a + t * (b - a))
                    .collect();
                sim.image_state_at(&q)
                    .is_some_and(|st| checker.state_hits(&st, 0.0))
            });
            if !in_way {
                continue;
            }
        }
        // Every roadmap must be able to connect them without obstacles.
        let all = (0..3).all(|i| setup.plan(i, s, g, &free).is_ok());
        if all {
            pairs.push((s, g));
        }
    }
    if pairs.len() < n {
        bail!(
            "found only {} of {n} suitable start/goal pairs",
            pairs.len()
        );
    }
    Ok(pairs)
}

fn load_scene(dir: &Path, name: &str) -> Result<(Scene, PolygonChecker)> {
    let scene = Scene::load(&dir.join(format!("{name}.json")))?;
    let checker = PolygonChecker::new(&scene, CheckMode::Swept)?;
    Ok((scene, checker))
}

/// `opts` with the 3-D judge of scene `name`.
fn judged(
    dir: &Path,
    name: &str,
    opts: &kspace_study::sim_run::SimRunOptions,
) -> Result<kspace_study::sim_run::SimRunOptions> {
    let (scene, _) = load_scene(dir, name)?;
    Ok(kspace_study::sim_run::SimRunOptions {
        judge: Some(std::sync::Arc::new(kspace_study::sim_run::judge_of(
            &scene,
        )?)),
        ..opts.clone()
    })
}

pub fn run(a: &ExperimentArgs) -> Result<()> {
    if a.which != "paper" {
        bail!(
            "unknown experiment {:?}; the one available is `paper`",
            a.which
        );
    }
    std::fs::create_dir_all(a.out.join("figures"))
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let t_all = Instant::now();
    let ds = Dataset::load(&a.dataset)?;
    let learned = LearnedMetric::load(&a.model, ds.meta().n_keypoints)?;
    let mut results: BTreeMap<&str, Value> = BTreeMap::new();

    // Table I (creation).
    eprintln!("building the joint, learned and image roadmaps");
    let mut roadmaps = Vec::new();
    let mut build_secs = Vec::new();
    for (kind, knn) in [
        (MetricKind::Joint, KnnKind::Auto),
        (MetricKind::Learned, KnnKind::Fast),
        (MetricKind::Image, KnnKind::Auto),
    ] {
        let (rm, secs) = build_from(&ds, kind, Some(&a.model), 25, knn)?;
        rm.save(&a.out.join(format!("roadmaps/{}.kspr", rm.metric_name())))?;
        roadmaps.push(rm);
        build_secs.push(secs);
    }
    let nodes = ds.node_samples();
    let mut exact_learned = Value::Null;
    if a.exact_learned {
        eprintln!("timing the exact learned k-nearest (all pairs)");
        let t = Instant::now();
        let exact = LearnedExactKnn(&learned).k_nearest(&nodes, 25)?;
        let exact_secs = t.elapsed().as_secs_f64();
        let fast = LearnedFastKnn::new(&learned).k_nearest(&nodes, 25)?;
        let hits: usize = exact
            .iter()
            .zip(&fast)
            .map(|(e, f)| e.iter().filter(|p| f.iter().any(|q| q.0 == p.0)).count())
            .sum();
        exact_learned = json!({"knn_secs": exact_secs, "fast_recall_at_25": hits as f64 / (25 * nodes.len()) as f64});
    }
    let setup = Setup {
        nodes,
        roadmaps,
        learned,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(a.seed);
    let cfg = ServoConfig {
        jacobian_stride: a.jacobian_stride,
        densify_px: a.densify_px,
        ..ServoConfig::default()
    };
    cfg.validate(setup.nodes.first().map_or(0, |n| n.image.n_keypoints()))?;
    let opts = profiled(a, &setup);

    // Table II: 100 random pairs, no obstacles.
    eprintln!("table II: 100 random obstacle-free queries");
    let (_, free) = load_scene(&a.scenes, "empty")?;
    let pairs100 = pick_pairs(&setup, &free, 100, false, &mut rng)?;
    let mut t2 = vec![vec![]; 3];
    for &(s, g) in &pairs100 {
        for i in 0..3 {
            let p = setup.plan(i, s, g, &free)?;
            t2[i].push(
                p.states
                    .windows(2)
                    .map(|w| joint_dist(&w[0], &w[1]))
                    .sum::<f64>(),
            );
        }
    }
    results.insert(
        "table2_mean_joint_distance_rad",
        json!(
            NAMES
                .iter()
                .zip(&t2)
                .map(|(n, v)| (n.to_string(), mean(v)))
                .collect::<BTreeMap<_, _>>()
        ),
    );

    // Table III-V: 16 obstacle-free and 10 single-obstacle pairs, planned then servoed.
    eprintln!("tables III-V: 16 obstacle-free and 10 obstacle queries, planned and servoed");
    let singles = ["rectangle", "triangle", "circle"];
    let mut trials: Vec<(String, usize, usize)> = pick_pairs(&setup, &free, 16, false, &mut rng)?
        .into_iter()
        .map(|(s, g)| ("empty".to_owned(), s, g))
        .collect();
    for k in 0..10 {
        let name = singles[k % 3];
        let (_, checker) = load_scene(&a.scenes, name)?;
        let (s, g) = pick_pairs(&setup, &checker, 1, true, &mut rng)?[0];
        trials.push((name.to_owned(), s, g));
    }
    let mut query_secs = vec![vec![]; 3];
    let mut t3: Vec<Vec<Vec<PathResult<Sample>>>> = vec![vec![vec![]; 3]; 2];
    let mut t45: Vec<Vec<Vec<RunOutcome>>> = vec![vec![vec![]; 3]; 2];
    // (trial, roadmap, path, exact outcome) of the learned and image runs.
    let mut replays: Vec<Replay> = Vec::new();
    for (idx, (scene_name, s, g)) in trials.iter().enumerate() {
        let group = usize::from(scene_name != "empty");
        let (scene, checker) = load_scene(&a.scenes, scene_name)?;
        for i in 0..3 {
            let t = Instant::now();
            let planned = setup.plan(i, *s, *g, &checker);
            query_secs[i].push(t.elapsed().as_secs_f64());
            let Ok(p) = planned else {
                t45[group][i].push(failed_run(&format!(
                    "planning failed: {}",
                    planned.err().map(|e| e.to_string()).unwrap_or_default()
                )));
                continue;
            };
            let (path, outcome) = servo(
                &setup,
                *s,
                &p,
                &scene,
                &checker,
                a.noise_px,
                a.seed + idx as u64,
                &cfg,
                &opts,
            )?;
            if i > 0 {
                replays.push(Replay {
                    trial: idx,
                    roadmap: i,
                    path,
                    exact_success: outcome.success,
                });
            }
            t45[group][i].push(outcome);
            t3[group][i].push(p);
        }
    }
    let mut t1 = BTreeMap::new();
    for i in 0..3 {
        t1.insert(
            NAMES[i].to_string(),
            json!({"build_secs": build_secs[i], "mean_query_secs": mean(&query_secs[i])}),
        );
    }
    t1.insert("learned_exact_knn".into(), exact_learned);
    results.insert("table1_times", json!(t1));
    let groups = ["obstacle_free", "obstacles"];
    let mut t3j = BTreeMap::new();
    let mut t45j = BTreeMap::new();
    for g in 0..2 {
        let mut per3 = BTreeMap::new();
        let mut per45 = BTreeMap::new();
        for i in 0..3 {
            per3.insert(
                NAMES[i].to_string(),
                json!(path_stats(&t3[g][i].iter().collect::<Vec<_>>())),
            );
            per45.insert(NAMES[i].to_string(), json!(control_stats(&t45[g][i])));
        }
        t3j.insert(groups[g].to_string(), json!(per3));
        t45j.insert(groups[g].to_string(), json!(per45));
    }
    results.insert("table3_paths", json!(t3j));
    results.insert("table4_5_control", json!(t45j));
    if a.vision {
        results.insert(
            "vision",
            vision_runs(a, &setup, &trials, &replays, &cfg, &opts)?,
        );
    }

    // Table VI: multi-obstacle scenes, learned and image roadmaps and APF.
    eprintln!("table VI: multi-obstacle scenes with APF");
    let mut t6: BTreeMap<String, Vec<Value>> = BTreeMap::new();
    let mut t6_runs: Vec<Vec<RunOutcome>> = vec![vec![]; 3];
    let mut t6_planned = [0usize; 2];
    for (k, name) in ["multi-1", "multi-2", "multi-3", "multi-4"]
        .iter()
        .enumerate()
    {
        let (scene, checker) = load_scene(&a.scenes, name)?;
        let (s, g) = pick_pairs(&setup, &checker, 1, true, &mut rng)?[0];
        let mut drawn = Vec::new();
        for (slot, i) in [(0, 1usize), (1, 2usize)] {
            match setup.plan(i, s, g, &checker) {
                Ok(p) => {
                    t6_planned[slot] += 1;
                    let (path, o) = servo(
                        &setup,
                        s,
                        &p,
                        &scene,
                        &checker,
                        a.noise_px,
                        a.seed + 100 + k as u64,
                        &cfg,
                        &opts,
                    )?;
                    t6.entry(NAMES[i].into()).or_default().push(json!({"scene": name, "start": s, "goal": g, "planned": true, "control_success": o.success, "failure": o.failure}));
                    t6_runs[slot].push(o);
                    drawn.push((NAMES[i], path));
                }
                Err(e) => {
                    t6.entry(NAMES[i].into()).or_default().push(json!({"scene": name, "start": s, "goal": g, "planned": false, "reason": e.to_string()}));
                }
            }
        }
        let goal = vec![setup.nodes[g].image.clone()];
        let o = simulate_with(
            &setup.nodes[s],
            &goal,
            &checker,
            Controller::Apf,
            a.noise_px,
            a.seed + 200 + k as u64,
            &cfg,
            &judged(&a.scenes, name, &opts)?,
        )?;
        t6.entry("apf".into()).or_default().push(json!({"scene": name, "start": s, "goal": g, "control_success": o.success, "failure": o.failure}));
        t6_runs[2].push(o);
        scene_png(
            &a.out.join(format!("figures/{name}.png")),
            &scene,
            &drawn,
            name,
        )?;
    }
    results.insert(
        "table6_multi_obstacle",
        json!({
            "learned": {"planning_successes": t6_planned[0], "planning_trials": 4, "control": control_stats(&t6_runs[0]), "runs": t6["learned"]},
            "image": {"planning_successes": t6_planned[1], "planning_trials": 4, "control": control_stats(&t6_runs[1]), "runs": t6["image"]},
            "apf": {"control": control_stats(&t6_runs[2]), "runs": t6["apf"]},
        }),
    );

    // Table VII: the shelf.
    eprintln!("table VII: the shelf");
    let (scene, checker) = load_scene(&a.scenes, "shelf")?;
    // Start with the tool reaching into the shelf (tip right of its front edge).
    let front_px = scene
        .obstacles
        .iter()
        .filter_map(|o| o.shape.outline())
        .flatten()
        .map(|p| p[0])
        .fold(f64::INFINITY, f64::min);
    let in_shelf = move |n: &Sample| {
        n.image
            .points()
            .last()
            .is_some_and(|tip| tip[0] > front_px + 5.0)
    };
    let (s, g) = pick_pairs_where(&setup, &checker, 1, true, &mut rng, &in_shelf)?[0];
    let mut t7 = BTreeMap::new();
    let mut drawn = Vec::new();
    for i in [1usize, 2] {
        let entry = match setup.plan(i, s, g, &checker) {
            Ok(p) => {
                let (path, o) = servo(
                    &setup,
                    s,
                    &p,
                    &scene,
                    &checker,
                    a.noise_px,
                    a.seed + 300,
                    &cfg,
                    &opts,
                )?;
                drawn.push((NAMES[i], path));
                json!({"planning_successes": 1, "control": control_stats(&[o])})
            }
            Err(e) => json!({"planning_successes": 0, "reason": e.to_string()}),
        };
        t7.insert(NAMES[i].to_string(), entry);
    }
    scene_png(&a.out.join("figures/shelf.png"), &scene, &drawn, "shelf")?;
    results.insert("table7_shelf", json!(t7));

    // Fig. 5: joint displacement along roadmap edges.
    let hist = edge_histograms(&setup);
    histogram_png(
        &a.out.join("figures/fig5_edge_joint_displacement.png"),
        &hist,
    )?;
    results.insert(
        "fig5_edge_joint_displacement",
        json!(
            hist.iter()
                .map(|(n, h)| (n.to_string(), h.clone()))
                .collect::<BTreeMap<_, _>>()
        ),
    );
    results.insert("meta", json!({"tracked": !a.no_track, "sim_profile": a.sim_profile.to_string(), "vision": a.vision, "seed": a.seed, "noise_px": a.noise_px, "nodes": setup.nodes.len(), "k": 25, "dataset_checksum": format!("{:016x}", ds.checksum()), "model_checksum": format!("{:016x}", setup.learned.checksum()), "secs": t_all.elapsed().as_secs_f64()}));

    let results = json!(results);
    kspace_types::container::write_atomic(
        &a.out.join("results.json"),
        serde_json::to_string_pretty(&results)?.as_bytes(),
    )?;
    let report = crate::report::markdown(&results);
    kspace_types::container::write_atomic(&a.out.join("report.md"), report.as_bytes())?;
    println!("{report}");
    println!(
        "wrote {}/report.md and results.json in {:.1} s",
        a.out.display(),
        t_all.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The runs' options: the simulator profile of `a`, and the tracker on
/// the exact keypoints unless `--no-track` (filling from the roadmap's
/// nodes).
fn profiled(a: &ExperimentArgs, setup: &Setup) -> kspace_study::sim_run::SimRunOptions {
    kspace_study::sim_run::SimRunOptions {
        profile: a.sim_profile,
        track_exact: (!a.no_track).then(|| {
            (
                setup
                    .nodes
                    .iter()
                    .map(|n| n.image.clone())
                    .collect::<Vec<_>>()
                    .into(),
                metric_image::TrackerConfig::default(),
            )
        }),
        ..kspace_study::sim_run::SimRunOptions::default()
    }
}

/// A planned trial to servo again through the camera.
struct Replay {
    trial: usize,
    roadmap: usize,
    path: Vec<kspace_types::ImageState>,
    exact_success: bool,
}

/// The Table IV-V runs of the learned and image roadmaps again, through
/// the rendered camera, the detector and the tracker; each beside its run
/// on exact keypoints.
fn vision_runs(
    a: &ExperimentArgs,
    setup: &Setup,
    trials: &[(String, usize, usize)],
    replays: &[Replay],
    cfg: &ServoConfig,
    base: &kspace_study::sim_run::SimRunOptions,
) -> Result<Value> {
    if !(1..=16).contains(&a.workers) {
        bail!("--workers {} must lie in 1..=16", a.workers);
    }
    let n_kp = setup.nodes.first().map_or(0, |n| n.image.n_keypoints());
    // Fail early on a detector that does not fit.
    crate::devices::load_detector(&a.detector, n_kp, [640, 480])?;
    eprintln!(
        "vision: {} runs through the rendered camera and {} ({} at once)",
        replays.len(),
        a.detector.display(),
        a.workers
    );
    let states: Vec<kspace_types::ImageState> =
        setup.nodes.iter().map(|n| n.image.clone()).collect();
    let vision = kspace_study::sim_run::Vision {
        detector: a.detector.clone(),
        min_confidence: a.min_confidence,
        track_states: Some(states),
        tracker: metric_image::TrackerConfig::default(),
        render: hal_panda::render::RenderConfig {
            seed: a.seed,
            ..hal_panda::render::RenderConfig::default()
        },
    };
    // The rendered path tracks on its own; the exact path's tracker is
    // not needed here.
    let opts = kspace_study::sim_run::SimRunOptions {
        vision: Some(vision),
        track_exact: None,
        profile: base.profile,
        dry_run_secs: base.dry_run_secs,
        interrupt: base.interrupt.clone(),
        judge: None,
    };
    if a.workers > 1 {
        metric_learned::set_threads(1);
    }
    let t = Instant::now();
    let pb = crate::common::bar(replays.len() as u64, "vision runs");
    let next = std::sync::atomic::AtomicUsize::new(0);
    let outcomes: Vec<std::sync::Mutex<Option<Result<RunOutcome>>>> = replays
        .iter()
        .map(|_| std::sync::Mutex::new(None))
        .collect();
    std::thread::scope(|scope| {
        for _ in 0..a.workers.min(replays.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    let Some(r) = replays.get(k) else { break };
                    let (scene, s, _) = &trials[r.trial];
                    let run = load_scene(&a.scenes, scene).and_then(|(_, checker)| {
                        let opts = judged(&a.scenes, scene, &opts)?;
                        kspace_study::sim_run::simulate_with(
                            &setup.nodes[*s],
                            &r.path,
                            &checker,
                            Controller::Servo,
                            0.0,
                            a.seed + r.trial as u64,
                            cfg,
                            &opts,
                        )
                    });
                    if let Ok(mut slot) = outcomes[k].lock() {
                        *slot = Some(run);
                    }
                    pb.inc(1);
                }
            });
        }
    });
    pb.finish_and_clear();
    let mut runs = Vec::new();
    // [roadmap 1|2][group] = (exact successes, vision successes, trials)
    let mut counts = [[(0usize, 0usize, 0usize); 2]; 2];
    for (r, slot) in replays.iter().zip(outcomes) {
        let o = slot
            .into_inner()
            .ok()
            .flatten()
            .context("a vision run did not finish")??;
        let (scene, s, g) = &trials[r.trial];
        let group = usize::from(scene != "empty");
        let c = &mut counts[r.roadmap - 1][group];
        c.0 += usize::from(r.exact_success);
        c.1 += usize::from(o.success);
        c.2 += 1;
        runs.push(json!({
            "roadmap": NAMES[r.roadmap], "scene": scene, "start": s, "goal": g,
            "exact_success": r.exact_success, "vision_success": o.success,
            "failure": o.failure_reason(),
            "final_error_px": o.final_error_px, "waypoints_reached": o.waypoints_reached, "waypoints": o.waypoints,
            "seeing": o.seeing,
        }));
    }
    let mut table = BTreeMap::new();
    for (slot, name) in [(0usize, "learned"), (1, "image")] {
        let per: BTreeMap<&str, Value> = ["obstacle_free", "obstacles"]
            .iter()
            .zip(counts[slot])
            .map(|(g, (e, v, n))| {
                (
                    *g,
                    json!({"exact_successes": e, "vision_successes": v, "trials": n}),
                )
            })
            .collect();
        table.insert(name, json!(per));
    }
    Ok(json!({
        "detector": a.detector.display().to_string(),
        "min_confidence": a.min_confidence,
        "secs": t.elapsed().as_secs_f64(),
        "control": table,
        "runs": runs,
    }))
}

/// Servos the simulator from node `start` along a planned path; returns
/// the path's image states and the outcome.
#[allow(clippy::too_many_arguments)]
fn servo(
    setup: &Setup,
    start: usize,
    planned: &PathResult<Sample>,
    scene: &Scene,
    checker: &PolygonChecker,
    noise_px: f64,
    seed: u64,
    cfg: &ServoConfig,
    opts: &kspace_study::sim_run::SimRunOptions,
) -> Result<(Vec<kspace_types::ImageState>, RunOutcome)> {
    let path: Vec<_> = planned.states.iter().map(|s| s.image.clone()).collect();
    let judge = std::sync::Arc::new(kspace_study::sim_run::judge_of(scene)?);
    let opts = &kspace_study::sim_run::SimRunOptions {
        judge: Some(judge),
        ..opts.clone()
    };
    let outcome = simulate_with(
        &setup.nodes[start],
        &path,
        checker,
        Controller::Servo,
        noise_px,
        seed,
        cfg,
        opts,
    )?;
    Ok((path, outcome))
}

fn failed_run(reason: &str) -> RunOutcome {
    RunOutcome {
        success: false,
        failure: Some(reason.to_owned()),
        metrics: servo_adaptive::score::score(&servo_adaptive::RunLog::default(), 10.0),
        final_error_px: f64::NAN,
        waypoints_reached: 0,
        waypoints: 0,
        executed_joint_rad: 0.0,
        collided: false,
        min_clearance_m: f64::NAN,
        nearest: String::new(),
        hit_joint_limit: false,
        seeing: kspace_study::sim_run::SeeingError::default(),
        log: servo_adaptive::RunLog::default(),
        executed: vec![],
        true_joints_rad: vec![],
    }
}

/// Bin counts of the true joint displacement along every edge (each
/// undirected edge once), 30 bins over [0, 1.5) rad.
fn edge_histograms(setup: &Setup) -> Vec<(&'static str, Vec<usize>)> {
    NAMES
        .iter()
        .zip(&setup.roadmaps)
        .map(|(name, rm)| {
            let mut bins = vec![0usize; 30];
            for (a, b, _) in rm.edges().filter(|&(a, b, _)| rm.is_directed() || a < b) {
                let d = joint_dist(&setup.nodes[a], &setup.nodes[b]);
                if d.is_finite() {
                    bins[((d / 0.05) as usize).min(29)] += 1;
                }
            }
            (*name, bins)
        })
        .collect()
}

fn histogram_png(path: &Path, hist: &[(&str, Vec<usize>)]) -> Result<()> {
    let mut c = Canvas::new(640, 480)?;
    let colours = [(60, 160, 60), (200, 80, 40), (40, 60, 210)];
    let max = hist
        .iter()
        .flat_map(|(_, h)| {
            h.iter()
                .map(|&v| v as f64 / h.iter().sum::<usize>().max(1) as f64)
        })
        .fold(0.0, f64::max);
    for ((_, h), col) in hist.iter().zip(colours) {
        let total = h.iter().sum::<usize>().max(1) as f64;
        let pts: Vec<[f64; 2]> = h
            .iter()
            .enumerate()
            .flat_map(|(i, &v)| {
                let y = 440.0 - 380.0 * (v as f64 / total) / max.max(1e-9);
                [
                    [40.0 + 19.0 * i as f64, y],
                    [40.0 + 19.0 * (i + 1) as f64, y],
                ]
            })
            .collect();
        c.polyline(&pts, col, 2)?;
    }
    c.polyline(&[[40.0, 440.0], [610.0, 440.0]], (0, 0, 0), 1)?;
    c.label(
        "Fig. 5: joint displacement along roadmap edges (0 .. 1.5 rad), share of edges",
        0,
    )?;
    c.label("green: joint space   blue: learned   red: image space", 1)?;
    c.save(path)
}

fn scene_png(
    path: &Path,
    scene: &Scene,
    paths: &[(&str, Vec<kspace_types::ImageState>)],
    name: &str,
) -> Result<()> {
    let mut c = Canvas::new(scene.image_size[0], scene.image_size[1])?;
    c.scene(scene)?;
    let colours = [(200, 80, 40), (40, 60, 210)];
    for ((_, p), col) in paths.iter().zip(colours) {
        for s in p {
            c.chain(s, col, 1)?;
        }
        let tips: Vec<[f64; 2]> = p.iter().filter_map(|s| s.points().last()).collect();
        c.polyline(&tips, col, 2)?;
    }
    c.label(
        &format!(
            "{name}: {}",
            paths
                .iter()
                .map(|(n, p)| format!("{n} {} waypoints", p.len()))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        0,
    )?;
    c.label("blue: learned roadmap   red: image-space roadmap", 1)?;
    c.save(path)
}
