//! Scene files: the documented shape parses, bad obstacles are named.

use collision_polygon::{CollisionError, Scene, Shape};

const EXAMPLE: &str = r#"{"image_size": [640, 480], "safety_margin_px": 40, "obstacles": [
   {"type": "rectangle", "center": [320, 200], "size": [60, 40], "angle_deg": 0},
   {"type": "circle", "center": [100, 100], "radius": 20},
   {"type": "triangle", "points": [[400, 100], [450, 100], [425, 60]]},
   {"type": "polygon", "points": [[500, 300], [560, 300], [560, 360], [530, 330], [500, 360]], "margin_px": 10}]}"#;

#[test]
fn documented_example_parses() {
    let scene = Scene::from_json(EXAMPLE).expect("parses");
    assert_eq!(scene.obstacles.len(), 4);
    assert_eq!(scene.margin_of(0), 40.0);
    assert_eq!(scene.margin_of(3), 10.0);
    assert!(matches!(scene.obstacles[0].shape, Shape::Rectangle { .. }));
    let back = Scene::from_json(&scene.to_json()).expect("round trip");
    assert_eq!(back, scene);
}

#[test]
fn rectangle_angle_defaults_to_zero() {
    let s = Scene::from_json(r#"{"image_size": [640, 480], "safety_margin_px": 0, "obstacles": [{"type": "rectangle", "center": [1, 1], "size": [2, 2]}]}"#)
        .expect("parses");
    assert!(matches!(s.obstacles[0].shape, Shape::Rectangle { angle_deg, .. } if angle_deg == 0.0));
}

fn err(text: &str) -> String {
    Scene::from_json(text).expect_err("must fail").to_string()
}

#[test]
fn bad_obstacles_are_named() {
    let e = err(
        r#"{"image_size": [640, 480], "safety_margin_px": 40, "obstacles": [{"type": "hexagon", "center": [1, 1]}]}"#,
    );
    assert!(e.contains("hexagon"), "{e}");
    let e = err(
        r#"{"image_size": [640, 480], "safety_margin_px": 40, "obstacles": [
        {"type": "circle", "center": [1, 1], "radius": 3},
        {"type": "polygon", "points": [[0, 0], [10, 10], [10, 0], [0, 10]]}]}"#,
    );
    assert!(
        e.contains("obstacle 1 (polygon) is self-intersecting"),
        "{e}"
    );
    let e = err(r#"{"image_size": [640, 480], "safety_margin_px": -1, "obstacles": []}"#);
    assert!(e.contains("safety_margin_px -1"), "{e}");
    let e = err(
        r#"{"image_size": [640, 480], "safety_margin_px": 1, "obstacles": [{"type": "circle", "center": [1, 1], "radius": 3, "margin_px": -2}]}"#,
    );
    assert!(e.contains("obstacle 0 (circle): margin_px -2"), "{e}");
    let e = err(
        r#"{"image_size": [640, 480], "safety_margin_px": 1, "obstacles": [{"type": "triangle", "points": [[0, 0], [1, 1], [2, 2]]}]}"#,
    );
    assert!(e.contains("obstacle 0 (triangle) is degenerate"), "{e}");
    let e = err(
        r#"{"image_size": [640, 480], "safety_margin_px": 1, "obstacles": [{"type": "rectangle", "center": [0, 0], "size": [0, 5]}]}"#,
    );
    assert!(e.contains("size"), "{e}");
    assert!(matches!(
        Scene::from_json("{\"image_size\": [640,"),
        Err(CollisionError::Parse(_))
    ));
}

/// Sizes are bounded before anything grows with them: a 123-byte scene with
/// a huge `image_size` made `--png` allocate 6 GB, and a polygon's checks
/// grow with the square of its corners.
#[test]
fn sizes_are_bounded() {
    let e = err(r#"{"image_size": [100000, 100000], "safety_margin_px": 5, "obstacles": []}"#);
    assert!(e.contains("exceeds 8192 px"), "{e}");
    let ring = |n: usize| {
        let pts: Vec<String> = (0..n)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / n as f64;
                format!("[{}, {}]", 320.0 + 100.0 * a.cos(), 240.0 + 100.0 * a.sin())
            })
            .collect();
        format!(
            r#"{{"image_size": [640, 480], "safety_margin_px": 5, "obstacles": [{{"type": "polygon", "points": [{}]}}]}}"#,
            pts.join(", ")
        )
    };
    Scene::from_json(&ring(collision_polygon::MAX_POLYGON_POINTS)).expect("at the bound");
    let e = err(&ring(collision_polygon::MAX_POLYGON_POINTS + 1));
    assert!(e.contains("1025 points, at most 1024"), "{e}");
    let circle = r#"{"type": "circle", "center": [1, 1], "radius": 3}"#;
    let many = vec![circle; collision_polygon::MAX_OBSTACLES + 1].join(", ");
    let e = err(&format!(
        r#"{{"image_size": [640, 480], "safety_margin_px": 5, "obstacles": [{many}]}}"#
    ));
    assert!(e.contains("1025 obstacles"), "{e}");
}

/// A thick arm: each segment's radius adds to the margin for that segment
/// only, in states and in swept edges.
#[test]
fn body_radii_widen_each_segment_by_its_own_radius() {
    use collision_polygon::{CheckMode, PolygonChecker};
    use kspace_types::ImageState;
    let scene = Scene::from_json(
        r#"{"image_size": [640, 480], "safety_margin_px": 5, "obstacles": [
           {"type": "rectangle", "center": [100, 100], "size": [20, 20]}]}"#,
    )
    .expect("parses");
    // Two segments: (0,130)-(100,130) passes 20 px below the box's bottom
    // edge (y = 110); (100,130)-(200,130) too, but farther along x.
    let state = ImageState::new(&[[0.0, 130.0], [100.0, 130.0], [200.0, 130.0]]).expect("state");
    let thin = PolygonChecker::new(&scene, CheckMode::Swept).expect("checker");
    assert!(!thin.state_hits(&state, 0.0), "20 px > margin 5");
    let thick_first = thin
        .clone()
        .with_body_radii(vec![16.0, 0.0])
        .expect("radii");
    assert!(thick_first.state_hits(&state, 0.0), "5 + 16 > 20");
    let thick_second = thin
        .clone()
        .with_body_radii(vec![0.0, 16.0])
        .expect("radii");
    // The second segment starts at x = 100, under the box: 20 px away too.
    assert!(thick_second.state_hits(&state, 0.0));
    let thin_enough = thin
        .clone()
        .with_body_radii(vec![14.0, 14.0])
        .expect("radii");
    assert!(!thin_enough.state_hits(&state, 0.0), "5 + 14 < 20");
    // An edge sliding the chain 10 px further down stays clear of the
    // thin-enough arm, and one sliding it up into reach does not.
    let lower = ImageState::new(&[[0.0, 140.0], [100.0, 140.0], [200.0, 140.0]]).expect("state");
    let upper = ImageState::new(&[[0.0, 125.0], [100.0, 125.0], [200.0, 125.0]]).expect("state");
    assert!(thin_enough.edge_clear(&state, &lower).expect("edge"));
    assert!(!thin_enough.edge_clear(&state, &upper).expect("edge"));
    assert!(thin.edge_clear(&state, &upper).expect("edge"));
    assert!(thin.clone().with_body_radii(vec![f64::NAN]).is_err());
    assert!(thin.with_body_radii(vec![-1.0]).is_err());
}

/// Regression (hostile input round 2): a rectangle of size 1e-17, or one
/// centred at 1e308, reached parry2d and panicked inside its convex hull
/// (`plan` and `run` exited 101, the page answered 500). Such shapes are
/// refused when the scene is read, naming the obstacle.
#[test]
fn degenerate_and_far_obstacles_are_refused_before_the_geometry() {
    let scene = |obstacle: &str| {
        format!(
            r#"{{"image_size": [640, 480], "safety_margin_px": 10, "obstacles": [{obstacle}]}}"#
        )
    };
    for (obstacle, why) in [
        (
            r#"{"type": "rectangle", "center": [300, 200], "size": [1e-17, 1e-17]}"#,
            "degenerate",
        ),
        (
            r#"{"type": "rectangle", "center": [1e308, 200], "size": [40, 40]}"#,
            "beyond",
        ),
        (
            r#"{"type": "circle", "center": [300, 200], "radius": 1e-20}"#,
            "degenerate",
        ),
        (
            r#"{"type": "circle", "center": [300, 200], "radius": 1e300}"#,
            "larger than any image",
        ),
        (
            r#"{"type": "triangle", "points": [[1e307, 0], [0, 1e307], [0, 0]]}"#,
            "beyond",
        ),
        (
            r#"{"type": "polygon", "points": [[10, 10], [10, 10], [60, 10], [10, 60]]}"#,
            "corners 0 and 1",
        ),
        (
            r#"{"type": "rectangle", "center": [300, 200], "size": [40, 40], "margin_px": 1e300}"#,
            "margin_px",
        ),
    ] {
        let e = err(&scene(obstacle));
        assert!(
            e.contains("obstacle 0") && e.contains(why),
            "{obstacle}: {e}"
        );
    }
}

/// Whatever a scene file holds, reading it and checking states and edges
/// against it either fails with an error or answers: it never panics.
mod no_panics {
    use collision_polygon::{CheckMode, PolygonChecker, Scene};
    use kspace_types::ImageState;
    use proptest::prelude::*;

    fn magnitude() -> impl Strategy<Value = f64> {
        prop_oneof![
            Just(0.0),
            Just(1e-300),
            Just(1e-17),
            Just(1e-3),
            Just(1.0),
            Just(300.0),
            Just(1e6),
            Just(1e7),
            Just(1e308),
            -1e6..1e6f64,
        ]
    }

    fn obstacle() -> impl Strategy<Value = String> {
        let p = || (magnitude(), magnitude());
        prop_oneof![
            (p(), p(), magnitude()).prop_map(|((x, y), (w, h), a)| format!(
                r#"{{"type": "rectangle", "center": [{x:e}, {y:e}], "size": [{w:e}, {h:e}], "angle_deg": {a:e}}}"#
            )),
            (p(), magnitude()).prop_map(|((x, y), r)| format!(
                r#"{{"type": "circle", "center": [{x:e}, {y:e}], "radius": {r:e}}}"#
            )),
            proptest::collection::vec(p(), 3..6).prop_map(|pts| {
                let pts: Vec<String> = pts.iter().map(|(x, y)| format!("[{x:e}, {y:e}]")).collect();
                format!(r#"{{"type": "polygon", "points": [{}]}}"#, pts.join(", "))
            }),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        #[test]
        fn hostile_scenes_are_refused_or_checked(o in obstacle(), margin in magnitude()) {
            let text = format!(
                r#"{{"image_size": [640, 480], "safety_margin_px": {margin:e}, "obstacles": [{o}]}}"#
            );
            let Ok(scene) = Scene::from_json(&text) else { return Ok(()) };
            let a = ImageState::new(&[[100.0, 400.0], [300.0, 200.0], [320.0, 100.0]]).expect("state");
            let b = ImageState::new(&[[100.0, 400.0], [350.0, 220.0], [420.0, 130.0]]).expect("state");
            for mode in [CheckMode::Swept, CheckMode::Segments] {
                let Ok(c) = PolygonChecker::new(&scene, mode) else { continue };
                let _ = c.state_hits(&a, 0.0);
                let _ = c.clearance_px(&a);
                let _ = c.edge_clear(&a, &b);
                let _ = c.nearest_obstacle([310.0, 210.0]);
            }
        }
    }
}
