//! Roadmap building and lazy queries at the authors' size: about 2,800
//! nodes, k = 25 (the paper: 0.28 s image, 0.25 s joint, 2.4 s a query).

#![allow(missing_docs)] // criterion's macros generate undocumented items

use collision_polygon::{CheckMode, Obstacle, PolygonChecker, Scene, Shape};
use criterion::{Criterion, criterion_group, criterion_main};
use kspace_types::Sample;
use lazy_prm::{BuildConfig, Endpoint, Roadmap};
use metric_image::{ExactKnn, HnswKnn, ImageExactKnn, ImageMetric, JointExactKnn, JointMetric};

fn nodes() -> Vec<Sample> {
    kspace_sim::panda::SimCollect::default()
        .run(|_, _| {})
        .expect("collects")
        .0
        .node_samples()
}

fn build(c: &mut Criterion) {
    let nodes = nodes();
    let mut g = c.benchmark_group("build_2800_k25");
    g.sample_size(10);
    g.bench_function("image_exact", |b| {
        b.iter(|| {
            Roadmap::build(
                nodes.clone(),
                &ImageMetric,
                &ImageExactKnn,
                BuildConfig::default(),
            )
            .expect("builds")
        })
    });
    g.bench_function("image_hnsw", |b| {
        b.iter(|| {
            Roadmap::build(
                nodes.clone(),
                &ImageMetric,
                &HnswKnn::default(),
                BuildConfig::default(),
            )
            .expect("builds")
        })
    });
    g.bench_function("joint_exact", |b| {
        b.iter(|| {
            Roadmap::build(
                nodes.clone(),
                &JointMetric,
                &JointExactKnn,
                BuildConfig::default(),
            )
            .expect("builds")
        })
    });
    g.bench_function("joint_brute_force", |b| {
        b.iter(|| {
            Roadmap::build(
                nodes.clone(),
                &JointMetric,
                &ExactKnn(JointMetric),
                BuildConfig::default(),
            )
            .expect("builds")
        })
    });
    g.finish();
}

fn query(c: &mut Criterion) {
    let nodes = nodes();
    let rm = Roadmap::build(nodes, &ImageMetric, &ImageExactKnn, BuildConfig::default())
        .expect("builds");
    let scene = Scene {
        image_size: [640, 480],
        safety_margin_px: 40.0,
        obstacles: vec![Obstacle {
            shape: Shape::Rectangle {
                center: [330.0, 170.0],
                size: [40.0, 40.0],
                angle_deg: 0.0,
            },
            margin_px: None,
            name: None,
        }],
    };
    let checker = PolygonChecker::new(&scene, CheckMode::Swept).expect("valid scene");
    // Find a pair of nodes on either side of the obstacle, with a path.
    let n = rm.n_nodes();
    let pairs: Vec<(usize, usize)> = (0..n)
        .step_by(97)
        .zip((0..n).rev().step_by(89))
        .filter(|&(s, g)| {
            rm.query(
                &Endpoint::Node(s),
                &Endpoint::Node(g),
                &ImageMetric,
                &checker,
                &mut rm.edge_cache(),
            )
            .is_ok()
        })
        .take(8)
        .collect();
    assert!(!pairs.is_empty(), "no solvable query pairs");
    let mut g = c.benchmark_group("lazy_query_2800_k25");
    g.bench_function("image_rectangle_cold_cache", |b| {
        let mut i = 0;
        b.iter(|| {
            let (s, t) = pairs[i % pairs.len()];
            i += 1;
            rm.query(
                &Endpoint::Node(s),
                &Endpoint::Node(t),
                &ImageMetric,
                &checker,
                &mut rm.edge_cache(),
            )
            .expect("path")
        })
    });
    let start = rm.nodes()[pairs[0].0].clone();
    let goal = rm.nodes()[pairs[0].1].clone();
    g.bench_function("image_rectangle_state_endpoints", |b| {
        b.iter(|| {
            rm.query(
                &Endpoint::State(start.clone()),
                &Endpoint::State(goal.clone()),
                &ImageMetric,
                &checker,
                &mut rm.edge_cache(),
            )
            .expect("path")
        })
    });
    g.finish();
}

criterion_group!(benches, build, query);
criterion_main!(benches);
