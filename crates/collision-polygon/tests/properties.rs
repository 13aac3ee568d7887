//! Properties of the edge check: symmetric, translation invariant,
//! monotone in the margin, the segment test never stricter than the swept
//! one. Conservative and exact against an independent oracle: `oracle.rs`.

use collision_polygon::{CheckMode, Obstacle, PolygonChecker, Scene, Shape};
use kspace_types::ImageState;
use proptest::prelude::*;

fn state(points: &[[f64; 2]]) -> ImageState {
    ImageState::new(points).expect("finite points")
}

fn scene_with(shape: Shape, margin: f64) -> Scene {
    Scene {
        image_size: [640, 480],
        safety_margin_px: margin,
        obstacles: vec![Obstacle {
            shape,
            margin_px: None,
            name: None,
        }],
    }
}

fn checker(shape: Shape, margin: f64) -> PolygonChecker {
    PolygonChecker::new(&scene_with(shape, margin), CheckMode::Swept).expect("valid scene")
}

fn shift(shape: &Shape, d: [f64; 2]) -> Shape {
    let mv = |p: [f64; 2]| [p[0] + d[0], p[1] + d[1]];
    match shape {
        Shape::Rectangle {
            center,
            size,
            angle_deg,
        } => Shape::Rectangle {
            center: mv(*center),
            size: *size,
            angle_deg: *angle_deg,
        },
        Shape::Circle { center, radius } => Shape::Circle {
            center: mv(*center),
            radius: *radius,
        },
        Shape::Triangle { points } => Shape::Triangle {
            points: points.map(mv),
        },
        Shape::Polygon { points } => Shape::Polygon {
            points: points.iter().copied().map(mv).collect(),
        },
    }
}

fn arb_point() -> impl Strategy<Value = [f64; 2]> {
    (0.0f64..640.0, 0.0f64..480.0).prop_map(|(x, y)| [x, y])
}

fn arb_states() -> impl Strategy<Value = (Vec<[f64; 2]>, Vec<[f64; 2]>)> {
    (3usize..6).prop_flat_map(|n| {
        (
            prop::collection::vec(arb_point(), n),
            prop::collection::vec(arb_point(), n),
        )
    })
}

fn arb_shape() -> impl Strategy<Value = Shape> {
    prop_oneof![
        (arb_point(), 5.0f64..80.0).prop_map(|(center, radius)| Shape::Circle { center, radius }),
        (arb_point(), 5.0f64..120.0, 5.0f64..120.0, -90.0f64..90.0).prop_map(
            |(center, w, h, angle_deg)| Shape::Rectangle {
                center,
                size: [w, h],
                angle_deg
            }
        ),
        (arb_point(), 10.0f64..80.0).prop_map(|(c, r)| Shape::Triangle {
            points: [[c[0] - r, c[1] + r], [c[0] + r, c[1] + r], [c[0], c[1] - r]]
        }),
        // A concave star: five spikes.
        (arb_point(), 20.0f64..90.0, 0.0f64..72.0).prop_map(|(c, r, turn)| Shape::Polygon {
            points: (0..10)
                .map(|k| {
                    let a = (f64::from(k) * 36.0 + turn).to_radians();
                    let r = if k % 2 == 0 { r } else { r * 0.4 };
                    [c[0] + r * a.cos(), c[1] + r * a.sin()]
                })
                .collect()
        }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn edge_check_is_symmetric((a, b) in arb_states(), shape in arb_shape(), margin in 0.0f64..40.0) {
        let c = checker(shape, margin);
        prop_assert_eq!(c.edge_clear(&state(&a), &state(&b)).expect("ok"), c.edge_clear(&state(&b), &state(&a)).expect("ok"));
    }

    #[test]
    fn more_margin_never_frees_an_edge((a, b) in arb_states(), shape in arb_shape(), m in 0.0f64..40.0, extra in 0.0f64..40.0) {
        let small = checker(shape.clone(), m).edge_clear(&state(&a), &state(&b)).expect("ok");
        let large = checker(shape, m + extra).edge_clear(&state(&a), &state(&b)).expect("ok");
        prop_assert!(small || !large, "a larger margin freed the edge");
    }

    #[test]
    fn translation_invariant((a, b) in arb_states(), shape in arb_shape(), margin in 0.0f64..40.0, d in (-50.0f64..50.0, -50.0f64..50.0)) {
        // Integer shifts keep the floating-point arithmetic exact enough.
        let d = [d.0.round(), d.1.round()];
        let mv = |s: &[[f64; 2]]| s.iter().map(|p| [p[0] + d[0], p[1] + d[1]]).collect::<Vec<_>>();
        let before = checker(shape.clone(), margin).edge_clear(&state(&a), &state(&b)).expect("ok");
        let after = checker(shift(&shape, d), margin).edge_clear(&state(&mv(&a)), &state(&mv(&b))).expect("ok");
        prop_assert_eq!(before, after);
    }

    #[test]
    fn segments_mode_never_stricter_than_swept((a, b) in arb_states(), shape in arb_shape(), margin in 0.0f64..40.0) {
        let scene = scene_with(shape, margin);
        let swept = PolygonChecker::new(&scene, CheckMode::Swept).expect("valid").edge_clear(&state(&a), &state(&b)).expect("ok");
        let segs = PolygonChecker::new(&scene, CheckMode::Segments).expect("valid").edge_clear(&state(&a), &state(&b)).expect("ok");
        prop_assert!(!swept || segs, "segments mode rejected an edge the swept test accepts");
    }
}

#[test]
fn segments_mode_misses_an_obstacle_inside_the_swept_region() {
    // A two-keypoint arm sweeping sideways over a small disc that sits in
    // the middle of the swept rectangle, away from every tested segment.
    let a = state(&[[100.0, 100.0], [100.0, 300.0]]);
    let b = state(&[[300.0, 100.0], [300.0, 300.0]]);
    let scene = scene_with(
        Shape::Circle {
            center: [200.0, 200.0],
            radius: 10.0,
        },
        5.0,
    );
    let swept = PolygonChecker::new(&scene, CheckMode::Swept).expect("valid");
    let segs = PolygonChecker::new(&scene, CheckMode::Segments).expect("valid");
    assert!(!swept.edge_clear(&a, &b).expect("ok"));
    assert!(segs.edge_clear(&a, &b).expect("ok"));
}

#[test]
fn margin_is_a_round_offset() {
    // A point-like arm segment near a square's corner: the inflated corner
    // is round, so a point at distance 14.1 from the corner diagonally is
    // clear at margin 14 and hit at margin 14.2.
    let sq = Shape::Rectangle {
        center: [100.0, 100.0],
        size: [20.0, 20.0],
        angle_deg: 0.0,
    };
    let s = state(&[[120.0, 120.0], [120.0, 120.0]]);
    let d = (10.0f64 * 10.0 * 2.0).sqrt();
    assert!(!checker(sq.clone(), d - 0.1).state_hits(&s, 0.0));
    assert!(checker(sq, d + 0.1).state_hits(&s, 0.0));
}

#[test]
fn mismatched_states_are_an_error() {
    let c = checker(
        Shape::Circle {
            center: [0.0, 0.0],
            radius: 1.0,
        },
        1.0,
    );
    assert!(
        c.edge_clear(
            &state(&[[0.0, 0.0], [1.0, 1.0]]),
            &state(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])
        )
        .is_err()
    );
}

#[test]
fn nearest_obstacle_gives_distance_and_outward_direction() {
    let c = checker(
        Shape::Rectangle {
            center: [100.0, 100.0],
            size: [20.0, 20.0],
            angle_deg: 0.0,
        },
        5.0,
    );
    let (d, n) = c.nearest_obstacle([130.0, 100.0]).expect("one obstacle");
    assert!((d - 20.0).abs() < 1e-9 && (n[0] - 1.0).abs() < 1e-9 && n[1].abs() < 1e-9);
    let (d, _) = c.nearest_obstacle([101.0, 99.0]).expect("one obstacle");
    assert_eq!(d, 0.0);
    let disc = checker(
        Shape::Circle {
            center: [0.0, 0.0],
            radius: 10.0,
        },
        0.0,
    );
    let (d, n) = disc.nearest_obstacle([0.0, 30.0]).expect("one obstacle");
    assert!((d - 20.0).abs() < 1e-9 && (n[1] - 1.0).abs() < 1e-9);
    let none = PolygonChecker::new(&Scene::empty([640, 480]), CheckMode::Swept).expect("valid");
    assert!(none.nearest_obstacle([1.0, 1.0]).is_none());
}
