//! Collection on the simulator: filters, runs, nodes and the displacement
//! recorded with each frame.

use sampler_dataset::{CollectConfig, DatasetSummary, PairConfig, collect, training_pairs};

#[test]
fn small_collection_keeps_frames_and_subsamples_nodes() {
    let cfg = CollectConfig::small();
    let (ds, drops) = collect(&cfg, |_, _| {}).expect("collects");
    let n = ds.frames().len();
    assert_eq!(n + drops.out_of_view + drops.below_table, cfg.n_frames);
    assert!(
        n > cfg.n_frames / 4,
        "only {n} of {} frames kept",
        cfg.n_frames
    );
    assert_eq!(ds.node_frames().len(), n.div_ceil(cfg.subsample));
    for f in ds.frames() {
        for (k, p) in f.keypoints.points().enumerate() {
            assert!((0.0..640.0).contains(&p[0]) && (0.0..480.0).contains(&p[1]));
            if k >= cfg.table_from_keypoint {
                assert!(
                    p[1] <= cfg.table_row_px,
                    "keypoint {k} below the table: {p:?}"
                );
            }
        }
    }
}

#[test]
fn recorded_velocity_times_period_is_the_true_displacement() {
    let (ds, _) = collect(&CollectConfig::small(), |_, _| {}).expect("collects");
    let period = ds.meta().frame_period_secs;
    let moving = &ds.meta().moving_joints;
    let mut checked = 0;
    for w in ds.frames().windows(2) {
        if w[0].run != w[1].run {
            continue;
        }
        let v = w[0]
            .velocities_rad_s
            .as_ref()
            .expect("simulated data has velocities");
        let (q0, q1) = (
            w[0].joints_rad.as_ref().expect("joints"),
            w[1].joints_rad.as_ref().expect("joints"),
        );
        for (k, &j) in moving.iter().enumerate() {
            let truth = q1.as_slice()[j] - q0.as_slice()[j];
            assert!(
                (truth - v.as_slice()[k] * period).abs() < 1e-9,
                "joint {j}: {truth}"
            );
        }
        checked += 1;
    }
    assert!(checked > 100);
}

#[test]
fn chained_pairs_match_ground_truth() {
    let (ds, _) = collect(&CollectConfig::small(), |_, _| {}).expect("collects");
    let pairs = training_pairs(&ds, &PairConfig::default()).expect("pairs");
    assert!(pairs.len() > ds.frames().len(), "{} pairs", pairs.len());
    for p in pairs.iter().step_by(97) {
        let a = ds.sample(p.from).joints_rad.expect("joints");
        let b = ds.sample(p.to).joints_rad.expect("joints");
        for k in 0..3 {
            let truth = b.as_slice()[k] - a.as_slice()[k];
            assert!((truth - p.displacement_rad[k]).abs() < 1e-9);
        }
    }
}

#[test]
fn chained_pairs_span_every_scale_of_motion() {
    let (ds, _) = collect(&CollectConfig::default(), |_, _| {}).expect("collects");
    let pairs = training_pairs(&ds, &PairConfig::default()).expect("pairs");
    // The slowest joint (Panda joint 2) moves far only across many frames
    // and dropped stretches: chains must reach across them.
    let largest = pairs
        .iter()
        .map(|p| p.displacement_rad[0].abs())
        .fold(0.0, f64::max);
    assert!(largest > 1.0, "largest joint-2 displacement {largest}");
    let small = pairs
        .iter()
        .filter(|p| {
            p.displacement_rad
                .iter()
                .map(|d| d.abs())
                .fold(0.0, f64::max)
                < 0.1
        })
        .count();
    assert!(small > pairs.len() / 10, "too few short pairs: {small}");
}

#[test]
fn collection_is_deterministic_and_summarised() {
    let cfg = CollectConfig {
        sim: hal_panda::SimConfig {
            noise_px: 0.5,
            seed: 3,
            ..hal_panda::SimConfig::default()
        },
        ..CollectConfig::small()
    };
    let (a, _) = collect(&cfg, |_, _| {}).expect("collects");
    let (b, _) = collect(&cfg, |_, _| {}).expect("collects");
    assert_eq!(a.checksum(), b.checksum());
    let summary = DatasetSummary::of(&a);
    assert_eq!(summary.coverage.len(), 9);
    assert!(summary.coverage[8].cells_visited > summary.coverage[1].cells_visited);
    assert!(summary.to_string().contains("tool_tip"));
}

#[test]
fn bad_configs_are_clear_errors() {
    let mut cfg = CollectConfig::small();
    cfg.res = vec![10, 10];
    assert!(
        collect(&cfg, |_, _| {})
            .expect_err("must fail")
            .to_string()
            .contains("res values")
    );
    let mut cfg = CollectConfig::small();
    cfg.sweep_ranges_rad[1] = [0.0, 1.0];
    assert!(
        collect(&cfg, |_, _| {})
            .expect_err("must fail")
            .to_string()
            .contains("Panda joint 4")
    );
    let mut cfg = CollectConfig::small();
    cfg.table_row_px = -1.0;
    assert!(
        collect(&cfg, |_, _| {})
            .expect_err("must fail")
            .to_string()
            .contains("dropped")
    );
}

#[test]
#[ignore = "prints the default collection's size and time; run with --ignored"]
fn default_collection_report() {
    let t = std::time::Instant::now();
    let (ds, drops) = collect(&CollectConfig::default(), |_, _| {}).expect("collects");
    println!("{:?} {drops:?}\n{}", t.elapsed(), DatasetSummary::of(&ds));
    let pairs = training_pairs(&ds, &PairConfig::default()).expect("pairs");
    println!("pairs {}", pairs.len());
}
