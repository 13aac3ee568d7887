//! The soft arm in MuJoCo: its mechanics against the closed-form
//! cantilever, the effects that make a hand-written model wrong (sag by
//! pose, coupled sections, tendon friction, lag), determinism, and the
//! velocity robot's contract.
#![cfg(feature = "softarm")]

use kspace_sim::softarm::{SoftArm, SoftArmCollect, SoftArmConfig, SoftArmSimConfig};
use kspace_types::{DeviceError, KeypointCamera, VelocityRobot};

/// The bare beam: no gravity, no tendons, one bending stiffness.
fn beam(ei: f64, segments_per_section: usize) -> SoftArmSimConfig {
    SoftArmSimConfig {
        arm: SoftArmConfig::bare_beam(ei, segments_per_section),
        ..SoftArmSimConfig::default()
    }
}

/// The tip's displacement from the mount's line (x), m.
fn tip_x(arm: &mut SoftArm) -> f64 {
    let t = arm.ground_truth();
    let tip = t.markers_m.last().expect("a tip marker");
    tip[0] - t.markers_m[0][0]
}

#[test]
fn a_tip_load_bends_it_as_the_closed_form_cantilever() {
    // Euler-Bernoulli: delta = P L^3 / (3 EI). The lumped chain (hinges
    // half a segment from either end) matches it to 1/(4 N^2) for small
    // loads; MuJoCo's answer must lie within 0.5 % of it (measured: 0.05 %
    // and 0.08 % at 24 segments, `examples/softarm_cantilever.rs`).
    let (ei, l) = (0.05, 0.6);
    for segments in [8, 16] {
        for ratio in [0.005, 0.02] {
            let p = ratio * 3.0 * ei / (l * l);
            let mut arm = SoftArm::new(beam(ei, segments)).expect("a beam");
            arm.set_tip_load([p, 0.0, 0.0]).expect("a load");
            arm.advance(30.0).expect("settles");
            let closed = p * l.powi(3) / (3.0 * ei);
            let got = tip_x(&mut arm);
            let err = (got - closed).abs() / closed;
            assert!(
                err < 0.005,
                "{} segments, load {p:.5} N: tip {got:.6} m against {closed:.6} m ({:.2} %)",
                3 * segments,
                100.0 * err
            );
        }
    }
}

#[test]
fn it_is_deterministic_for_a_seed() {
    let cfg = SoftArmSimConfig {
        noise_px: 0.5,
        seed: 11,
        ..SoftArmSimConfig::default()
    };
    let run = || {
        let mut arm = SoftArm::new(cfg.clone()).expect("an arm");
        let mut seen = Vec::new();
        for k in 0..40 {
            let u = 0.006 * (k as f64 * 0.3).sin();
            arm.command_velocity(&[u, -u, u / 2.0], 0.05)
                .expect("moves");
            seen.push(arm.capture().expect("a frame").keypoints_px);
        }
        (seen, arm.ground_truth().hinges_rad)
    };
    assert_eq!(run(), run());
}

/// The arm placed at `inputs` and settled, with or without gravity: its
/// markers.
fn settled(inputs: &[f64], gravity: bool, friction: f64) -> Vec<[f64; 3]> {
    let mut cfg = SoftArmSimConfig::default();
    cfg.arm.gravity = gravity;
    cfg.arm.tendon_friction_n = friction;
    let mut arm = SoftArm::new(cfg).expect("an arm");
    arm.place(inputs, 6.0).expect("placed");
    arm.ground_truth().markers_m
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn gravity_sags_it_by_its_pose() {
    // Hanging straight, gravity pulls along the tube; bent, it pulls the
    // tip down by centimetres.
    let sag = |inputs: &[f64]| {
        let on = settled(inputs, true, 0.0);
        let off = settled(inputs, false, 0.0);
        distance(*on.last().unwrap(), *off.last().unwrap())
    };
    let straight = sag(&[0.0, 0.0, 0.0]);
    let bent = sag(&[0.01, 0.01, 0.0]);
    assert!(straight < 0.002, "straight: {straight} m");
    assert!(bent > 0.02, "bent: {bent} m");
}

#[test]
fn bending_a_section_bends_the_ones_after_it_back() {
    // The later sections' tendons run through the first: bent, it pulls
    // them, and with their drives held they bend the other way.
    let mut cfg = SoftArmSimConfig::default();
    cfg.arm.gravity = false;
    let mut arm = SoftArm::new(cfg).expect("an arm");
    arm.place(&[0.02, 0.0, 0.0], 6.0).expect("placed");
    let hinges = arm.ground_truth().hinges_rad;
    let first: f64 = hinges[..8].iter().sum();
    let later: f64 = hinges[8..].iter().sum();
    assert!(first.abs() > 0.3, "the first section bent {first} rad");
    assert!(
        later * first < 0.0 && later.abs() > 0.3 * first.abs(),
        "the later sections bent {later} rad for the first's {first} rad"
    );
}

#[test]
fn the_drives_play_leaves_it_where_it_came_from() {
    // The same input approached from either side ends in two shapes with
    // the drives' play (backlash), in one without.
    let gap = |backlash: f64| {
        let approach = |from: f64| {
            let mut cfg = SoftArmSimConfig::default();
            cfg.arm.tendon_backlash_m = backlash;
            cfg.arm.tendon_friction_n = 0.0;
            let mut arm = SoftArm::new(cfg).expect("an arm");
            arm.place(&[from, 0.0, 0.0], 0.0).expect("placed");
            arm.advance(3.0).expect("settles");
            for _ in 0..100 {
                let v = if from > 0.01 { -0.01 } else { 0.01 };
                arm.command_velocity(&[v, 0.0, 0.0], 0.01).expect("moves");
            }
            arm.stop().expect("stops");
            arm.advance(6.0).expect("settles");
            let t = arm.ground_truth();
            assert!((t.inputs_m[0] - 0.01).abs() < 0.001, "{:?}", t.inputs_m);
            *t.markers_m.last().unwrap()
        };
        distance(approach(0.0), approach(0.02))
    };
    let with = gap(0.002);
    let without = gap(0.0);
    assert!(with > 0.005, "with play: {with} m");
    assert!(without < 0.0005, "without play: {without} m");
}

#[test]
fn the_arm_moves_on_after_its_inputs_stop() {
    let mut arm = SoftArm::new(SoftArmSimConfig::default()).expect("an arm");
    for _ in 0..20 {
        arm.command_velocity(&[0.01, 0.0, 0.0], 0.05)
            .expect("moves");
    }
    arm.stop().expect("stops");
    let at_stop = *arm.ground_truth().markers_m.last().unwrap();
    let inputs = arm.ground_truth().inputs_m;
    arm.advance(2.0).expect("waits");
    let later = arm.ground_truth();
    assert_eq!(later.inputs_m, inputs, "the inputs stay at rest");
    let moved = distance(at_stop, *later.markers_m.last().unwrap());
    assert!(moved > 0.003, "the tip moved {moved} m after the stop");
}

#[test]
fn commands_outside_the_limits_are_refused_and_a_silent_controller_stops_it() {
    let mut arm = SoftArm::new(SoftArmSimConfig::default()).expect("an arm");
    let v = arm.limits().velocity_rad_s()[0];
    for bad in [
        vec![v * 2.0, 0.0, 0.0],
        vec![f64::NAN, 0.0, 0.0],
        vec![0.0, 0.0],
    ] {
        assert!(matches!(
            arm.set_velocity_target(&bad),
            Err(DeviceError::CommandRefused(_))
        ));
    }
    assert!(arm.place(&[1.0, 0.0, 0.0], 0.1).is_err(), "out of range");
    arm.set_velocity_target(&[v, 0.0, 0.0]).expect("a target");
    arm.advance(3.0).expect("runs");
    // The watchdog (0.1 s) stopped the inputs long before the range's end.
    let moved = arm.ground_truth().inputs_m[0];
    assert!(moved > 0.0 && moved < 0.3 * arm.config().range_m, "{moved}");
}

#[test]
fn the_inputs_stay_within_their_range() {
    let mut arm = SoftArm::new(SoftArmSimConfig::default()).expect("an arm");
    let v = arm.limits().velocity_rad_s()[0];
    for _ in 0..300 {
        arm.command_velocity(&[v, -v, v], 0.02).expect("moves");
    }
    let r = arm.config().range_m;
    let inputs = arm.ground_truth().inputs_m;
    assert_eq!(inputs, vec![r, -r, r]);
}

#[test]
fn every_marker_is_seen_hanging_and_bent() {
    for inputs in [
        [0.0, 0.0, 0.0],
        [0.03, 0.03, 0.03],
        [-0.03, 0.0, 0.03],
        [0.03, -0.03, 0.0],
    ] {
        let mut cfg = SoftArmSimConfig::default();
        cfg.arm.tendon_friction_n = 0.0;
        let mut arm = SoftArm::new(cfg).expect("an arm");
        arm.place(&inputs, 4.0).expect("placed");
        let seen = arm.capture().expect("a frame");
        assert_eq!(seen.keypoints_px.len(), arm.config().arm.n_markers());
        assert!(
            seen.complete_state().is_some(),
            "{inputs:?}: {:?}",
            seen.keypoints_px
        );
    }
}

#[test]
fn a_bad_configuration_is_a_clear_error() {
    let mut cfg = SoftArmSimConfig::default();
    cfg.arm.marker_every = 5;
    let e = SoftArm::new(cfg).expect_err("5 does not divide 24");
    assert!(e.to_string().contains("marker_every"), "{e}");
    let mut cfg = SoftArmSimConfig::default();
    cfg.arm.bending_stiffness_nm2 = vec![0.1];
    assert!(SoftArm::new(cfg).is_err());
    let mut cfg = SoftArmSimConfig::default();
    cfg.arm.timestep_secs = f64::NAN;
    assert!(SoftArm::new(cfg).is_err());
}

#[test]
fn the_sweep_collects_without_encoders() {
    let run = || SoftArmCollect::small().run(|_, _| {}).expect("collects");
    let (ds, drops) = run();
    let frames = ds.frames();
    assert!(
        frames.len() > 1_000,
        "{} frames, {drops:?} dropped",
        frames.len()
    );
    assert!(
        frames.iter().all(|f| f.joints_rad.is_none()),
        "no joint angles"
    );
    assert_eq!(ds.meta().n_keypoints, 7);
    // The tip covers the sweep: across more than 150 px.
    let xs: Vec<f64> = frames
        .iter()
        .filter_map(|f| f.keypoints.points().last().map(|p| p[0]))
        .collect();
    let span =
        xs.iter().copied().fold(f64::MIN, f64::max) - xs.iter().copied().fold(f64::MAX, f64::min);
    assert!(span > 150.0, "the tip spans {span} px");
    // Deterministic.
    assert_eq!(run().0.checksum(), ds.checksum());
}
