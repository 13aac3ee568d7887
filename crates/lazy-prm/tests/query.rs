//! Lazy queries against the eager baseline, endpoints, failure reasons,
//! persistence.

use collision_polygon::{CheckMode, Obstacle, PolygonChecker, Scene, Shape};
use kspace_types::{ImageState, JointVector, Metric, MetricError, Sample};
use lazy_prm::{BuildConfig, Endpoint, JoinSide, NoPathReason, PathStep, PrmError, Roadmap};
use metric_image::{ExactKnn, ImageExactKnn, ImageMetric};
use proptest::prelude::*;

/// The reason a query found no path; `None` for any other error.
fn no_path_reason(err: &PrmError) -> Option<NoPathReason> {
    match err {
        PrmError::NoPath { reason, .. } => Some(*reason),
        _ => None,
    }
}

/// A planar 2-link arm seen from above: base at (320, 400), links 150 px.
fn arm(q: [f64; 2]) -> Sample {
    let base = [320.0, 400.0];
    let elbow = [base[0] + 150.0 * q[0].cos(), base[1] - 150.0 * q[0].sin()];
    let tip = [
        elbow[0] + 120.0 * (q[0] + q[1]).cos(),
        elbow[1] - 120.0 * (q[0] + q[1]).sin(),
    ];
    Sample {
        image: ImageState::new(&[base, elbow, tip]).expect("finite"),
        joints_rad: Some(JointVector::new(q.to_vec()).expect("finite")),
    }
}

fn grid_nodes(n: usize) -> Vec<Sample> {
    let mut nodes = Vec::new();
    for i in 0..n {
        for j in 0..n {
            let q0 = 0.2 + 2.7 * i as f64 / (n - 1) as f64;
            let q1 = -1.5 + 3.0 * j as f64 / (n - 1) as f64;
            nodes.push(arm([q0, q1]));
        }
    }
    nodes
}

fn image_roadmap(nodes: Vec<Sample>, k: usize) -> Roadmap<Sample> {
    Roadmap::build(
        nodes,
        &ImageMetric,
        &ImageExactKnn,
        BuildConfig {
            k,
            bidirectional: true,
            ..BuildConfig::default()
        },
    )
    .expect("builds")
}

fn circles(centres: &[[f64; 2]], radius: f64, margin: f64) -> PolygonChecker {
    let scene = Scene {
        image_size: [640, 480],
        safety_margin_px: margin,
        obstacles: centres
            .iter()
            .map(|&center| Obstacle {
                shape: Shape::Circle { center, radius },
                margin_px: None,
                name: None,
            })
            .collect(),
    };
    PolygonChecker::new(&scene, CheckMode::Swept).expect("valid")
}

/// An asymmetric metric: image distance, with moves that raise the tip
/// (smaller y) costing 50 % more.
struct Uphill;

impl Metric<Sample> for Uphill {
    fn name(&self) -> &str {
        "uphill"
    }
    fn is_symmetric(&self) -> bool {
        false
    }
    fn is_true_metric(&self) -> bool {
        false
    }
    fn image_lower_bound(&self) -> Option<f64> {
        Some(1.0) // never below the image distance
    }
    fn distance(&self, from: &Sample, to: &Sample) -> Result<f64, MetricError> {
        let d = ImageMetric.distance(from, to)?;
        let up = from.image.point(2)[1] > to.image.point(2)[1];
        Ok(if up { 1.5 * d } else { d })
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn lazy_cost_equals_eager_dijkstra(
        obstacles in prop::collection::vec((100.0f64..540.0, 60.0f64..380.0), 0..7),
        radius in 5.0f64..40.0,
        start in 0usize..100,
        goal in 0usize..100,
        start_q in prop::option::of((0.2f64..2.9, -1.5f64..1.5)),
        goal_q in prop::option::of((0.2f64..2.9, -1.5f64..1.5)),
        landmarks in prop::sample::select(vec![0usize, 1, 3, 8]),
        directed in any::<bool>(),
        // Every repair dropped for a search from scratch, the default,
        // every repair kept.
        repair_factor in prop::sample::select(vec![0usize, 1, usize::MAX]),
    ) {
        let nodes = grid_nodes(10);
        let cfg = BuildConfig { k: 8, bidirectional: true, landmarks, image_neighbours: 0 };
        let mut rm = if directed {
            Roadmap::build(nodes, &Uphill, &ExactKnn(Uphill), cfg).expect("builds")
        } else {
            Roadmap::build(nodes, &ImageMetric, &ImageExactKnn, cfg).expect("builds")
        };
        rm.set_repair_factor(repair_factor);
        prop_assert_eq!(rm.n_landmarks(), landmarks);
        let metric: &dyn Metric<Sample> = if directed { &Uphill } else { &ImageMetric };
        let centres: Vec<[f64; 2]> = obstacles.iter().map(|&(x, y)| [x, y]).collect();
        let checker = circles(&centres, radius, 10.0);
        let endpoint = |node: usize, q: Option<(f64, f64)>| match q {
            Some((a, b)) => Endpoint::State(arm([a, b])),
            None => Endpoint::Node(node),
        };
        let (s, g) = (endpoint(start, start_q), endpoint(goal, goal_q));
        let lazy = rm.query(&s, &g, metric, &checker, &mut rm.edge_cache());
        let eager = rm.query_eager(&s, &g, metric, &checker, &mut rm.edge_cache());
        match (lazy, eager) {
            (Ok(l), Ok(e)) => {
                prop_assert!((l.cost - e.cost).abs() < 1e-6, "lazy {} vs eager {}", l.cost, e.cost);
                prop_assert!(l.edges_checked <= e.edges_checked);
                for w in l.states.windows(2) {
                    prop_assert!(checker.edge_clear(&w[0].image, &w[1].image).expect("same length"));
                }
                let sum: f64 = l.states.windows(2).map(|w| metric.distance(&w[0], &w[1]).expect("finite")).sum();
                prop_assert!((sum - l.cost).abs() < 1e-6, "cost {} but edges sum to {}", l.cost, sum);
                // The searches number nodes in their own order: the path
                // names each node by its id, with that node's state.
                if let Endpoint::Node(i) = s {
                    prop_assert_eq!(l.steps[0], PathStep::Node(i));
                }
                if let Endpoint::Node(i) = g {
                    prop_assert_eq!(l.steps[l.steps.len() - 1], PathStep::Node(i));
                }
                for (step, state) in l.steps.iter().zip(&l.states) {
                    if let PathStep::Node(i) = step {
                        prop_assert_eq!(state, &rm.nodes()[*i]);
                    }
                }
            }
            (Err(PrmError::NoPath { reason: a, .. }), Err(PrmError::NoPath { reason: b, .. })) => prop_assert_eq!(a, b),
            (l, e) => prop_assert!(false, "lazy {:?} but eager {:?}", l.map(|p| p.cost), e.map(|p| p.cost)),
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    /// A state's join goes through a k-d tree for a metric with an image
    /// lower bound, and through the image-space nearest with insertion
    /// candidates: either way the k nodes a scan of every node selects,
    /// ties (duplicate nodes, a state equal to a node) included.
    #[test]
    fn state_joins_select_what_a_scan_of_every_node_selects(
        q in (0.2f64..2.9, -1.5f64..1.5),
        on_node in prop::option::of(0usize..144),
        k in 1usize..40,
        directed in any::<bool>(),
        goal_side in any::<bool>(),
        candidates in prop::option::of(1usize..200),
    ) {
        let mut nodes = grid_nodes(12);
        nodes.extend(nodes[..30].to_vec());
        let state = on_node.map_or_else(|| arm([q.0, q.1]), |i| nodes[i].clone());
        let cfg = BuildConfig { k, bidirectional: true, landmarks: 0, image_neighbours: 0 };
        let mut rm = if directed {
            Roadmap::build(nodes.clone(), &Uphill, &ExactKnn(Uphill), cfg).expect("builds")
        } else {
            Roadmap::build(nodes.clone(), &ImageMetric, &ImageExactKnn, cfg).expect("builds")
        };
        rm.set_insertion_candidates(candidates);
        let metric: &dyn Metric<Sample> = if directed { &Uphill } else { &ImageMetric };
        let side = if goal_side { JoinSide::Goal } else { JoinSide::Start };
        let distance = |n: &Sample| match side {
            JoinSide::Start => metric.distance(&state, n),
            JoinSide::Goal => metric.distance(n, &state),
        };
        // The scan: every node, or the `m` nearest in image space.
        let mut pool: Vec<usize> = (0..nodes.len()).collect();
        if let Some(m) = candidates.filter(|&m| m < nodes.len()) {
            let a = state.image.as_flat();
            pool.sort_by(|&i, &j| {
                let d = |v: usize| kspace_types::squared_distance(a, nodes[v].image.as_flat());
                d(i).total_cmp(&d(j)).then(i.cmp(&j))
            });
            pool.truncate(m);
        }
        let scan = kspace_types::select_k_smallest(
            pool.iter().map(|&i| (i, distance(&nodes[i]).expect("same count"))).collect(),
            k,
        );
        prop_assert_eq!(rm.state_neighbours(&state, metric, side).expect("joins"), scan);
    }
}

#[test]
fn arbitrary_start_and_goal_states_connect_to_their_neighbours() {
    let rm = image_roadmap(grid_nodes(12), 10);
    let start = arm([0.33, 0.05]);
    let goal = arm([2.61, -0.7]);
    let checker = circles(&[], 1.0, 0.0);
    let path = rm
        .query(
            &Endpoint::State(start.clone()),
            &Endpoint::State(goal.clone()),
            &ImageMetric,
            &checker,
            &mut rm.edge_cache(),
        )
        .expect("path");
    assert_eq!(path.steps.first(), Some(&PathStep::Start));
    assert_eq!(path.steps.last(), Some(&PathStep::Goal));
    assert_eq!(path.states[0], start);
    assert!(path.steps.len() > 3);
    // The cost is the sum of metric distances along the path.
    let sum: f64 = path
        .states
        .windows(2)
        .map(|w| ImageMetric.distance(&w[0], &w[1]).expect("ok"))
        .sum();
    assert!((sum - path.cost).abs() < 1e-9);
}

#[test]
fn an_obstacle_reroutes_and_the_cache_saves_checks() {
    // Flexing the elbow from one end to the other at the smallest shoulder
    // angle; an obstacle on the way forces the shoulder to move too.
    let rm = image_roadmap(grid_nodes(16), 10);
    let (s, g) = (0, 15);
    let free = rm
        .query(
            &Endpoint::Node(s),
            &Endpoint::Node(g),
            &ImageMetric,
            &circles(&[], 1.0, 0.0),
            &mut rm.edge_cache(),
        )
        .expect("path");
    // Put an obstacle on the middle of the free path's tip trajectory.
    let mid = free.states[free.states.len() / 2].image.point(2);
    let checker = circles(&[mid], 5.0, 3.0);
    let mut cache = rm.edge_cache();
    let first = rm
        .query(
            &Endpoint::Node(s),
            &Endpoint::Node(g),
            &ImageMetric,
            &checker,
            &mut cache,
        )
        .expect("detour");
    assert!(first.cost > free.cost);
    assert!(first.edges_invalidated > 0);
    // What the cache lists as checked is what the checker says, the
    // detour's edges are among the free ones, and the blocked ones are there.
    let checked = rm.checked_edges(&cache).expect("this roadmap's cache");
    let nodes = rm.nodes();
    for &(a, b, collides) in &checked {
        let free =
            kspace_types::EdgeChecker::edge_free(&checker, &nodes[a], &nodes[b]).expect("checks");
        assert_eq!(collides, !free, "edge {a} -> {b}");
    }
    // The check is symmetric: each checked edge's reverse got its verdict.
    for &(a, b, collides) in &checked {
        assert!(
            checked.contains(&(b, a, collides)),
            "edge {a} -> {b} checked, its reverse not"
        );
    }
    let blocked = checked.iter().filter(|e| e.2).count();
    assert!(blocked >= first.edges_invalidated, "{blocked} listed");
    let on_path: Vec<usize> = first
        .steps
        .iter()
        .filter_map(|s| match s {
            PathStep::Node(n) => Some(*n),
            _ => None,
        })
        .collect();
    for w in on_path.windows(2) {
        assert!(
            checked.contains(&(w[0], w[1], false)),
            "path edge {} -> {} was checked free",
            w[0],
            w[1]
        );
    }
    let other = image_roadmap(grid_nodes(4), 3);
    assert!(other.checked_edges(&cache).is_err());
    let again = rm
        .query(
            &Endpoint::Node(s),
            &Endpoint::Node(g),
            &ImageMetric,
            &checker,
            &mut cache,
        )
        .expect("detour");
    assert_eq!(again.cost, first.cost);
    assert_eq!(again.edges_checked, 0, "every edge of the path was cached");
}

/// The tip's position halfway along the obstacle-free path from `s` to
/// `g`: an obstacle there forces a detour.
fn free_path_middle(rm: &Roadmap<Sample>, s: &Endpoint<Sample>, g: &Endpoint<Sample>) -> [f64; 2] {
    let free = rm
        .query(
            s,
            g,
            &ImageMetric,
            &circles(&[], 1.0, 0.0),
            &mut rm.edge_cache(),
        )
        .expect("path");
    free.states[free.states.len() / 2].image.point(2)
}

/// A repair that would cost more than the budget is dropped for a search
/// from scratch, with the same answer: every repair dropped (factor 0),
/// the default, and every repair kept, against the eager search.
#[test]
fn a_costly_repair_starts_again_with_the_same_answer() {
    let mut rm = image_roadmap(grid_nodes(16), 10);
    let (s, g) = (Endpoint::Node(0), Endpoint::Node(15));
    let mid = free_path_middle(&rm, &s, &g);
    let checker = circles(&[mid], 5.0, 3.0);
    let eager = rm
        .query_eager(&s, &g, &ImageMetric, &checker, &mut rm.edge_cache())
        .expect("detour");
    for factor in [0, 1, usize::MAX] {
        rm.set_repair_factor(factor);
        let lazy = rm
            .query(&s, &g, &ImageMetric, &checker, &mut rm.edge_cache())
            .expect("detour");
        assert!(
            (lazy.cost - eager.cost).abs() < 1e-9,
            "factor {factor}: {} against {}",
            lazy.cost,
            eager.cost
        );
        assert!(lazy.edges_invalidated > 0, "factor {factor}: no repair");
        // Searches: the first, then a repair after each round of failed
        // edges, and a search from scratch after each repair dropped.
        if factor == 0 {
            assert!(lazy.restarts > 0);
            assert_eq!(lazy.searches, 1 + 2 * lazy.restarts, "factor 0");
        } else {
            assert_eq!(lazy.restarts, 0, "factor {factor}: small repairs are kept");
        }
    }
}

/// A cleared cache answers as a new one: nothing remembered from the scene
/// before, whether it kept a list of what it checked (a lazy query) or
/// checked more than it lists (the eager query checks every edge).
#[test]
fn a_cleared_cache_is_a_new_one() {
    let rm = image_roadmap(grid_nodes(16), 10);
    let (s, g) = (Endpoint::Node(0), Endpoint::Node(15));
    let mid = free_path_middle(&rm, &s, &g);
    let scenes = [
        circles(&[mid], 5.0, 3.0),
        circles(&[[mid[0] + 40.0, mid[1]]], 20.0, 3.0),
    ];
    for eager in [false, true] {
        let mut reused = rm.edge_cache();
        for checker in scenes.iter().chain(&scenes) {
            reused.clear();
            assert_eq!(
                (
                    reused.n_valid(),
                    reused.n_invalid(),
                    reused.n_invalid_nodes()
                ),
                (0, 0, 0)
            );
            let query = |cache: &mut lazy_prm::EdgeCache| {
                if eager {
                    rm.query_eager(&s, &g, &ImageMetric, checker, cache)
                } else {
                    rm.query(&s, &g, &ImageMetric, checker, cache)
                }
                .expect("detour")
            };
            let mut fresh = rm.edge_cache();
            let (a, b) = (query(&mut reused), query(&mut fresh));
            assert_eq!(a, b, "eager {eager}");
            assert!(a.edges_checked > 0);
            assert_eq!(
                rm.checked_edges(&reused).expect("this roadmap's"),
                rm.checked_edges(&fresh).expect("this roadmap's")
            );
            assert_eq!(reused.n_invalid_nodes(), fresh.n_invalid_nodes());
        }
    }
}

#[test]
fn no_path_reasons_are_told_apart() {
    let rm = image_roadmap(grid_nodes(8), 6);
    let cache = || rm.edge_cache();
    // Start in collision.
    let start_tip = rm.nodes()[0].image.point(2);
    let err = rm
        .query(
            &Endpoint::Node(0),
            &Endpoint::Node(63),
            &ImageMetric,
            &circles(&[start_tip], 5.0, 5.0),
            &mut cache(),
        )
        .expect_err("must fail");
    assert_eq!(
        no_path_reason(&err),
        Some(NoPathReason::StartInCollision),
        "{err}"
    );
    let goal_tip = rm.nodes()[63].image.point(2);
    let err = rm
        .query(
            &Endpoint::Node(0),
            &Endpoint::Node(63),
            &ImageMetric,
            &circles(&[goal_tip], 5.0, 5.0),
            &mut cache(),
        )
        .expect_err("must fail");
    assert_eq!(
        no_path_reason(&err),
        Some(NoPathReason::GoalInCollision),
        "{err}"
    );
    // A disc around the elbow's circle blocks every route from the start
    // (the tip must cross it), without touching start or goal: the
    // smallest such radius, so the reason can only be Blocked.
    use kspace_types::EdgeChecker;
    let (start, goal) = (&rm.nodes()[0], &rm.nodes()[63]);
    let centre = [
        320.0 + 150.0 * 1.55f64.cos(),
        400.0 - 150.0 * 1.55f64.sin() - 100.0,
    ];
    let blocking = (4..40)
        .map(|step| circles(&[centre], 5.0 * f64::from(step), 0.0))
        .take_while(|c| c.state_free(start).expect("checks") && c.state_free(goal).expect("checks"))
        .find(|c| {
            rm.query(
                &Endpoint::Node(0),
                &Endpoint::Node(63),
                &ImageMetric,
                c,
                &mut cache(),
            )
            .is_err()
        })
        .expect("a radius that leaves start and goal free blocks every route");
    let err = rm
        .query(
            &Endpoint::Node(0),
            &Endpoint::Node(63),
            &ImageMetric,
            &blocking,
            &mut cache(),
        )
        .expect_err("must fail");
    assert_eq!(no_path_reason(&err), Some(NoPathReason::Blocked), "{err}");
    // Two far clusters with k = 2 are disconnected.
    let mut nodes: Vec<Sample> = (0..5).map(|i| arm([0.3 + 0.01 * i as f64, 0.0])).collect();
    nodes.extend((0..5).map(|i| arm([2.5 + 0.01 * i as f64, 0.0])));
    let rm2 = image_roadmap(nodes, 2);
    let err = rm2
        .query(
            &Endpoint::Node(0),
            &Endpoint::Node(9),
            &ImageMetric,
            &circles(&[], 1.0, 0.0),
            &mut rm2.edge_cache(),
        )
        .expect_err("must fail");
    assert_eq!(
        no_path_reason(&err),
        Some(NoPathReason::Disconnected),
        "{err}"
    );
}

#[test]
fn bad_endpoints_are_errors() {
    let rm = image_roadmap(grid_nodes(5), 4);
    let checker = circles(&[], 1.0, 0.0);
    let err = rm
        .query(
            &Endpoint::Node(0),
            &Endpoint::Node(99),
            &ImageMetric,
            &checker,
            &mut rm.edge_cache(),
        )
        .expect_err("must fail");
    assert!(err.to_string().contains("node 99 does not exist"), "{err}");
    let two = Sample::from(ImageState::new(&[[0.0, 0.0], [1.0, 1.0]]).expect("valid"));
    let err = rm
        .query(
            &Endpoint::State(two),
            &Endpoint::Node(1),
            &ImageMetric,
            &checker,
            &mut rm.edge_cache(),
        )
        .expect_err("must fail");
    assert!(
        matches!(
            err,
            PrmError::KeypointCountMismatch {
                expected: 3,
                found: 2
            }
        ),
        "{err}"
    );
    let other = image_roadmap(grid_nodes(4), 3);
    assert!(
        rm.query(
            &Endpoint::Node(0),
            &Endpoint::Node(1),
            &ImageMetric,
            &checker,
            &mut other.edge_cache()
        )
        .is_err()
    );
}

#[test]
fn directed_roadmaps_have_asymmetric_weights() {
    let rm = Roadmap::build(
        grid_nodes(6),
        &Uphill,
        &ExactKnn(Uphill),
        BuildConfig::default(),
    )
    .expect("builds");
    assert!(rm.is_directed());
    let mut asym = 0;
    for (a, b, w) in rm.edges() {
        let back = rm.out_edges(b).find(|&(t, _)| t == a).map(|(_, w)| w);
        if let Some(back) = back {
            asym += usize::from((back - w).abs() > 1e-9);
        }
    }
    assert!(asym > 0);
    let image = image_roadmap(grid_nodes(6), 5);
    assert!(!image.is_directed());
    assert_eq!(image.n_directed_edges() % 2, 0);
}

/// A loaded roadmap, warmed up, answers its first query as a built one
/// does: the same path, the same checks (nothing of the warm-up's
/// obstacle-free query stays behind), on roadmaps joined or in pieces.
#[test]
fn a_warmed_up_loaded_roadmap_answers_as_a_built_one() {
    let dir = tempfile::tempdir().expect("tempdir");
    let checker = circles(&[[380.0, 250.0]], 30.0, 10.0);
    for (nodes, k) in [(grid_nodes(8), 6), (grid_nodes(8), 1)] {
        let built = image_roadmap(nodes, k);
        let path = dir.path().join(format!("rm{k}.kspr"));
        built.save(&path).expect("saves");
        let loaded: Roadmap<Sample> = Roadmap::load(&path).expect("loads");
        loaded.warm_up(&ImageMetric).expect("warms up");
        loaded.warm_up(&ImageMetric).expect("twice is as once");
        let (s, g) = (Endpoint::Node(3), Endpoint::State(arm([2.5, 1.0])));
        let want = built.query(&s, &g, &ImageMetric, &checker, &mut built.edge_cache());
        let got = loaded.query(&s, &g, &ImageMetric, &checker, &mut loaded.edge_cache());
        match (want, got) {
            (Ok(w), Ok(g)) => {
                assert_eq!(w.steps, g.steps);
                assert_eq!(w.edges_checked, g.edges_checked);
            }
            (Err(w), Err(g)) => assert_eq!(no_path_reason(&w), no_path_reason(&g)),
            (w, g) => panic!("built {w:?}, loaded and warmed up {g:?}"),
        }
    }
}

#[test]
fn files_round_trip_and_corruption_is_named() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut rm = image_roadmap(grid_nodes(6), 5);
    rm.set_info(lazy_prm::RoadmapInfo {
        dataset_checksum: Some(0xabc),
        model_checksum: None,
    });
    let path = dir.path().join("rm.kspr");
    rm.save(&path).expect("saves");
    let back: Roadmap<Sample> = Roadmap::load(&path).expect("loads");
    assert_eq!(back.nodes(), rm.nodes());
    assert_eq!(
        back.edges().collect::<Vec<_>>(),
        rm.edges().collect::<Vec<_>>()
    );
    assert_eq!(back.info().dataset_checksum, Some(0xabc));

    let mut bytes = std::fs::read(&path).expect("read");
    let n = bytes.len();
    bytes[n - 3] ^= 0xff;
    std::fs::write(&path, &bytes).expect("write");
    let err = Roadmap::<Sample>::load(&path)
        .expect_err("must fail")
        .to_string();
    assert!(err.contains("rm.kspr") && err.contains("checksum"), "{err}");
    std::fs::write(&path, &bytes[..n / 3]).expect("write");
    assert!(Roadmap::<Sample>::load(&path).is_err());

    let json = dir.path().join("rm.json");
    rm.export_json(&json).expect("exports");
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&json).expect("read")).expect("json");
    assert_eq!(v["metric"], "image");
    assert_eq!(v["directed"], false);
    assert_eq!(
        v["nodes"][3]["joints_rad"].as_array().map(Vec::len),
        Some(2)
    );
    assert_eq!(
        v["edges"].as_array().map(Vec::len),
        Some(rm.n_directed_edges() / 2)
    );
}

#[test]
fn insertion_candidates_keep_the_nearest_neighbours() {
    let mut rm = image_roadmap(grid_nodes(12), 8);
    let checker = circles(&[], 1.0, 0.0);
    let start = arm([0.41, 0.12]);
    let goal = arm([2.2, -0.4]);
    let all = rm
        .query(
            &Endpoint::State(start.clone()),
            &Endpoint::State(goal.clone()),
            &ImageMetric,
            &checker,
            &mut rm.edge_cache(),
        )
        .expect("path");
    rm.set_insertion_candidates(Some(30));
    let some = rm
        .query(
            &Endpoint::State(start),
            &Endpoint::State(goal),
            &ImageMetric,
            &checker,
            &mut rm.edge_cache(),
        )
        .expect("path");
    // For the image metric the image-space candidates hold the true neighbours.
    assert_eq!(all.steps, some.steps);
    assert!((all.cost - some.cost).abs() < 1e-9);
}

#[test]
fn build_parameters_are_bounded_with_clear_errors() {
    let build = |n: usize, k: usize, landmarks: usize| {
        Roadmap::build(
            grid_nodes(n),
            &ImageMetric,
            &ImageExactKnn,
            BuildConfig {
                k,
                bidirectional: true,
                landmarks,
                image_neighbours: 0,
            },
        )
        .map(|rm| rm.n_landmarks())
    };
    // 3 x 3 = 9 nodes: k must stay below 9.
    let err = build(3, 9, 4).expect_err("k too large").to_string();
    assert!(err.contains("k = 9") && err.contains("9 nodes"), "{err}");
    assert_eq!(build(3, 8, 4).expect("k = n - 1 builds"), 4);
    // More landmarks than nodes: one a node.
    assert_eq!(build(3, 4, 20).expect("builds"), 9);
    let err = build(3, 4, lazy_prm::MAX_LANDMARKS + 1)
        .expect_err("too many")
        .to_string();
    assert!(err.contains("landmarks"), "{err}");
    // A roadmap far beyond this machine's memory (about 560 GB) is refused
    // up front, with the estimate, before the neighbour search allocates.
    let err = build(317, 50_000, 0).expect_err("too large").to_string();
    assert!(err.contains("GB") && err.contains("available"), "{err}");
}

/// A checker that records every state it was asked about.
struct Recording<'a> {
    inner: &'a PolygonChecker,
    states: std::cell::RefCell<Vec<ImageState>>,
}

impl kspace_types::EdgeChecker<Sample> for Recording<'_> {
    type Error = <PolygonChecker as kspace_types::EdgeChecker<Sample>>::Error;

    fn state_free(&self, state: &Sample) -> Result<bool, Self::Error> {
        self.states.borrow_mut().push(state.image.clone());
        self.inner.state_free(state)
    }

    fn edge_free(&self, from: &Sample, to: &Sample) -> Result<bool, Self::Error> {
        self.inner.edge_free(from, to)
    }
}

#[test]
fn only_the_rim_of_a_colliding_region_is_checked() {
    use kspace_types::EdgeChecker;
    // A disc on the elbow's circle takes a wide band of shoulder angles
    // out; the query must go round it or prove it cannot.
    let rm = image_roadmap(grid_nodes(24), 10);
    let nodes = rm.nodes();
    let disc = circles(
        &[[320.0 + 150.0 * 1.2f64.cos(), 400.0 - 150.0 * 1.2f64.sin()]],
        40.0,
        5.0,
    );
    let colliding: Vec<usize> = (0..nodes.len())
        .filter(|&i| !disc.state_free(&nodes[i]).expect("checks"))
        .collect();
    let interior = colliding
        .iter()
        .filter(|&&i| rm.out_edges(i).all(|(j, _)| colliding.contains(&j)))
        .count();
    assert!(
        interior > 50,
        "the disc has an interior: {interior} of {}",
        colliding.len()
    );
    let checker = Recording {
        inner: &disc,
        states: Default::default(),
    };
    for (s, g) in [(0, nodes.len() - 1), (5, nodes.len() - 20), (0, 23)] {
        let mut cache = rm.edge_cache();
        checker.states.borrow_mut().clear();
        let r = rm.query(
            &Endpoint::Node(s),
            &Endpoint::Node(g),
            &ImageMetric,
            &checker,
            &mut cache,
        );
        let eager = rm.query_eager(
            &Endpoint::Node(s),
            &Endpoint::Node(g),
            &ImageMetric,
            &disc,
            &mut rm.edge_cache(),
        );
        assert_eq!(
            r.as_ref().map(|p| p.cost).ok(),
            eager.as_ref().map(|p| p.cost).ok()
        );
        // Every colliding node checked had a free neighbour that the search
        // expanded (and so checked): the search never walks into the region.
        let checked = checker.states.borrow();
        let was_checked = |i: usize| checked.iter().any(|c| *c == nodes[i].image);
        let mut rim = 0;
        for &i in &colliding {
            if was_checked(i) {
                rim += 1;
                assert!(
                    rm.out_edges(i)
                        .any(|(j, _)| !colliding.contains(&j) && was_checked(j)),
                    "node {i} was checked inside the colliding region"
                );
            }
        }
        assert_eq!(cache.n_invalid_nodes(), rim);
    }
}

/// Nodes in collision by their joint angles: a thick ring of grid cells
/// round one cell, leaving a free pocket inside it.
struct Ring {
    centre: [f64; 2],
    step: [f64; 2],
    checks: std::cell::Cell<usize>,
}

impl Ring {
    /// The cell distance (Chebyshev) of `s` from the centre.
    fn cells(&self, s: &Sample) -> f64 {
        let q = s.joints_rad.as_ref().expect("grid nodes have joints");
        let q = q.as_slice();
        ((q[0] - self.centre[0]) / self.step[0])
            .abs()
            .max(((q[1] - self.centre[1]) / self.step[1]).abs())
    }
}

impl kspace_types::EdgeChecker<Sample> for Ring {
    type Error = std::convert::Infallible;

    fn state_free(&self, s: &Sample) -> Result<bool, Self::Error> {
        self.checks.set(self.checks.get() + 1);
        let d = self.cells(s).round();
        Ok(!(2.0..=5.0).contains(&d))
    }

    fn edge_free(&self, a: &Sample, b: &Sample) -> Result<bool, Self::Error> {
        let free = |s: &Sample| !(2.0..=5.0).contains(&self.cells(s).round());
        Ok(free(a) && free(b))
    }
}

#[test]
fn a_goal_walled_in_is_proved_blocked_from_its_own_side() {
    let n = 24;
    let rm = image_roadmap(grid_nodes(n), 10);
    let (i, j) = (17, 12);
    let q = |i: usize, j: usize| {
        [
            0.2 + 2.7 * i as f64 / (n - 1) as f64,
            -1.5 + 3.0 * j as f64 / (n - 1) as f64,
        ]
    };
    let ring = Ring {
        centre: q(i, j),
        step: [2.7 / (n - 1) as f64, 3.0 / (n - 1) as f64],
        checks: Default::default(),
    };
    let free_nodes = rm
        .nodes()
        .iter()
        .filter(|s| kspace_types::EdgeChecker::state_free(&ring, s).expect("checks"))
        .count();
    ring.checks.set(0);
    for goal in [Endpoint::Node(i * n + j), Endpoint::State(arm(q(i, j)))] {
        let err = rm
            .query(
                &Endpoint::Node(0),
                &goal,
                &ImageMetric,
                &ring,
                &mut rm.edge_cache(),
            )
            .expect_err("walled in");
        assert_eq!(no_path_reason(&err), Some(NoPathReason::Blocked), "{err}");
        // The pocket is 9 nodes and its wall's inner rim 16; the start's
        // side holds hundreds.
        let checks = ring.checks.replace(0);
        assert!(
            checks < 100,
            "{checks} node checks of {free_nodes} free nodes: the start's side was walked"
        );
    }
}

/// An asymmetric joint-space metric: joint distance, with moves that raise
/// the tip costing 50 % more. Its nearest nodes are not the image's.
struct UphillJoints;

impl Metric<Sample> for UphillJoints {
    fn name(&self) -> &str {
        "uphill-joints"
    }
    fn is_symmetric(&self) -> bool {
        false
    }
    fn is_true_metric(&self) -> bool {
        false
    }
    fn distance(&self, from: &Sample, to: &Sample) -> Result<f64, MetricError> {
        let d = metric_image::JointMetric.distance(from, to)?;
        let up = from.image.point(2)[1] > to.image.point(2)[1];
        Ok(if up { 1.5 * d } else { d })
    }
}

/// A roadmap under `metric` and its k-nearest, joined also to each node's
/// `image_neighbours` nearest in image space.
fn joined_roadmap(
    nodes: Vec<Sample>,
    metric: &dyn Metric<Sample>,
    knn: &dyn kspace_types::KNearest<Sample>,
    k: usize,
    image_neighbours: usize,
) -> Roadmap<Sample> {
    let cfg = BuildConfig {
        k,
        bidirectional: true,
        landmarks: 0,
        image_neighbours,
    };
    Roadmap::build(nodes, metric, knn, cfg).expect("builds")
}

/// Joined to its image-space neighbours, a roadmap under another metric
/// holds every edge of the image roadmap of the same `k`, each weighted
/// by its own metric; without them it lacks some.
#[test]
fn image_neighbours_add_the_image_roadmaps_edges_weighted_by_the_roadmaps_metric() {
    let k = 6;
    let nodes = grid_nodes(10);
    let image = image_roadmap(nodes.clone(), k);
    let directed = UphillJoints;
    let undirected = metric_image::JointMetric;
    let cases: [(&dyn Metric<Sample>, &dyn kspace_types::KNearest<Sample>); 2] = [
        (&directed, &ExactKnn(UphillJoints)),
        (&undirected, &metric_image::JointExactKnn),
    ];
    for (metric, knn) in cases {
        let own = joined_roadmap(nodes.clone(), metric, knn, k, 0);
        let joined = joined_roadmap(nodes.clone(), metric, knn, k, k);
        let edges = |rm: &Roadmap<Sample>| -> std::collections::HashMap<(usize, usize), f64> {
            rm.edges().map(|(a, b, w)| ((a, b), w)).collect()
        };
        let (own, joined_edges) = (edges(&own), edges(&joined));
        let missing = image
            .edges()
            .filter(|&(a, b, _)| !own.contains_key(&(a, b)))
            .count();
        assert!(
            missing > 0,
            "{}: its own k-nearest hold every image edge",
            metric.name()
        );
        for (a, b, _) in image.edges() {
            let w = joined_edges.get(&(a, b)).unwrap_or_else(|| {
                panic!("{}: the image edge {a} -> {b} is missing", metric.name())
            });
            let want = metric.distance(&nodes[a], &nodes[b]).expect("same count");
            assert!(
                (w - want).abs() < 1e-12,
                "{a} -> {b}: weight {w}, metric {want}"
            );
        }
        // Its own edges stay.
        assert!(own.keys().all(|e| joined_edges.contains_key(e)));
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Joined to its image-space neighbours, a roadmap under another
    /// metric plans wherever the image roadmap plans (the study's learned
    /// roadmap in clutter), and its path is no longer under its own
    /// metric than the image roadmap's path.
    #[test]
    fn a_roadmap_joined_to_image_neighbours_plans_wherever_the_image_roadmap_does(
        obstacles in prop::collection::vec((100.0f64..540.0, 60.0f64..380.0), 1..8),
        radius in 10.0f64..45.0,
        start in 0usize..100,
        goal in 0usize..100,
    ) {
        let k = 5;
        let nodes = grid_nodes(10);
        let image = image_roadmap(nodes.clone(), k);
        let joined = joined_roadmap(nodes.clone(), &UphillJoints, &ExactKnn(UphillJoints), k, k);
        let checker = circles(
            &obstacles.iter().map(|&(x, y)| [x, y]).collect::<Vec<_>>(),
            radius,
            5.0,
        );
        let (s, g) = (Endpoint::Node(start), Endpoint::Node(goal));
        let by_image = image.query(&s, &g, &ImageMetric, &checker, &mut image.edge_cache());
        let by_joined = joined.query(&s, &g, &UphillJoints, &checker, &mut joined.edge_cache());
        if let Ok(path) = &by_image {
            let mine = by_joined.expect("the joined roadmap plans where the image one does");
            let image_cost: f64 = path
                .states
                .windows(2)
                .map(|w| UphillJoints.distance(&w[0], &w[1]).expect("same count"))
                .sum();
            prop_assert!(mine.cost <= image_cost + 1e-9);
        }
    }
}
