//! The soft arm servoed by the same adaptive controller as the Panda,
//! with no model of it: the Jacobian from the inputs to the markers is
//! estimated online, as on the Panda; and its whole pipeline, planned
//! around an obstacle and judged in 3-D.
#![cfg(feature = "softarm")]

use std::sync::Arc;

use collision_polygon::{CheckMode, PolygonChecker, Scene};
use kspace_sim::softarm::{SoftArm, SoftArmCollect, SoftArmJudge, SoftArmSimConfig};
use kspace_study::sim_run::obstacle_bodies;
use kspace_study::softarm_run::servo_config;
use kspace_types::{ImageState, KeypointCamera};
use lazy_prm::{BuildConfig, Endpoint, Roadmap};
use metric_image::{ImageExactKnn, ImageMetric};
use servo_adaptive::follow_path;

/// The markers the camera sees with the arm settled at `inputs`, and its
/// tip in the world.
fn seen_at(inputs: &[f64]) -> (ImageState, [f64; 3]) {
    let mut arm = SoftArm::new(SoftArmSimConfig::default()).expect("an arm");
    arm.place(inputs, 6.0).expect("placed");
    let seen = arm
        .capture()
        .expect("a frame")
        .complete_state()
        .expect("every marker");
    let tip = *arm.ground_truth().markers_m.last().expect("a tip");
    (seen, tip)
}

#[test]
fn the_adaptive_servo_drives_the_soft_arm_to_what_it_saw() {
    // A path of three waypoints, as a roadmap would give: the markers at
    // three poses on the way to the goal.
    let goal_inputs = [0.018, -0.012, 0.02];
    let path: Vec<ImageState> = [1.0 / 3.0, 2.0 / 3.0, 1.0]
        .iter()
        .map(|f| seen_at(&goal_inputs.map(|g| g * f)).0)
        .collect();
    let (_, goal_tip) = seen_at(&goal_inputs);
    let cfg = servo_config();
    let mut arm = SoftArm::new(SoftArmSimConfig {
        noise_px: 0.5,
        seed: 3,
        ..SoftArmSimConfig::default()
    })
    .expect("an arm");
    arm.place(&[0.0; 3], 6.0).expect("placed");
    let log = follow_path(&mut arm, &path, &cfg, |_, _| Ok(()))
        .unwrap_or_else(|f| panic!("the servo failed: {f} after {} steps", f.log.steps.len()));
    assert_eq!(log.reached_secs.len(), path.len(), "every waypoint reached");
    let last = log.steps.last().expect("steps");
    assert!(
        last.error_px < cfg.goal_tolerance_px,
        "{} px",
        last.error_px
    );
    let tip = *arm.ground_truth().markers_m.last().expect("a tip");
    let miss = ((tip[0] - goal_tip[0]).powi(2) + (tip[2] - goal_tip[2]).powi(2)).sqrt();
    assert!(miss < 0.02, "the tip ended {miss} m from the goal's");
}

/// The soft arm's whole pipeline in the library, with its ground truth
/// apart: a small sweep without encoders, the image roadmap, a plan around
/// an obstacle put where the obstacle-free plan passed, the arm placed at
/// the start node's true inputs, the servo along the plan, and the 3-D
/// judge watching the true tube against the obstacle's body at every
/// physics step.
#[test]
fn the_soft_arm_plans_around_an_obstacle_and_servos_clear_of_it() {
    let (ds, _) = SoftArmCollect::small().run(|_, _| {}).expect("collects");
    let nodes = ds.node_samples();
    let rm = Roadmap::build(nodes, &ImageMetric, &ImageExactKnn, BuildConfig::default())
        .expect("a roadmap");
    let plan = |scene: &Scene, goal: usize| {
        let checker = PolygonChecker::new(scene, CheckMode::Swept).expect("a checker");
        rm.query(
            &Endpoint::Node(0),
            &Endpoint::Node(goal),
            &ImageMetric,
            &checker,
            &mut rm.edge_cache(),
        )
    };
    // The goal: the node whose tip lies furthest from the start's.
    let tip = |i: usize| rm.nodes()[i].image.point(6);
    let goal = (1..rm.n_nodes())
        .max_by(|&a, &b| {
            let d = |i: usize| (tip(i)[0] - tip(0)[0]).hypot(tip(i)[1] - tip(0)[1]);
            d(a).total_cmp(&d(b))
        })
        .expect("nodes");
    let free = plan(&Scene::empty([640, 480]), goal).expect("an obstacle-free plan");
    // A disc on the free plan's way: at the tip of the waypoint nearest
    // the middle whose disc leaves the start and the goal clear and still
    // lets a plan round it.
    let disc = |at: [f64; 2]| {
        Scene::from_json(&format!(
            r#"{{"image_size": [640, 480], "safety_margin_px": 12,
                "obstacles": [{{"type": "circle", "center": [{}, {}], "radius": 10}}]}}"#,
            at[0], at[1]
        ))
        .expect("a scene")
    };
    let n = free.states.len();
    let mut order: Vec<usize> = (1..n - 1).collect();
    order.sort_by_key(|&i| (2 * i).abs_diff(n));
    let (centre, scene, path) = order
        .iter()
        .map(|&i| free.states[i].image.point(6))
        .find_map(|at| {
            let scene = disc(at);
            plan(&scene, goal).ok().map(|path| (at, scene, path))
        })
        .expect("a disc on the way that a plan goes round");
    assert!(path.cost > free.cost, "the plan goes round the disc");
    let waypoints: Vec<ImageState> = path.states.iter().map(|s| s.image.clone()).collect();

    let sim = SoftArmSimConfig {
        noise_px: 0.5,
        seed: 5,
        ..SoftArmSimConfig::default()
    };
    let bodies = obstacle_bodies(&scene, &sim.camera).expect("the disc's body");
    let mut arm = SoftArm::new(sim).expect("an arm");
    let start = path.states[0].joints_rad.as_ref().expect("true inputs");
    arm.place(start.as_slice(), 6.0).expect("placed");
    arm.watch(Arc::new(SoftArmJudge::new(bodies, Some(0.0))));
    let log = follow_path(&mut arm, &waypoints, &servo_config(), |_, _| Ok(()))
        .unwrap_or_else(|f| panic!("the servo failed: {f} after {} steps", f.log.steps.len()));
    assert_eq!(
        log.reached_secs.len(),
        waypoints.len(),
        "every waypoint reached"
    );
    let seen = arm.watched().expect("watched");
    assert!(
        seen.contact.is_none() && seen.min_clearance.distance_m > 0.0,
        "the true tube touched the disc's body: {seen:?}"
    );
    eprintln!(
        "disc at {centre:.0?} px; {} waypoints (free plan {n}) in {:.1} s, closest {:.1} mm ({} piece {})",
        waypoints.len(),
        log.steps.last().map_or(0.0, |s| s.t_secs),
        1e3 * seen.min_clearance.distance_m,
        seen.min_clearance.body,
        seen.min_clearance.piece
    );
}
