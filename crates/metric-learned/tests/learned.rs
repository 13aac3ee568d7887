//! Training a small model on simulated data: it learns, its TorchScript
//! export matches, bad models are clear errors, and the learned roadmap's
//! paths need fewer radians than the image-space roadmap's.

use std::path::Path;

use kspace_types::{KNearest, Metric};
use lazy_prm::{BuildConfig, Endpoint, Roadmap};
use metric_image::{ImageExactKnn, ImageMetric};
use metric_learned::{
    LearnedExactKnn, LearnedFastKnn, LearnedMetric, TrainConfig, TrainingSet, train,
};
use sampler_dataset::{Dataset, PairConfig, flatten_pairs, training_pairs};

fn dataset() -> Dataset {
    hal_panda::SimCollect::small()
        .run(|_, _| {})
        .expect("collects")
        .0
}

fn training_set(ds: &Dataset, max_pairs: usize) -> TrainingSet {
    let pairs = training_pairs(ds, &PairConfig::default()).expect("pairs");
    let step = (pairs.len() / max_pairs).max(1);
    let pairs: Vec<_> = pairs.into_iter().step_by(step).collect();
    let (inputs, targets) = flatten_pairs(ds, &pairs);
    TrainingSet {
        n_keypoints: ds.meta().n_keypoints,
        n_joints: 3,
        inputs,
        targets,
        frames: pairs.iter().map(|p| [p.from, p.to]).collect(),
    }
}

fn quick() -> TrainConfig {
    TrainConfig {
        epochs: 25,
        batch_size: 64,
        patience: 10,
        ..TrainConfig::default()
    }
}

#[test]
fn small_model_learns_exports_and_builds_a_better_roadmap() {
    metric_learned::set_threads(1);
    let ds = dataset();
    let set = training_set(&ds, 12_000);
    let dir = tempfile::tempdir().expect("tempdir");
    let model = dir.path().join("model.pt");
    let mut epochs = 0;
    let report = train(&set, &quick(), &model, |_| epochs += 1).expect("trains");
    assert_eq!(epochs, report.epochs_run);
    for (j, s) in report.test.iter().enumerate() {
        println!(
            "joint {j}: rmse {:.4} mae {:.4} r2 {:.3} baseline rmse {:.4}",
            s.rmse, s.mae, s.r2, s.baseline_rmse
        );
        assert!(
            s.rmse < 0.5 * s.baseline_rmse,
            "joint {j} did not learn: {s:?}"
        );
    }
    assert!(
        report.torchscript_max_abs_diff < 1e-4,
        "export differs by {}",
        report.torchscript_max_abs_diff
    );

    // The exported model as a metric: predictions match the recorded displacement.
    let metric = LearnedMetric::load(&model, 9).expect("loads");
    assert_eq!(metric.n_joints(), 3);
    let nodes = ds.node_samples();
    let d = metric
        .distances_from(&nodes[0], &nodes[..5])
        .expect("batch");
    assert!(d[0] < 0.2, "distance to itself {}", d[0]);
    let single = metric.distance(&nodes[0], &nodes[3]).expect("single");
    assert!((single - d[3]).abs() < 1e-5);

    // Fast k-nearest recovers most of the exact neighbours.
    let exact = LearnedExactKnn(&metric)
        .k_nearest(&nodes, 10)
        .expect("exact");
    let fast = LearnedFastKnn::new(&metric)
        .k_nearest(&nodes, 10)
        .expect("fast");
    let hits: usize = exact
        .iter()
        .zip(&fast)
        .map(|(e, f)| e.iter().filter(|p| f.iter().any(|q| q.0 == p.0)).count())
        .sum();
    let recall = hits as f64 / (10 * nodes.len()) as f64;
    println!("fast recall@10 on {} nodes: {recall:.3}", nodes.len());
    // Laid out a forward pass at a time, the same neighbours and weights.
    let streamed = LearnedFastKnn {
        block_passes: 1,
        ..LearnedFastKnn::new(&metric)
    }
    .k_nearest(&nodes, 10)
    .expect("fast, streamed");
    assert_eq!(streamed, fast);
    assert!(recall > 0.85, "recall {recall}");

    // The paper's Table II direction: learned paths move the joints less.
    let learned = Roadmap::build(
        nodes.clone(),
        &metric,
        &LearnedFastKnn::new(&metric),
        BuildConfig {
            k: 10,
            bidirectional: true,
            ..BuildConfig::default()
        },
    )
    .expect("builds");
    let image = Roadmap::build(
        nodes.clone(),
        &ImageMetric,
        &ImageExactKnn,
        BuildConfig {
            k: 10,
            bidirectional: true,
            ..BuildConfig::default()
        },
    )
    .expect("builds");
    assert!(learned.is_directed());
    let free = collision_free();
    let joint_len = |path: &[kspace_types::Sample]| -> f64 {
        path.windows(2)
            .map(|w| {
                w[0].joints_rad
                    .as_ref()
                    .expect("joints")
                    .distance(w[1].joints_rad.as_ref().expect("joints"))
                    .expect("len")
            })
            .sum()
    };
    let (mut sum_learned, mut sum_image, mut n) = (0.0, 0.0, 0);
    let count = nodes.len();
    for t in 0..40 {
        let (s, g) = ((t * 37) % count, (t * 101 + count / 2) % count);
        let a = learned.query(
            &Endpoint::Node(s),
            &Endpoint::Node(g),
            &metric,
            &free,
            &mut learned.edge_cache(),
        );
        let b = image.query(
            &Endpoint::Node(s),
            &Endpoint::Node(g),
            &ImageMetric,
            &free,
            &mut image.edge_cache(),
        );
        if let (Ok(a), Ok(b)) = (a, b) {
            sum_learned += joint_len(&a.states);
            sum_image += joint_len(&b.states);
            n += 1;
        }
    }
    println!(
        "mean joint distance over {n} pairs: learned {:.3} rad, image {:.3} rad",
        sum_learned / n as f64,
        sum_image / n as f64
    );
    assert!(n >= 30);
    assert!(
        sum_learned < sum_image,
        "learned {sum_learned} vs image {sum_image}"
    );
}

fn collision_free() -> collision_polygon::PolygonChecker {
    collision_polygon::PolygonChecker::new(
        &collision_polygon::Scene::empty([640, 480]),
        collision_polygon::CheckMode::Swept,
    )
    .expect("valid")
}

#[test]
fn missing_and_wrong_width_models_are_clear_errors() {
    let err = LearnedMetric::load(Path::new("/no/such/model.pt"), 9)
        .expect_err("must fail")
        .to_string();
    assert!(err.contains("/no/such/model.pt"), "{err}");

    let dir = tempfile::tempdir().expect("tempdir");
    let junk = dir.path().join("junk.pt");
    std::fs::write(&junk, b"not a torchscript file").expect("write");
    let err = LearnedMetric::load(&junk, 9)
        .expect_err("must fail")
        .to_string();
    assert!(
        err.contains("junk.pt") && err.contains("cannot read model"),
        "{err}"
    );

    metric_learned::set_threads(1);
    let mut sim = hal_panda::SimCollect::small();
    sim.collect.n_frames = 600;
    let ds = sim.run(|_, _| {}).expect("collects").0;
    let model = dir.path().join("tiny.pt");
    let cfg = TrainConfig {
        epochs: 1,
        batch_size: 64,
        hidden: vec![16],
        ..TrainConfig::default()
    };
    train(&training_set(&ds, 2_000), &cfg, &model, |_| {}).expect("trains");
    let err = LearnedMetric::load(&model, 5)
        .expect_err("must fail")
        .to_string();
    assert!(err.contains("does not accept [B, 20] inputs"), "{err}");
    let ok = LearnedMetric::load(&model, 9).expect("right width");
    let short = kspace_types::ImageState::new(&[[0.0, 0.0], [1.0, 1.0]]).expect("valid");
    assert!(ok.distance(&short, &short).is_err());
}

#[test]
fn bad_training_sets_are_refused() {
    let set = TrainingSet {
        n_keypoints: 9,
        n_joints: 3,
        inputs: vec![0.0; 36 * 5],
        targets: vec![0.0; 15],
        frames: vec![],
    };
    let err = train(&set, &quick(), Path::new("/tmp/never.pt"), |_| {})
        .expect_err("must fail")
        .to_string();
    assert!(err.contains("too few"), "{err}");
    let mut set = TrainingSet {
        n_keypoints: 9,
        n_joints: 3,
        inputs: vec![0.0; 36 * 50],
        targets: vec![0.0; 150],
        frames: vec![],
    };
    set.inputs[7] = f32::NAN;
    assert!(
        train(&set, &quick(), Path::new("/tmp/never.pt"), |_| {})
            .expect_err("must fail")
            .to_string()
            .contains("non-finite")
    );
}
