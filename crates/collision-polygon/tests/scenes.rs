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
