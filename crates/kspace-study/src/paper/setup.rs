//! The study's set-up, before the first plan: the worlds (scenes and
//! their judged bodies), the roadmaps and metrics, the drawn pairs and
//! trials.

use super::*;

pub(super) fn joint_dist(a: &Sample, b: &Sample) -> f64 {
    match (&a.joints_rad, &b.joints_rad) {
        (Some(x), Some(y)) => x.distance(y).unwrap_or(f64::NAN),
        _ => f64::NAN,
    }
}

/// A scene with its image-space checker and its 3-D judge.
pub(crate) struct World {
    pub(crate) name: String,
    /// The scene the planner sees: its own obstacles first, then the
    /// table's where it is drawn.
    pub(crate) scene: Scene,
    /// How many of `scene`'s obstacles are its own.
    pub(crate) own_obstacles: usize,
    pub(crate) checker: PolygonChecker,
    pub(crate) judge: Arc<Judge>,
}

impl World {
    pub(super) fn load(
        dir: &Path,
        name: &str,
        body_radii_px: &[f64],
        margin_px: Option<f64>,
        table: &[collision_polygon::Obstacle],
    ) -> Result<Self> {
        let path = dir.join(format!("{name}.json"));
        let mut scene = Scene::load(&path)?;
        if let Some(m) = margin_px {
            scene.safety_margin_px = m;
            for o in &mut scene.obstacles {
                o.margin_px = None;
            }
        }
        // The judge has the real table; the planner, the one drawn.
        let judge = Arc::new(judge_of(&scene)?);
        let own_obstacles = scene.obstacles.len();
        scene.obstacles.extend(table.iter().cloned());
        let checker = PolygonChecker::new(&scene, CheckMode::Swept)?
            .with_body_radii(body_radii_px.to_vec())?;
        Ok(Self {
            name: name.to_owned(),
            scene,
            own_obstacles,
            checker,
            judge,
        })
    }
}

/// The table as a user draws it into a scene of the default camera: the
/// image below the table top's edge in the arm's plane of motion, less a
/// notch of half-width `base_clearance_px` (plus 10 px) around the base,
/// which stands on it. Two rectangles named "table".
pub fn table_obstacles(base_clearance_px: f64) -> Vec<collision_polygon::Obstacle> {
    let camera = kspace_sim::panda::SimConfig::default().camera;
    let (Some(edge), Some(base)) = (
        camera.project(&nalgebra::Point3::new(0.25, 0.0, 0.0)),
        camera.project(&nalgebra::Point3::origin()),
    ) else {
        return Vec::new();
    };
    let (w, h) = (
        f64::from(camera.intrinsics().width),
        f64::from(camera.intrinsics().height),
    );
    let notch = base_clearance_px + 10.0;
    let (top, bottom) = (edge[1], h + 200.0);
    [(-200.0, base[0] - notch), (base[0] + notch, w + 200.0)]
        .into_iter()
        .filter(|(a, b)| b > a)
        .map(|(a, b)| collision_polygon::Obstacle {
            shape: collision_polygon::Shape::Rectangle {
                center: [(a + b) / 2.0, (top + bottom) / 2.0],
                size: [b - a, bottom - top],
                angle_deg: 0.0,
            },
            margin_px: None,
            name: Some("table".into()),
        })
        .collect()
}

/// The `kind` roadmap among those built.
pub(crate) fn roadmap_of(
    roadmaps: &[(MetricKind, Roadmap<Sample>)],
    kind: MetricKind,
) -> &Roadmap<Sample> {
    roadmaps
        .iter()
        .find(|(k, _)| *k == kind)
        .map(|(_, rm)| rm)
        .expect("every roadmap kind is built")
}

/// The metric a `kind` roadmap is weighted and searched with.
pub(crate) fn metric_of(kind: MetricKind, learned: &LearnedMetric) -> &dyn Metric<Sample> {
    match kind {
        MetricKind::Joint => &JointMetric,
        MetricKind::Learned => learned,
        MetricKind::Image => &ImageMetric,
    }
}

pub(super) struct Setup<'a> {
    pub(super) nodes: &'a [Sample],
    pub(super) roadmaps: &'a [(MetricKind, Roadmap<Sample>)],
    pub(super) learned: &'a LearnedMetric,
}

impl Setup<'_> {
    pub(super) fn plan(
        &self,
        kind: MetricKind,
        start: usize,
        goal: usize,
        checker: &PolygonChecker,
    ) -> Result<(std::result::Result<PathResult<Sample>, RunFailure>, f64)> {
        let rm = roadmap_of(self.roadmaps, kind);
        let metric = metric_of(kind, self.learned);
        let t = Instant::now();
        let r = rm.query(
            &Endpoint::Node(start),
            &Endpoint::Node(goal),
            metric,
            checker,
            &mut rm.edge_cache(),
        );
        let secs = t.elapsed().as_secs_f64();
        // No path is an outcome; any other planner error (a broken model)
        // is the study's failure, not a trial's.
        let r = match r {
            Ok(p) => Ok(p),
            Err(e) => Err(
                RunFailure::of_planner(e).map_err(|source| StudyError::Planning {
                    what: format!(
                        "planning on the {} roadmap from node {start} to node {goal}",
                        kind.name()
                    ),
                    source,
                })?,
            ),
        };
        Ok((r, secs))
    }

    /// Draws a start/goal pair for `world`: both clear of the inflated
    /// obstacles in the image and of the bodies and table in 3-D, at least
    /// 1 rad apart; when `blocked`, the straight joint-space motion
    /// between them hits a body.
    pub(super) fn pick(
        &self,
        world: &World,
        blocked: bool,
        rng: &mut ChaCha8Rng,
        start_ok: &dyn Fn(&Sample) -> bool,
    ) -> Result<(usize, usize)> {
        let nodes = self.nodes;
        for _ in 0..200_000 {
            let (s, g) = (
                rng.random_range(0..nodes.len()),
                rng.random_range(0..nodes.len()),
            );
            if s == g
                || !start_ok(&nodes[s])
                || world.checker.state_hits(&nodes[s].image, 0.0)
                || world.checker.state_hits(&nodes[g].image, 0.0)
            {
                continue;
            }
            let (Some(qs), Some(qg)) = (&nodes[s].joints_rad, &nodes[g].joints_rad) else {
                return Err(StudyError::Input(
                    "the study needs a dataset with recorded joint angles".into(),
                ));
            };
            if qs.distance(qg).unwrap_or(0.0) < 1.0 {
                continue;
            }
            let (a, b) = (full_q(qs.as_slice()), full_q(qg.as_slice()));
            if world.judge.clearance(&a).distance_m <= 0.0
                || world.judge.clearance(&b).distance_m <= 0.0
            {
                continue;
            }
            if blocked {
                let line: Vec<[f64; 7]> = (0..=40)
                    .map(|k| {
                        let t = f64::from(k) / 40.0;
                        std::array::from_fn(|j| a[j] + t * (b[j] - a[j]))
                    })
                    .collect();
                if world.judge.sweep(&line, None).contact.is_none() {
                    continue;
                }
            }
            return Ok((s, g));
        }
        Err(StudyError::Config(format!(
            "found no suitable start/goal pair in scene {:?} in 200000 draws",
            world.name
        )))
    }
}

/// One trial to plan and servo.
pub(crate) struct Trial {
    pub(crate) seed: u64,
    pub(crate) group: Group,
    pub(crate) world: usize,
    pub(crate) start: usize,
    pub(crate) goal: usize,
}

/// A run to make: a trial's method, its path (APF: the goal alone).
pub(super) struct Job {
    /// Index of its record.
    pub(super) trial: usize,
    /// Index of its scene.
    pub(super) world: usize,
    pub(super) path: Vec<ImageState>,
    pub(super) seed: u64,
}

/// The study's inputs made ready: roadmaps, scenes, pairs and trials.
pub(crate) struct Prepared {
    pub(crate) learned: LearnedMetric,
    pub(crate) nodes: Vec<Sample>,
    pub(crate) roadmaps: Vec<(MetricKind, Roadmap<Sample>)>,
    pub(crate) build_secs: BTreeMap<MetricKind, f64>,
    pub(crate) learned_exact: Option<ExactLearned>,
    pub(crate) body_radii_px: Vec<f64>,
    pub(crate) worlds: Vec<World>,
    pub(crate) table2_pairs: Vec<(usize, usize)>,
    pub(crate) trials: Vec<Trial>,
    pub(crate) skipped: Vec<Skipped>,
}

/// Builds the study's roadmaps and scenes and draws its pairs and trials:
/// everything before the first plan.
#[tracing::instrument(name = "study_prepare", level = "info", skip_all)]
pub(crate) fn prepare(
    cfg: &StudyConfig,
    inputs: &Inputs,
    progress: &dyn Progress,
) -> Result<Prepared> {
    let ds = &inputs.dataset;
    let learned = LearnedMetric::load(&inputs.model, ds.meta().n_keypoints)?;
    let nodes = ds.node_samples();
    if nodes.iter().any(|n| n.joints_rad.is_none()) {
        return Err(StudyError::Input(
            "the study needs a dataset with recorded joint angles (the joint-space roadmap and the judge's set-up)".into(),
        ));
    }
    cfg.servo
        .validate(nodes.first().map_or(0, |n| n.image.n_keypoints()))?;
    progress.stage("building the joint, learned and image roadmaps", 3);
    let mut roadmaps = Vec::new();
    let mut build_secs = BTreeMap::new();
    for kind in MetricKind::ALL {
        let (rm, secs) = build(ds, kind, &learned, cfg.k, cfg.learned_image_neighbours)?;
        roadmaps.push((kind, rm));
        build_secs.insert(kind, secs);
        progress.step();
    }
    let learned_exact = if cfg.exact_learned {
        Some(exact_learned(&learned, &nodes, cfg.k, progress)?)
    } else {
        None
    };
    let body_radii_px = body_radii(&cfg.body, &nodes, progress)?;
    let worlds = worlds(cfg, inputs, &body_radii_px)?;
    let setup = Setup {
        nodes: &nodes,
        roadmaps: &roadmaps,
        learned: &learned,
    };
    let Drawn {
        table2_pairs,
        trials,
        skipped,
    } = draw(cfg, &setup, &worlds)?;

    Ok(Prepared {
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
    })
}

/// Times the exact learned k-nearest (all pairs) and measures the fast
/// search's recall against it, for Table I.
fn exact_learned(
    learned: &LearnedMetric,
    nodes: &[Sample],
    k: usize,
    progress: &dyn Progress,
) -> Result<ExactLearned> {
    progress.stage("timing the exact learned k-nearest (all pairs)", 1);
    let t = Instant::now();
    let exact = LearnedExactKnn(learned).k_nearest(nodes, k)?;
    let knn_secs = t.elapsed().as_secs_f64();
    let fast = LearnedFastKnn::new(learned).k_nearest(nodes, k)?;
    let hits: usize = exact
        .iter()
        .zip(&fast)
        .map(|(e, f)| e.iter().filter(|p| f.iter().any(|q| q.0 == p.0)).count())
        .sum();
    progress.step();
    Ok(ExactLearned {
        knn_secs,
        fast_recall: hits as f64 / (k * nodes.len()) as f64,
    })
}

/// The arm's radius around each chain segment, pixels: none for a thin
/// arm, as given, or measured from pictures of the nodes.
fn body_radii(body: &BodyWidth, nodes: &[Sample], progress: &dyn Progress) -> Result<Vec<f64>> {
    Ok(match body {
        BodyWidth::Thin => Vec::new(),
        BodyWidth::Given(r) => r.clone(),
        BodyWidth::Measured(frames) => {
            progress.stage("measuring the arm's width from pictures of the nodes", 1);
            let r = crate::body::measure_body_radii(nodes, *frames)?;
            progress.step();
            r
        }
    })
}

/// The study's scenes, each with its judged bodies and the table: the
/// empty one first, then the single-obstacle, the multi-obstacle scenes
/// and the shelf.
fn worlds(cfg: &StudyConfig, inputs: &Inputs, body_radii_px: &[f64]) -> Result<Vec<World>> {
    let table = if cfg.table_in_scenes {
        table_obstacles(
            body_radii_px.first().copied().unwrap_or(0.0) + cfg.margin_px.unwrap_or(0.0),
        )
    } else {
        Vec::new()
    };
    std::iter::once(&"empty")
        .chain(SINGLES.iter().chain(&MULTIS).chain(&["shelf"]))
        .map(|name| World::load(&inputs.scenes, name, body_radii_px, cfg.margin_px, &table))
        .collect()
}

/// The centres of a world's own obstacles (not the table drawn into it):
/// a disc's centre, a polygon's mean corner.
fn obstacle_centres(world: &World) -> Vec<[f64; 2]> {
    world.scene.obstacles[..world.own_obstacles]
        .iter()
        .map(|o| match &o.shape {
            collision_polygon::Shape::Circle { center, .. } => *center,
            shape => {
                let corners = shape.outline().unwrap_or_default();
                let n = corners.len().max(1) as f64;
                corners
                    .iter()
                    .fold([0.0, 0.0], |c, p| [c[0] + p[0] / n, c[1] + p[1] / n])
            }
        })
        .collect()
}

/// Whether `p` lies between two of `centres` ([`MultiStarts::BetweenObstacles`]):
/// it projects onto the middle three fifths of the segment joining them, at
/// most a third of the segment's length off it.
pub(crate) fn between(p: [f64; 2], centres: &[[f64; 2]]) -> bool {
    centres.iter().enumerate().any(|(i, a)| {
        centres[i + 1..].iter().any(|b| {
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len2 = dx * dx + dy * dy;
            if len2 <= 0.0 {
                return false;
            }
            let t = ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2;
            let off = ((p[0] - a[0]) * dy - (p[1] - a[1]) * dx).abs() / len2.sqrt();
            (0.2..=0.8).contains(&t) && off <= len2.sqrt() / 3.0
        })
    })
}

/// What [`draw`] drew.
struct Drawn {
    table2_pairs: Vec<(usize, usize)>,
    trials: Vec<Trial>,
    skipped: Vec<Skipped>,
}

/// Table II's pairs and the trials, seed by seed (a trial that cannot be
/// drawn is recorded as skipped, with the reason).
fn draw(cfg: &StudyConfig, setup: &Setup<'_>, worlds: &[World]) -> Result<Drawn> {
    let world_of = |name: &str| worlds.iter().position(|w| w.name == name).unwrap_or(0);
    let shelf = world_of("shelf");
    // Shelf trials start with the tool reaching into the shelf (the tip
    // right of the front edge).
    let front_px = worlds[shelf]
        .scene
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
    let mut table2_pairs = Vec::new();
    let mut trials = Vec::new();
    let mut skipped = Vec::new();
    for &seed in &cfg.seeds {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for _ in 0..cfg.table2_pairs {
            table2_pairs.push(setup.pick(&worlds[0], false, &mut rng, &|_| true)?);
        }
        let mut add =
            |group: Group, world: usize, rng: &mut ChaCha8Rng, ok: &dyn Fn(&Sample) -> bool| {
                match setup.pick(&worlds[world], group != Group::ObstacleFree, rng, ok) {
                    Ok((start, goal)) => trials.push(Trial {
                        seed,
                        group,
                        world,
                        start,
                        goal,
                    }),
                    Err(e) => skipped.push(Skipped {
                        seed,
                        group,
                        scene: worlds[world].name.clone(),
                        methods: group.methods().len(),
                        reason: e.to_string(),
                    }),
                }
                Ok::<(), StudyError>(())
            };
        for _ in 0..cfg.free_trials {
            add(Group::ObstacleFree, 0, &mut rng, &|_| true)?;
        }
        for k in 0..cfg.obstacle_trials {
            add(
                Group::Obstacles,
                world_of(SINGLES[k % 3]),
                &mut rng,
                &|_| true,
            )?;
        }
        for name in MULTIS {
            let world = world_of(name);
            match cfg.multi_starts {
                MultiStarts::Anywhere => add(Group::Multi, world, &mut rng, &|_| true)?,
                MultiStarts::BetweenObstacles => {
                    let centres = obstacle_centres(&worlds[world]);
                    add(Group::Multi, world, &mut rng, &|n: &Sample| {
                        n.image
                            .points()
                            .last()
                            .is_some_and(|tip| between(tip, &centres))
                    })?;
                }
            }
        }
        add(Group::Shelf, shelf, &mut rng, &in_shelf)?;
    }
    Ok(Drawn {
        table2_pairs,
        trials,
        skipped,
    })
}

#[cfg(test)]
mod between_tests {
    use super::between;

    /// Between two centres means near the middle of the segment joining
    /// them: not beyond either end, not far to its side, not with one
    /// obstacle alone.
    #[test]
    fn a_point_is_between_two_centres_near_the_middle_of_their_segment() {
        let c = [[100.0, 100.0], [300.0, 100.0]];
        assert!(between([200.0, 100.0], &c));
        assert!(between([150.0, 160.0], &c));
        assert!(!between([120.0, 100.0], &c), "near an end");
        assert!(!between([200.0, 180.0], &c), "too far off the segment");
        assert!(!between([400.0, 100.0], &c), "beyond an end");
        assert!(!between([200.0, 100.0], &c[..1]), "one obstacle");
        let three = [[100.0, 100.0], [300.0, 100.0], [200.0, 400.0]];
        assert!(
            between([250.0, 250.0], &three),
            "between the second and third"
        );
    }
}
