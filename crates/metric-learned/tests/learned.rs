//! Training a small model on simulated data: it learns, its TorchScript
//! export matches, bad models are clear errors, and the learned roadmap's
//! paths need fewer radians than the image-space roadmap's.

use std::path::Path;

use kspace_types::{KNearest, Metric};
use lazy_prm::{BuildConfig, Endpoint, Roadmap};
use metric_image::{ImageExactKnn, ImageMetric};
use metric_learned::{
    CardPolicy, Inference, LearnedExactKnn, LearnedFastKnn, LearnedMetric, LearnedScreenedKnn,
    LoadOptions, ModelCard, TrainConfig, TrainingSet, train,
};
use sampler_dataset::{Dataset, PairConfig, flatten_pairs, training_pairs};

fn dataset() -> Dataset {
    kspace_sim::panda::SimCollect::small()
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

    // Its folded weights run it, and give the TorchScript model's answers.
    let folded_diff = report.folded_max_abs_diff.expect("folded at training");
    assert!(folded_diff < 1e-4, "folded weights differ by {folded_diff}");
    assert_eq!(metric.inference(), Inference::Folded);
    let torchscript = LearnedMetric::load_with(
        &model,
        9,
        &LoadOptions {
            folded: false,
            ..LoadOptions::default()
        },
    )
    .expect("loads");
    assert_eq!(torchscript.inference(), Inference::TorchScript);
    let by_folded = metric.distances_from(&nodes[5], &nodes).expect("folded");
    let by_torchscript = torchscript
        .distances_from(&nodes[5], &nodes)
        .expect("torchscript");
    for (a, b) in by_folded.iter().zip(&by_torchscript) {
        assert!((a - b).abs() < 1e-5 * (1.0 + b), "{a} against {b}");
    }
    // Folded weights that are not the model's are not used: damaged, or
    // beside another model (the same weights, a model changed by a byte).
    let folded_file = model.with_extension("folded.ot");
    let other = dir.path().join("other.pt");
    let mut bytes = std::fs::read(&model).expect("reads");
    bytes.extend_from_slice(b" ");
    std::fs::write(&other, &bytes).expect("writes");
    std::fs::copy(&folded_file, other.with_extension("folded.ot")).expect("copies");
    let other_metric = LearnedMetric::load_without_card(&other, 9).expect("loads");
    assert_eq!(other_metric.inference(), Inference::TorchScript);
    let kept = std::fs::read(&folded_file).expect("reads");
    std::fs::write(&folded_file, &kept[..kept.len() / 2]).expect("truncates");
    let damaged = LearnedMetric::load(&model, 9).expect("still loads");
    assert_eq!(damaged.inference(), Inference::TorchScript);
    assert_eq!(
        damaged
            .distances_from(&nodes[5], &nodes)
            .expect("torchscript"),
        by_torchscript
    );
    std::fs::write(&folded_file, &kept).expect("restores");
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

    // Screened in bfloat16, re-scored in f32: the exact search's weights,
    // and its neighbours but for the screen's rare misses.
    let screened = LearnedScreenedKnn::new(&metric)
        .k_nearest(&nodes, 10)
        .expect("screened");
    let (mut hits, mut compared) = (0, 0);
    for (e, s) in exact.iter().zip(&screened) {
        assert_eq!(s.len(), e.len());
        for &(j, w) in s {
            if let Some(&(_, we)) = e.iter().find(|p| p.0 == j) {
                hits += 1;
                assert!((w - we).abs() < 1e-9, "weight {w} against {we}");
            }
            compared += 1;
        }
    }
    let screened_recall = hits as f64 / compared as f64;
    println!("screened recall@10: {screened_recall:.4}");
    assert!(screened_recall > 0.995, "screened recall {screened_recall}");
    let err = LearnedScreenedKnn::new(&torchscript)
        .k_nearest(&nodes, 10)
        .expect_err("no folded weights in use");
    assert!(err.to_string().contains("folded weights"), "{err}");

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
    // Every edge both ways, its weight the metric's distance (the reverse
    // weights come from one batched call over all the pairs).
    let (mut forward, mut both) = (0, 0);
    for (a, b, w) in learned.edges() {
        let d = metric.distance(&nodes[a], &nodes[b]).expect("distance");
        assert!((w - d).abs() < 1e-5, "edge {a} -> {b}: {w} against {d}");
        forward += 1;
        both += usize::from(learned.out_edges(b).any(|(t, _)| t == a));
    }
    assert_eq!(both, forward, "a learned edge without its reverse");
    assert!(forward > nodes.len() * 10, "{forward} edges");
    // Pairs through the batched call, in order; an index outside the
    // nodes is an error that names it.
    let pairs = [(0, 3), (3, 0), (7, 7), (nodes.len() - 1, 1)];
    let d = metric.distances_of_pairs(&nodes, &pairs).expect("pairs");
    for (&(a, b), d) in pairs.iter().zip(&d) {
        let one = metric.distance(&nodes[a], &nodes[b]).expect("distance");
        assert!((one - d).abs() < 1e-5, "({a}, {b}): {d} against {one}");
    }
    let err = metric
        .distances_of_pairs(&nodes, &[(0, 1), (1, nodes.len())])
        .expect_err("out of range");
    assert!(
        err.to_string()
            .contains(&format!("pair (1, {})", nodes.len())),
        "{err}"
    );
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

    let model = dir.path().join("tiny.pt");
    tiny_model(&model, &[16]);
    let err = LearnedMetric::load(&model, 5)
        .expect_err("must fail")
        .to_string();
    assert!(err.contains("does not accept [B, 20] inputs"), "{err}");
    let ok = LearnedMetric::load(&model, 9).expect("right width");
    let short = kspace_types::ImageState::new(&[[0.0, 0.0], [1.0, 1.0]]).expect("valid");
    assert!(ok.distance(&short, &short).is_err());
    let err = LearnedMetric::load(&model, 100_000)
        .expect_err("must fail")
        .to_string();
    assert!(err.contains("2 to 4096"), "{err}");
}

/// Trains a one-epoch model of the given hidden layers on 600 simulated
/// frames into `model`; returns the dataset, the settings and the report.
fn tiny_model(
    model: &Path,
    hidden: &[usize],
) -> (Dataset, TrainConfig, metric_learned::TrainReport) {
    metric_learned::set_threads(1);
    let mut sim = kspace_sim::panda::SimCollect::small();
    sim.collect.n_frames = 600;
    let ds = sim.run(|_, _| {}).expect("collects").0;
    let cfg = TrainConfig {
        epochs: 1,
        batch_size: 64,
        hidden: hidden.to_vec(),
        ..TrainConfig::default()
    };
    let report = train(&training_set(&ds, 2_000), &cfg, model, |_| {}).expect("trains");
    (ds, cfg, report)
}

/// The same data, settings and seed on the same machine give the same
/// bytes, whatever the file is called and whatever else the process
/// trains meanwhile: the model's checksum (on its card, and in the folded
/// weights' header) names the training, not the write. Two hidden layers,
/// so that dropout draws from libtorch's one generator every batch: two
/// trainings at once that did not take turns would get each other's draws.
#[test]
fn training_twice_writes_the_same_bytes() {
    let dir = tempfile::tempdir().expect("tempdir");
    let paths = [
        dir.path().join("first.pt"),
        dir.path().join("sub/second.pt"),
        dir.path().join("third.pt"),
    ];
    const HIDDEN: [usize; 2] = [32, 16];
    tiny_model(&paths[0], &HIDDEN);
    std::thread::scope(|s| {
        for p in &paths[1..] {
            s.spawn(|| tiny_model(p, &HIDDEN));
        }
    });
    let read = |p: &Path| std::fs::read(p).expect("reads");
    let folded = |p: &Path| read(&p.with_extension("folded.ot"));
    for p in &paths[1..] {
        assert!(
            read(&paths[0]) == read(p),
            "{} differs from the first training's model file",
            p.display()
        );
        assert!(
            folded(&paths[0]) == folded(p),
            "{} differs from the first training's folded weights",
            p.display()
        );
    }
}

/// Byte offset of the f32 in the middle of the largest entry of a zip
/// archive (a TorchScript file's biggest weight tensor), from its central directory
/// (the local headers of libtorch's archives leave sizes to descriptors).
fn middle_of_largest_entry(zip: &[u8]) -> usize {
    let le16 = |i: usize| usize::from(u16::from_le_bytes([zip[i], zip[i + 1]]));
    let le32 = |i: usize| u32::from_le_bytes([zip[i], zip[i + 1], zip[i + 2], zip[i + 3]]) as usize;
    let mut best = (0, 0);
    for i in 0..zip.len().saturating_sub(46) {
        if zip[i..i + 4] == *b"PK\x01\x02" {
            let size = le32(i + 20);
            let local = le32(i + 42);
            if size > best.1 && zip.get(local..local + 4) == Some(b"PK\x03\x04") {
                let data = local + 30 + le16(local + 26) + le16(local + 28);
                best = (data + ((size / 2) & !3), size);
            }
        }
    }
    assert!(best.1 > 1_000, "no weight tensor found");
    best.0
}

/// A model is verified against its card: a byte flipped in a weight loads
/// in libtorch (which does not check its archive's CRCs) and changes the
/// distances, so only the card's checksum catches it.
#[test]
fn models_are_verified_against_their_cards() {
    let dir = tempfile::tempdir().expect("tempdir");
    let model = dir.path().join("tiny.pt");
    let (ds, cfg, report) = tiny_model(&model, &[64]);
    let bare = LearnedMetric::load(&model, 9).expect("loads without a card");
    assert!(bare.card().is_none());
    let require = LoadOptions {
        card: CardPolicy::Require,
        ..LoadOptions::default()
    };
    let err = LearnedMetric::load_with(&model, 9, &require)
        .expect_err("must fail")
        .to_string();
    assert!(
        err.contains("tiny.card.json") && err.contains("required"),
        "{err}"
    );

    let card = ModelCard::describe(&model, &bare, ds.checksum(), cfg, report);
    let card_path = ModelCard::path_for(&model);
    card.write(&card_path).expect("writes");
    let verified = LearnedMetric::load_with(&model, 9, &require).expect("matches its card");
    assert_eq!(verified.card(), Some(&card));

    let from = &ds.frames()[0].keypoints;
    let to: Vec<_> = ds.frames().iter().map(|f| f.keypoints.clone()).collect();
    let before = bare.distances_from(from, &to).expect("distances");
    // Doubles one weight (the lowest bit of its exponent, in byte 2).
    let mut bytes = std::fs::read(&model).expect("read");
    let at = middle_of_largest_entry(&bytes) + 2;
    bytes[at] ^= 0x80;
    std::fs::write(&model, &bytes).expect("write");
    let damaged = LearnedMetric::load_without_card(&model, 9).expect("libtorch loads it");
    assert_ne!(
        damaged.distances_from(from, &to).expect("distances"),
        before
    );
    let err = LearnedMetric::load(&model, 9)
        .expect_err("must fail")
        .to_string();
    assert!(
        err.contains("tiny.card.json") && err.contains("checksum"),
        "{err}"
    );
    bytes[at] ^= 0x80;
    std::fs::write(&model, &bytes).expect("write");
    LearnedMetric::load(&model, 9).expect("restored");

    // Cards that contradict themselves or the model.
    let rewrite = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut v = serde_json::to_value(&card).expect("json");
        edit(&mut v);
        std::fs::write(&card_path, serde_json::to_vec(&v).expect("json")).expect("write");
        LearnedMetric::load(&model, 9)
            .expect_err("must fail")
            .to_string()
    };
    let err = rewrite(&|v| v["n_joints"] = 4.into());
    assert!(err.contains("predicts 4 joints, it returns 3"), "{err}");
    let err = rewrite(&|v| {
        v["n_keypoints"] = 5.into();
        v["input_width"] = 20.into();
    });
    assert!(err.contains("5 keypoints, 9 were asked"), "{err}");
    let err = rewrite(&|v| v["input_width"] = 35.into());
    assert!(err.contains("input width 35"), "{err}");
    let err = rewrite(&|v| v["model_checksum"] = "xyz".into());
    assert!(err.contains("16 hexadecimal"), "{err}");
    let err = rewrite(&|v| v["format"] = "something-else".into());
    assert!(err.contains("format"), "{err}");
}
