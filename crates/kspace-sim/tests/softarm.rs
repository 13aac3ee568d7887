//! The soft arm in MuJoCo: its mechanics against the closed-form
//! cantilever, the effects that make a hand-written model wrong (sag by
//! pose, coupled sections, tendon friction, lag), determinism, and the
//! velocity robot's contract.
#![cfg(feature = "softarm")]

use std::sync::Arc;

use kspace_sim::panda::judge::Body;
use kspace_sim::softarm::{SoftArm, SoftArmCollect, SoftArmConfig, SoftArmJudge, SoftArmSimConfig};
use kspace_types::{DeviceError, KeypointCamera, VelocityRobot};
use nalgebra::Point3;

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
    // The simulator writes the true inputs where a frame keeps joint
    // angles (benchmark ground truth); the sweep turned around by dead
    // reckoning of its commands, which the true inputs follow to within
    // the stream's smoothing.
    let start: Vec<f64> = SoftArmCollect::sweep_ranges(&SoftArmSimConfig::default())
        .iter()
        .map(|r| r[0])
        .collect();
    for f in frames {
        let truth = f.joints_rad.as_ref().expect("true inputs").as_slice();
        let commanded = f.commanded_rad.as_ref().expect("commanded").as_slice();
        for k in 0..3 {
            let dead_reckoned = start[k] + commanded[k];
            assert!(
                (truth[k] - dead_reckoned).abs() < 3e-3,
                "input {k} at {} s: true {} m, dead reckoned {dead_reckoned} m",
                f.t_secs,
                truth[k]
            );
        }
    }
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

/// A box with corners `lo` and `hi`, m.
fn block(name: &str, lo: [f64; 3], hi: [f64; 3]) -> Body {
    let corners: Vec<Point3<f64>> = (0..8)
        .map(|i| {
            let pick = |k: usize| if i >> k & 1 == 0 { lo[k] } else { hi[k] };
            Point3::new(pick(0), pick(1), pick(2))
        })
        .collect();
    Body::from_points(name, &corners).expect("a box")
}

#[test]
fn the_judge_measures_the_tube_against_bodies_and_the_table() {
    let judge = SoftArmJudge::new(
        vec![block("box", [0.1, -0.1, 0.3], [0.3, 0.1, 0.5])],
        Some(0.0),
    );
    // A tube of radius 0.02 m hanging along x = 0 from z = 1 to z = 0.4:
    // its lower piece passes the box's face 0.1 m away.
    let c = judge.clearance(
        &[[0.0, 0.0, 1.0], [0.0, 0.0, 0.7], [0.0, 0.0, 0.4]],
        &[0.02],
    );
    assert!(
        (c.distance_m - 0.08).abs() < 1e-6 && c.body == "box" && c.piece == 1,
        "{c:?}"
    );
    // Down to 1 cm above the table, thicker than that: on the table.
    let c = judge.clearance(&[[0.0, 0.0, 1.0], [-0.5, 0.0, 0.01]], &[0.02]);
    assert!(c.distance_m == 0.0 && c.body == "table", "{c:?}");
    // Through the box.
    let c = judge.clearance(&[[0.0, 0.0, 0.45], [0.2, 0.0, 0.45]], &[0.01]);
    assert!(c.distance_m == 0.0 && c.body == "box", "{c:?}");
}

#[test]
fn a_watched_arm_reports_when_its_tube_first_touches_a_body() {
    let mut arm = SoftArm::new(SoftArmSimConfig::default()).expect("an arm");
    arm.place(&[0.0; 3], 3.0).expect("placed");
    let tip = *arm.ground_truth().markers_m.last().expect("a tip");
    // A box 8 cm to the +x side of the hanging tip.
    let b = block(
        "box",
        [tip[0] + 0.08, -0.1, tip[2] - 0.1],
        [tip[0] + 0.3, 0.1, tip[2] + 0.1],
    );
    arm.watch(Arc::new(SoftArmJudge::new(vec![b], Some(0.0))));
    arm.advance(1.0).expect("holds");
    let seen = arm.watched().expect("watched").clone();
    assert!(seen.contact.is_none(), "{seen:?}");
    let tip_r = *arm.tube_radii_m().last().expect("radii");
    assert!(
        (seen.min_clearance.distance_m - (0.08 - tip_r)).abs() < 0.01,
        "{seen:?}"
    );
    assert!(
        seen.checks >= 500,
        "every 2 ms step checked: {}",
        seen.checks
    );
    // Bending every section towards +x swings the tip into it.
    let t0 = arm.time_secs();
    for _ in 0..80 {
        arm.command_velocity(&[0.01; 3], 0.05).expect("moves");
    }
    arm.stop().expect("stops");
    let seen = arm.watched().expect("watched");
    let contact = seen.contact.as_ref().expect("the tube touched the box");
    assert!(contact.t_secs > t0 && contact.body == "box", "{contact:?}");
    assert_eq!(seen.min_clearance.distance_m, 0.0);
}
