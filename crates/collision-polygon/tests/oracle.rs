//! The checker against an independent oracle, on concave, rotated and
//! degenerate shapes: distances from densely sampled points of the arm's
//! chain, computed here with a winding-number inside test and plain
//! point-segment distances (none of the crate's own predicates), and the
//! two geometry kernels (parry2d's GJK and the crate's direct predicates)
//! against each other.

use collision_polygon::{CheckMode, Kernel, Obstacle, PolygonChecker, Scene, Shape};
use kspace_types::ImageState;
use proptest::prelude::*;

type P = [f64; 2];

// ----- the oracle: nothing from the crate -----

fn seg_dist(p: P, a: P, b: P) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 == 0.0 {
        0.0
    } else {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    };
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}

/// Winding number of the closed polygon around `p` (non-zero: inside).
fn winding(p: P, poly: &[P]) -> i32 {
    let mut w = 0;
    for k in 0..poly.len() {
        let (a, b) = (poly[k], poly[(k + 1) % poly.len()]);
        let side = (b[0] - a[0]) * (p[1] - a[1]) - (p[0] - a[0]) * (b[1] - a[1]);
        if a[1] <= p[1] {
            if b[1] > p[1] && side > 0.0 {
                w += 1;
            }
        } else if b[1] <= p[1] && side < 0.0 {
            w -= 1;
        }
    }
    w
}

/// The corners of a shape, computed here (a rotated rectangle's too).
fn corners(shape: &Shape) -> Option<Vec<P>> {
    match shape {
        Shape::Circle { .. } => None,
        Shape::Rectangle {
            center,
            size,
            angle_deg,
        } => {
            let a = angle_deg.to_radians();
            let (c, s) = (a.cos(), a.sin());
            Some(
                [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]
                    .iter()
                    .map(|[u, v]| {
                        let (x, y) = (u * size[0] / 2.0, v * size[1] / 2.0);
                        [center[0] + c * x - s * y, center[1] + s * x + c * y]
                    })
                    .collect(),
            )
        }
        Shape::Triangle { points } => Some(points.to_vec()),
        Shape::Polygon { points } => Some(points.clone()),
    }
}

/// The distance from `p` to the solid shape (0 inside).
fn oracle(p: P, shape: &Shape) -> f64 {
    match shape {
        Shape::Circle { center, radius } => {
            ((p[0] - center[0]).hypot(p[1] - center[1]) - radius).max(0.0)
        }
        other => {
            let poly = corners(other).expect("a polygon");
            if winding(p, &poly) != 0 {
                return 0.0;
            }
            (0..poly.len())
                .map(|k| seg_dist(p, poly[k], poly[(k + 1) % poly.len()]))
                .fold(f64::INFINITY, f64::min)
        }
    }
}

/// Sample points of the chain, at most `spacing` apart along each segment.
fn samples(chain: &[P], spacing: f64) -> Vec<P> {
    let mut out = vec![chain[0]];
    for w in chain.windows(2) {
        let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
        let n = (len / spacing).ceil().max(1.0) as usize;
        for k in 1..=n {
            let t = k as f64 / n as f64;
            out.push([
                w[0][0] + t * (w[1][0] - w[0][0]),
                w[0][1] + t * (w[1][1] - w[0][1]),
            ]);
        }
    }
    out
}

// ----- shapes and states -----

fn arb_point() -> impl Strategy<Value = P> {
    (0.0f64..640.0, 0.0f64..480.0).prop_map(|(x, y)| [x, y])
}

/// A star-shaped polygon: concave when the radii vary.
fn arb_concave() -> impl Strategy<Value = Shape> {
    (
        arb_point(),
        20.0f64..120.0,
        prop::collection::vec((0.0f64..1.0, 0.3f64..1.0), 5..12),
    )
        .prop_map(|(c, r, spokes)| {
            let n = spokes.len() as f64;
            let points = spokes
                .iter()
                .enumerate()
                .map(|(k, (jitter, scale))| {
                    let a = std::f64::consts::TAU * (k as f64 + 0.8 * jitter) / n;
                    [c[0] + r * scale * a.cos(), c[1] + r * scale * a.sin()]
                })
                .collect();
            Shape::Polygon { points }
        })
}

fn arb_shape() -> impl Strategy<Value = Shape> {
    prop_oneof![
        (arb_point(), 5.0f64..80.0).prop_map(|(center, radius)| Shape::Circle { center, radius }),
        (arb_point(), 2.0f64..150.0, 2.0f64..150.0, -180.0f64..180.0).prop_map(
            |(center, w, h, angle_deg)| {
                Shape::Rectangle {
                    center,
                    size: [w, h],
                    angle_deg,
                }
            }
        ),
        (arb_point(), arb_point(), arb_point())
            .prop_map(|(a, b, c)| Shape::Triangle { points: [a, b, c] }),
        arb_concave(),
    ]
}

/// A chain, sometimes degenerate: repeated keypoints (zero-length
/// segments) or all on one line.
fn arb_chain() -> impl Strategy<Value = Vec<P>> {
    (prop::collection::vec(arb_point(), 3..7), 0u8..4).prop_map(|(mut pts, kind)| {
        match kind {
            0 => pts[1] = pts[0],
            1 => {
                let (a, b) = (pts[0], pts[pts.len() - 1]);
                let n = pts.len() as f64 - 1.0;
                for (k, p) in pts.iter_mut().enumerate() {
                    let t = k as f64 / n;
                    *p = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
                }
            }
            _ => {}
        }
        pts
    })
}

fn checker(shape: &Shape, margin: f64, kernel: Kernel) -> Option<PolygonChecker> {
    let scene = Scene {
        image_size: [640, 480],
        safety_margin_px: margin,
        obstacles: vec![Obstacle {
            shape: shape.clone(),
            margin_px: None,
            name: None,
        }],
    };
    // Degenerate obstacles (collinear triangles, self-crossing stars) are
    // refused by the scene's validation: that is tested elsewhere.
    scene.validate().ok()?;
    Some(
        PolygonChecker::new(&scene, CheckMode::Swept)
            .expect("valid")
            .with_kernel(kernel),
    )
}

fn state(p: &[P]) -> ImageState {
    ImageState::new(p).expect("finite")
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    /// The state check and the clearance agree with the oracle up to the
    /// sampling's spacing, for both kernels.
    #[test]
    fn states_agree_with_the_oracle(shape in arb_shape(), chain in arb_chain(), margin in 0.0f64..40.0) {
        let spacing = 0.5;
        let truth = samples(&chain, spacing)
            .iter()
            .map(|&p| oracle(p, &shape))
            .fold(f64::INFINITY, f64::min);
        for kernel in [Kernel::Parry, Kernel::Direct] {
            let Some(c) = checker(&shape, margin, kernel) else { return Ok(()) };
            let s = state(&chain);
            let clearance = c.clearance_px(&s);
            // The sampled minimum is never below the true one, and at most
            // half a spacing above it.
            prop_assert!(clearance <= truth + 1e-6 && clearance >= truth - spacing / 2.0 - 1e-6,
                "{kernel:?}: clearance {clearance}, oracle {truth}");
            let hits = c.state_hits(&s, 0.0);
            if truth <= margin - 1e-6 {
                prop_assert!(hits, "{kernel:?}: a sampled point lies {truth} px from the obstacle, margin {margin}, yet clear");
            }
            if truth > margin + spacing / 2.0 + 1e-6 {
                prop_assert!(!hits, "{kernel:?}: every point lies at least {truth} px away, margin {margin}, yet hit");
            }
        }
    }

    /// Swept edges: every sampled intermediate pose within the margin puts
    /// the edge in collision (conservative), for both kernels.
    #[test]
    fn swept_edges_are_conservative_against_the_oracle(
        shape in arb_shape(),
        a in arb_chain(),
        moves in prop::collection::vec((-60.0f64..60.0, -60.0f64..60.0), 7),
        same in 0u8..5,
        margin in 0.0f64..30.0,
    ) {
        // Sometimes no motion at all (the hull is the chain itself).
        let b: Vec<P> = if same == 0 {
            a.clone()
        } else {
            a.iter().zip(&moves).map(|(p, d)| [p[0] + d.0, p[1] + d.1]).collect()
        };
        for kernel in [Kernel::Parry, Kernel::Direct] {
            let Some(c) = checker(&shape, margin, kernel) else { return Ok(()) };
            if c.edge_clear(&state(&a), &state(&b)).expect("same length") {
                for k in 0..=24 {
                    let t = f64::from(k) / 24.0;
                    let mid: Vec<P> = a.iter().zip(&b).map(|(p, q)| [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]).collect();
                    let d = samples(&mid, 1.0).iter().map(|&p| oracle(p, &shape)).fold(f64::INFINITY, f64::min);
                    prop_assert!(d > margin - 1e-6, "{kernel:?}: clear, yet at t = {t} the chain is {d} px from the obstacle (margin {margin})");
                }
            }
        }
    }

    /// The kernels agree: the same clearance (to 1e-6 px) and the same
    /// answer for every edge.
    #[test]
    fn the_kernels_agree(
        shape in arb_shape(),
        a in arb_chain(),
        moves in prop::collection::vec((-60.0f64..60.0, -60.0f64..60.0), 7),
        margin in 0.0f64..30.0,
    ) {
        let b: Vec<P> = a.iter().zip(&moves).map(|(p, d)| [p[0] + d.0, p[1] + d.1]).collect();
        let (Some(parry), Some(direct)) = (checker(&shape, margin, Kernel::Parry), checker(&shape, margin, Kernel::Direct)) else {
            return Ok(());
        };
        let (cp, cd) = (parry.clearance_px(&state(&a)), direct.clearance_px(&state(&a)));
        prop_assert!((cp - cd).abs() <= 1e-6 * (1.0 + cd), "clearance: parry {cp}, direct {cd}");
        prop_assert_eq!(
            parry.edge_clear(&state(&a), &state(&b)).expect("ok"),
            direct.edge_clear(&state(&a), &state(&b)).expect("ok"),
            "the kernels disagree on an edge"
        );
    }
}

#[test]
fn degenerate_obstacles_are_refused_not_checked() {
    for shape in [
        Shape::Triangle {
            points: [[0.0, 0.0], [10.0, 10.0], [20.0, 20.0]],
        },
        Shape::Polygon {
            points: vec![[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]],
        },
        Shape::Rectangle {
            center: [5.0, 5.0],
            size: [0.0, 10.0],
            angle_deg: 30.0,
        },
    ] {
        assert!(
            checker(&shape, 1.0, Kernel::Parry).is_none(),
            "{shape:?} was accepted"
        );
    }
}
