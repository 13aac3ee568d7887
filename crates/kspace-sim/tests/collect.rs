//! Collection through the hardware-neutral traits, on the simulator:
//! filters, runs, nodes, the displacement recorded with each frame, dead
//! reckoning against the joint read-out, and the regression against the
//! collection that used to live inside the simulator.

use kspace_sim::panda::{Dynamics, SimCollect, SimConfig, SimPanda};
use kspace_types::{KeypointCamera, VelocityRobot};
use sampler_dataset::{
    Dataset, DatasetSource, DatasetSummary, PairConfig, RigRecord, Turnarounds, collect,
    training_pairs,
};

/// The small sweep on an arm that follows every command exactly, over the
/// ranges of commit 18e5a62 (each joint's range less 0.15 rad, today's
/// label margin; the default sweep keeps 0.3 rad since).
fn ideal() -> SimCollect {
    let mut c = SimCollect::small();
    c.sim.dynamics = Dynamics::Ideal;
    c.collect.sweep_ranges_rad = kspace_sim::panda::label_ranges(&c.sim.moving_joints);
    assert!((kspace_sim::panda::LABEL_MARGIN_RAD - 0.15).abs() < 1e-12);
    c
}

/// Largest |true displacement - velocity x period| between consecutive
/// frames, and the share of frame pairs where they agree to 1e-9 rad.
fn label_error(ds: &Dataset) -> (f64, f64) {
    let period = ds.meta().frame_period_secs;
    let moving = &ds.meta().moving_joints;
    let (mut worst, mut exact, mut n) = (0.0_f64, 0usize, 0usize);
    for w in ds.frames().windows(2) {
        if w[0].run != w[1].run {
            continue;
        }
        let v = w[0].velocities_rad_s.as_ref().expect("velocities");
        let (q0, q1) = (
            w[0].joints_rad.as_ref().expect("joints"),
            w[1].joints_rad.as_ref().expect("joints"),
        );
        let err = moving
            .iter()
            .enumerate()
            .map(|(k, &j)| (q1.as_slice()[j] - q0.as_slice()[j] - v.as_slice()[k] * period).abs())
            .fold(0.0, f64::max);
        worst = worst.max(err);
        exact += usize::from(err < 1e-9);
        n += 1;
    }
    assert!(n > 100, "only {n} consecutive pairs");
    (worst, exact as f64 / n as f64)
}

#[test]
fn collection_through_the_traits_reproduces_the_simulator_collection() {
    // The fingerprint of `CollectConfig::small()` as collected by the code
    // that lived inside the simulator before collection went through the
    // traits (commit 18e5a62), whose arm followed every command exactly:
    // the ideal dynamics reproduce it.
    let (ds, drops) = ideal().run(|_, _| {}).expect("collects");
    let (mut sx, mut sv) = (0.0, 0.0);
    for f in ds.frames() {
        for p in f.keypoints.points() {
            sx += p[0] + p[1] * 2.0;
        }
        sv += f
            .velocities_rad_s
            .as_ref()
            .expect("velocities")
            .as_slice()
            .iter()
            .sum::<f64>();
    }
    assert_eq!(ds.frames().len(), 2132);
    assert_eq!(ds.node_frames().len(), 427);
    assert_eq!((drops.out_of_view, drops.below_table), (409, 459));
    assert!((sx - 14_082_092.603_250_19).abs() < 1e-5, "{sx}");
    assert!((sv - -33.755_423_999_999).abs() < 1e-9, "{sv}");
}

#[test]
fn small_collection_keeps_frames_and_subsamples_nodes() {
    let sim = SimCollect::small();
    let cfg = &sim.collect;
    let (ds, drops) = sim.run(|_, _| {}).expect("collects");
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
fn recorded_velocity_times_period_is_the_true_displacement_on_an_ideal_arm() {
    let (ds, _) = ideal().run(|_, _| {}).expect("collects");
    let (worst, exact) = label_error(&ds);
    assert!(worst < 1e-9, "worst label error {worst} rad");
    assert!((exact - 1.0).abs() < 1e-12);
}

#[test]
fn franka_rate_limits_bend_the_labels_only_at_turnarounds() {
    // The commanded velocity is the label (as the authors record it); the
    // rate-limited arm lags it where a joint reverses: the wrist (Panda
    // joint 6) turns from +1 to -1 rad/s at 20 rad/s^2 in about 0.1 s, so
    // the label of the frame pair around a reversal errs by up to
    // 2 v_max dt = 0.13 rad, and labels between turnarounds are exact.
    let (ds, _) = SimCollect::small().run(|_, _| {}).expect("collects");
    let (worst, exact) = label_error(&ds);
    assert!(worst > 1e-4, "the rate limiter should show at turnarounds");
    assert!(worst < 2.0 * 1.0 / 15.0, "worst label error {worst} rad");
    assert!(exact > 0.85, "only {exact} of consecutive labels exact");
}

#[test]
fn dead_reckoning_matches_the_joint_readout_on_an_ideal_arm() {
    let sim_cfg = SimConfig {
        dynamics: Dynamics::Ideal,
        ..SimConfig::default()
    };
    let reference = ideal();
    let (with_readout, _) = reference.run(|_, _| {}).expect("collects");
    let mut sim = SimPanda::new(sim_cfg).expect("valid");
    let start: Vec<f64> = reference
        .collect
        .sweep_ranges_rad
        .iter()
        .map(|r| r[0])
        .collect();
    sim.set_moving_joints(&start).expect("within limits");
    let record = RigRecord {
        description: "dead reckoning".into(),
        ..RigRecord::default()
    };
    let (dead, _) =
        collect(&mut sim, &start, &reference.collect, &record, |_, _| {}).expect("collects");
    // The dead-reckoned angles (start + sum of v dt) and the simulator's
    // encoders (1 kHz integration) agree to rounding, ~1e-15 rad. Where
    // that rounding straddles the end of a sweep range, one joint turns
    // around a frame earlier in one run than in the other, and its phase
    // stays one frame of motion apart from then on: at most about a pixel
    // (the elbow sweeps 0.09 rad/s, 6 mrad a frame). Before that point the
    // two runs are identical.
    assert_eq!(dead.frames().len(), with_readout.frames().len());
    let (mut differ, mut worst, mut first) = (0, 0.0_f64, None);
    for (a, b) in dead.frames().iter().zip(with_readout.frames()) {
        assert!(a.joints_rad.is_none(), "no read-out, no joint angles");
        assert_eq!(a.step, b.step);
        let d = a
            .keypoints
            .points()
            .zip(b.keypoints.points())
            .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
            .fold(0.0, f64::max);
        if d > 1e-6 {
            differ += 1;
            first.get_or_insert(a.step);
        }
        worst = worst.max(d);
    }
    assert!(worst < 2.0, "worst difference {worst} px");
    assert!(
        first.is_none_or(|s| s > 1_000),
        "diverged at frame {first:?}"
    );
    assert!(
        differ < dead.frames().len() * 2 / 3,
        "{differ} frames differ"
    );
    assert!(matches!(
        &dead.meta().source,
        DatasetSource::Collected {
            turnarounds: Turnarounds::DeadReckoning,
            ..
        }
    ));
    // Collection leaves the arm at rest.
    assert!(
        sim.ground_truth()
            .moving_qdot_rad_s
            .iter()
            .all(|v| *v == 0.0)
    );
    assert_eq!(sim.n_joints(), 3);
    assert_eq!(sim.image_size_px(), [640, 480]);
}

#[test]
fn a_start_outside_the_sweep_is_a_clear_error() {
    let reference = SimCollect::small();
    let mut sim = SimPanda::new(SimConfig::default()).expect("valid");
    let err = collect(
        &mut sim,
        &[0.0, 0.0, 0.0],
        &reference.collect,
        &RigRecord::default(),
        |_, _| {},
    )
    .expect_err("joint 4 cannot be at 0 rad")
    .to_string();
    assert!(err.contains("outside its sweep range"), "{err}");
}

#[test]
fn chained_pairs_match_ground_truth() {
    let (ds, _) = ideal().run(|_, _| {}).expect("collects");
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
    let (ds, _) = SimCollect::default().run(|_, _| {}).expect("collects");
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
    let mut cfg = SimCollect::small();
    cfg.sim.noise_px = 0.5;
    cfg.sim.seed = 3;
    let (a, _) = cfg.run(|_, _| {}).expect("collects");
    let (b, _) = cfg.run(|_, _| {}).expect("collects");
    assert_eq!(a.checksum(), b.checksum());
    let summary = DatasetSummary::of(&a);
    assert_eq!(summary.coverage.len(), 9);
    assert!(summary.coverage[8].cells_visited > summary.coverage[1].cells_visited);
    assert!(summary.to_string().contains("tool_tip"));
}

#[test]
fn bad_configs_are_clear_errors() {
    let mut cfg = SimCollect::small();
    cfg.collect.res = vec![10, 10];
    let err = cfg.run(|_, _| {}).expect_err("must fail").to_string();
    assert!(err.contains("res values"), "{err}");
    let mut cfg = SimCollect::small();
    cfg.collect.sweep_ranges_rad[1] = [0.0, 1.0];
    let err = cfg.run(|_, _| {}).expect_err("must fail").to_string();
    assert!(err.contains("Panda joint 4"), "{err}");
    let mut cfg = SimCollect::small();
    cfg.collect.table_row_px = -1.0;
    let err = cfg.run(|_, _| {}).expect_err("must fail").to_string();
    assert!(err.contains("dropped"), "{err}");
    let mut cfg = SimCollect::small();
    cfg.collect.v_max_rad_s = 5.0;
    let err = cfg.run(|_, _| {}).expect_err("must fail").to_string();
    assert!(err.contains("exceeds the robot's limit"), "{err}");
}

#[test]
fn the_summary_measures_label_noise_and_the_paper_arm_adds_to_it() {
    let noise = |c: SimCollect| {
        let (ds, _) = c.run(|_, _| {}).expect("collects");
        let text = DatasetSummary::of(&ds).to_string();
        assert!(text.contains("label noise, commanded - executed"), "{text}");
        sampler_dataset::LabelNoise::of(&ds).expect("joint angles recorded")
    };
    let exact = noise(ideal());
    assert!(exact.rms_rad.iter().all(|e| *e < 1e-9), "{exact:?}");
    assert!(
        exact.executed_rms_rad.iter().all(|e| *e > 1e-3),
        "{exact:?}"
    );
    let limits = noise(SimCollect::small());
    let mut lagging = SimCollect::small();
    lagging.sim = kspace_sim::panda::SimProfile::Paper.apply(lagging.sim);
    let paper = noise(lagging);
    eprintln!("limits {limits:?}\npaper {paper:?}");
    let total = |n: &sampler_dataset::LabelNoise| n.rms_rad.iter().sum::<f64>();
    assert!(total(&limits) > 1e-4, "{limits:?}");
    assert!(
        total(&paper) > 1.2 * total(&limits),
        "{paper:?} vs {limits:?}"
    );
}

#[test]
fn executed_labels_are_the_joint_angles_differences() {
    let executed = PairConfig {
        labels: sampler_dataset::Labels::Executed,
        ..PairConfig::default()
    };
    // On an exact arm both labels agree, pair for pair.
    let (ds, _) = ideal().run(|_, _| {}).expect("collects");
    let (c, e) = (
        training_pairs(&ds, &PairConfig::default()).expect("pairs"),
        training_pairs(&ds, &executed).expect("pairs"),
    );
    assert_eq!(c.len(), e.len());
    for (c, e) in c.iter().zip(&e) {
        assert_eq!((c.from, c.to), (e.from, e.to));
        for (a, b) in c.displacement_rad.iter().zip(&e.displacement_rad) {
            assert!((a - b).abs() < 1e-6, "{c:?} vs {e:?}");
        }
    }
    // On the paper's lagging arm they differ, and the executed ones are
    // what the joint angles say.
    let mut lagging = SimCollect::small();
    lagging.sim = kspace_sim::panda::SimProfile::Paper.apply(lagging.sim);
    let (ds, _) = lagging.run(|_, _| {}).expect("collects");
    let (c, e) = (
        training_pairs(&ds, &PairConfig::default()).expect("pairs"),
        training_pairs(&ds, &executed).expect("pairs"),
    );
    let moving = &ds.meta().moving_joints;
    let mut differ = 0;
    for (c, e) in c.iter().zip(&e) {
        let q = |i: usize| ds.frames()[i].joints_rad.clone().expect("joints");
        let (a, b) = (q(e.from), q(e.to));
        // Reversed pairs swap from and to, so the difference is the same.
        for (k, &m) in moving.iter().enumerate() {
            let want = b.as_slice()[m] - a.as_slice()[m];
            assert!((e.displacement_rad[k] - want).abs() < 1e-12);
        }
        if (c.displacement_rad[2] - e.displacement_rad[2]).abs() > 1e-3 {
            differ += 1;
        }
    }
    assert!(
        differ > e.len() / 100,
        "{differ} of {} pairs differ",
        e.len()
    );
    // Without joint angles there are no executed labels.
    let frames = ds
        .frames()
        .iter()
        .cloned()
        .map(|mut f| {
            f.joints_rad = None;
            f
        })
        .collect();
    let bare = Dataset::new(ds.meta().clone(), frames, ds.node_frames().to_vec()).expect("valid");
    let err = training_pairs(&bare, &executed).expect_err("no joint angles");
    assert!(err.to_string().contains("executed labels need"), "{err}");
    assert!(training_pairs(&bare, &PairConfig::default()).is_ok());
}
