//! The learned roadmap at the authors' size (about 2,800 nodes, k = 25;
//! the paper: 766 s to build): fast and exact k-nearest, and a query with
//! start/goal insertion.
//!
//! Uses `$KSPACE_MODEL` (default `data/model.pt`, made by `cargo xtask
//! train` or `cargo xtask demo`); without it, trains a quick model first.
//! The exact build (~25 s per iteration) and the screened one (~15 s, for
//! a model with its folded weights) run only with `KSPACE_BENCH_EXACT=1`.

#![allow(missing_docs)] // criterion's macros generate undocumented items

use std::path::PathBuf;

use collision_polygon::{CheckMode, PolygonChecker, Scene};
use criterion::{Criterion, criterion_group, criterion_main};
use kspace_types::Sample;
use lazy_prm::{BuildConfig, Endpoint, Roadmap};
use metric_learned::{
    Inference, LearnedExactKnn, LearnedFastKnn, LearnedMetric, LearnedScreenedKnn, TrainConfig,
    TrainingSet, train,
};
use sampler_dataset::{PairConfig, flatten_pairs, training_pairs};

fn setup() -> (Vec<Sample>, LearnedMetric) {
    let ds = kspace_sim::panda::SimCollect::default()
        .run(|_, _| {})
        .expect("collects")
        .0;
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let model =
        std::env::var_os("KSPACE_MODEL").map_or_else(|| root.join("data/model.pt"), PathBuf::from);
    let model = if model.exists() {
        model
    } else {
        eprintln!("{} not found: training a quick model", model.display());
        let pairs = training_pairs(&ds, &PairConfig::default()).expect("pairs");
        let pairs: Vec<_> = pairs.into_iter().step_by(10).collect();
        let (inputs, targets) = flatten_pairs(&ds, &pairs);
        let set = TrainingSet {
            n_keypoints: 9,
            n_joints: 3,
            inputs,
            targets,
            frames: pairs.iter().map(|p| [p.from, p.to]).collect(),
        };
        let out = std::env::temp_dir().join("kspace-bench-model.pt");
        train(
            &set,
            &TrainConfig {
                epochs: 10,
                batch_size: 256,
                ..TrainConfig::default()
            },
            &out,
            |_| {},
        )
        .expect("trains");
        out
    };
    (
        ds.node_samples(),
        LearnedMetric::load(&model, 9).expect("model loads"),
    )
}

fn bench(c: &mut Criterion) {
    // The kernels `planner-app` runs (before libtorch's first use; criterion
    // has started no thread yet).
    metric_learned::pin_cpu_kernels();
    metric_learned::set_threads(2);
    let (nodes, metric) = setup();
    let mut g = c.benchmark_group("learned_2800_k25");
    g.sample_size(10);
    // As the study builds it: joined to each node's 25 nearest in image
    // space too, those among the search's candidates.
    g.bench_function("build_fast_joined", |b| {
        b.iter(|| {
            Roadmap::build(
                nodes.clone(),
                &metric,
                &LearnedFastKnn {
                    image_candidates: 25,
                    ..LearnedFastKnn::new(&metric)
                },
                BuildConfig {
                    image_neighbours: 25,
                    ..BuildConfig::default()
                },
            )
            .expect("builds")
        })
    });
    g.bench_function("build_fast", |b| {
        b.iter(|| {
            Roadmap::build(
                nodes.clone(),
                &metric,
                &LearnedFastKnn::new(&metric),
                BuildConfig::default(),
            )
            .expect("builds")
        })
    });
    if std::env::var_os("KSPACE_BENCH_EXACT").is_some() && metric.inference() == Inference::Folded {
        g.bench_function("build_screened", |b| {
            b.iter(|| {
                Roadmap::build(
                    nodes.clone(),
                    &metric,
                    &LearnedScreenedKnn::new(&metric),
                    BuildConfig::default(),
                )
                .expect("builds")
            })
        });
    }
    if std::env::var_os("KSPACE_BENCH_EXACT").is_some() {
        g.bench_function("build_exact", |b| {
            b.iter(|| {
                Roadmap::build(
                    nodes.clone(),
                    &metric,
                    &LearnedExactKnn(&metric),
                    BuildConfig::default(),
                )
                .expect("builds")
            })
        });
    }
    let mut rm = Roadmap::build(
        nodes.clone(),
        &metric,
        &LearnedFastKnn::new(&metric),
        BuildConfig::default(),
    )
    .expect("builds");
    // As planner-app does for learned roadmaps.
    rm.set_insertion_candidates(Some(512));
    let free = PolygonChecker::new(&Scene::empty([640, 480]), CheckMode::Swept).expect("valid");
    let (start, goal) = (nodes[100].clone(), nodes[2500].clone());
    g.bench_function("query_with_state_endpoints", |b| {
        b.iter(|| {
            rm.query(
                &Endpoint::State(start.clone()),
                &Endpoint::State(goal.clone()),
                &metric,
                &free,
                &mut rm.edge_cache(),
            )
            .expect("path")
        })
    });
    g.bench_function("query_between_nodes", |b| {
        b.iter(|| {
            rm.query(
                &Endpoint::Node(100),
                &Endpoint::Node(2500),
                &metric,
                &free,
                &mut rm.edge_cache(),
            )
            .expect("path")
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
