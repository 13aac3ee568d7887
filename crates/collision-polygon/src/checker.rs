//! [`PolygonChecker`]: edge and state collision checks against a scene's
//! inflated obstacles.

use kspace_types::{AsImageState, EdgeChecker, ImageState};
use parry2d_f64::math::{Isometry, Point};
use parry2d_f64::shape::{Ball, ConvexPolygon, Segment};

use crate::geometry::{self, P2};
use crate::{CollisionError, Scene, Shape};

/// Which geometry answers "how far is this region from that obstacle".
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Kernel {
    /// parry2d's GJK distance between the region (a point, a segment or a
    /// convex polygon) and each convex piece of the obstacle (a concave
    /// polygon's triangles; a disc exactly).
    #[default]
    Parry,
    /// The crate's own predicates: segment-segment distances and
    /// point-in-polygon tests on the outline. Exact for these shapes too;
    /// kept as a fast path (`docs/benchmarks.md`) and checked against
    /// parry2d by the property tests.
    Direct,
}

/// How an edge between two image states is tested.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CheckMode {
    /// The region swept by every body segment (the convex hull of
    /// `A_i, A_i+1, B_i, B_i+1`, which is the paper's quadrilateral when it
    /// is convex and contains it otherwise). Conservative: any intermediate
    /// segment of the straight-line motion that touches an inflated
    /// obstacle puts the edge in collision.
    #[default]
    Swept,
    /// The authors' cheaper test: only the segments of each state and the
    /// segments joining corresponding keypoints. **Weaker**: it misses an
    /// obstacle that lies inside the swept region but touches none of those
    /// segments.
    Segments,
}

#[derive(Debug, Clone)]
pub(crate) enum Geometry {
    Circle { center: P2, radius: f64 },
    Polygon(Vec<P2>),
}

/// An obstacle as parry2d sees it: a disc, or convex pieces that cover
/// exactly the polygon, each with its bounding box.
#[derive(Clone)]
enum Solid {
    Disc { center: P2, radius: f64 },
    Pieces(Vec<(ConvexPolygon, [f64; 4])>),
}

impl std::fmt::Debug for Solid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Disc { center, radius } => write!(f, "Disc({center:?}, {radius})"),
            Self::Pieces(p) => write!(f, "Pieces({})", p.len()),
        }
    }
}

fn bbox_of(points: &[P2]) -> [f64; 4] {
    points.iter().fold(
        [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ],
        |b, p| {
            [
                b[0].min(p[0]),
                b[1].min(p[1]),
                b[2].max(p[0]),
                b[3].max(p[1]),
            ]
        },
    )
}

fn pt(p: P2) -> Point<f64> {
    Point::new(p[0], p[1])
}

impl Solid {
    fn of(shape: &Shape) -> Self {
        match shape {
            Shape::Circle { center, radius } => Self::Disc {
                center: *center,
                radius: *radius,
            },
            // A polygon's own outline when convex, else its triangles.
            other => Self::Pieces(
                other
                    .convex_pieces()
                    .iter()
                    .filter_map(|piece| {
                        let pts: Vec<Point<f64>> = piece.iter().map(|&p| pt(p)).collect();
                        ConvexPolygon::from_convex_hull(&pts).map(|c| (c, bbox_of(piece)))
                    })
                    .collect(),
            ),
        }
    }
}

/// A region to test (a chain segment, a swept hull) as a parry2d shape.
enum Probe {
    Point(P2),
    Segment(Segment),
    Convex(ConvexPolygon),
}

impl Probe {
    fn of(region: &[P2]) -> Self {
        match region {
            [] => Self::Point([f64::NAN, f64::NAN]),
            [p] => Self::Point(*p),
            [a, b] => Self::Segment(Segment::new(pt(*a), pt(*b))),
            many => {
                let pts: Vec<Point<f64>> = many.iter().map(|&p| pt(p)).collect();
                // The callers' regions are convex hulls already
                // (counter-clockwise in a y-up frame, as parry2d wants).
                let convex = if geometry::is_convex(many) && geometry::signed_area2(many) > 0.0 {
                    ConvexPolygon::from_convex_polyline(pts)
                } else {
                    ConvexPolygon::from_convex_hull(&pts)
                };
                match convex {
                    Some(c) => Self::Convex(c),
                    None => {
                        // Collinear: the segment between the extremes.
                        let hull = geometry::convex_hull(many);
                        match hull.as_slice() {
                            [a, .., b] => Self::Segment(Segment::new(pt(*a), pt(*b))),
                            [a] => Self::Point(*a),
                            [] => Self::Point([f64::NAN, f64::NAN]),
                        }
                    }
                }
            }
        }
    }

    /// The distance to `other` placed at `at` (GJK); an unsupported pair,
    /// which these shapes never are, counts as touching (fail safe).
    fn distance(&self, at: &Isometry<f64>, other: &dyn parry2d_f64::shape::Shape) -> f64 {
        let id = Isometry::identity();
        let d = match self {
            Self::Point(p) => parry2d_f64::query::distance(
                &Isometry::translation(p[0], p[1]),
                &Ball::new(0.0),
                at,
                other,
            ),
            Self::Segment(s) => parry2d_f64::query::distance(&id, s, at, other),
            Self::Convex(c) => parry2d_f64::query::distance(&id, c, at, other),
        };
        d.ok().filter(|d| !d.is_nan()).unwrap_or(0.0)
    }
}

#[derive(Debug, Clone)]
struct Inflated {
    geometry: Geometry,
    solid: Solid,
    margin_px: f64,
    /// Bounding box grown by the margin: min x, min y, max x, max y.
    bbox: [f64; 4],
}

impl Inflated {
    /// Distance from the region (boundary points, as in
    /// [`geometry::region_distance`]) to the obstacle itself, by `kernel`.
    /// With `stop`, only whether it is within `stop` counts: pieces whose
    /// bounding box lies farther are skipped and the search ends at the
    /// first piece within it (the answer is then at most `stop`, not always
    /// the least distance; above `stop` when none is within).
    fn distance_by(&self, region: &[P2], kernel: Kernel, stop: Option<f64>) -> f64 {
        match (kernel, &self.geometry, &self.solid) {
            (Kernel::Direct, Geometry::Circle { center, radius }, _) => {
                (geometry::point_region_distance(*center, region) - radius).max(0.0)
            }
            (Kernel::Direct, Geometry::Polygon(poly), _) => geometry::region_distance(region, poly),
            (Kernel::Parry, _, Solid::Disc { center, radius }) => Probe::of(region).distance(
                &Isometry::translation(center[0], center[1]),
                &Ball::new(*radius),
            ),
            (Kernel::Parry, _, Solid::Pieces(pieces)) => {
                let probe = Probe::of(region);
                let r = bbox_of(region);
                let id = Isometry::identity();
                let mut best = f64::INFINITY;
                for (piece, b) in pieces {
                    // A gap between the boxes is a lower bound on the distance.
                    let gap_x = (b[0] - r[2]).max(r[0] - b[2]).max(0.0);
                    let gap_y = (b[1] - r[3]).max(r[1] - b[3]).max(0.0);
                    if gap_x.hypot(gap_y) > stop.unwrap_or(best).min(best) {
                        continue;
                    }
                    best = best.min(probe.distance(&id, piece));
                    if stop.is_some_and(|s| best <= s) {
                        break;
                    }
                }
                best
            }
        }
    }

    /// The least distance from the region to the obstacle.
    fn distance(&self, region: &[P2], kernel: Kernel) -> f64 {
        self.distance_by(region, kernel, None)
    }

    fn hits(&self, region: &[P2], extra_margin_px: f64, kernel: Kernel) -> bool {
        let m = extra_margin_px;
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in region {
            lo = [lo[0].min(p[0]), lo[1].min(p[1])];
            hi = [hi[0].max(p[0]), hi[1].max(p[1])];
        }
        if hi[0] < self.bbox[0] - m
            || hi[1] < self.bbox[1] - m
            || lo[0] > self.bbox[2] + m
            || lo[1] > self.bbox[3] + m
        {
            return false;
        }
        let threshold = self.margin_px + m;
        self.distance_by(region, kernel, Some(threshold)) <= threshold
    }
}

/// The chain's segments, point pairs, straight from its flat coordinates.
fn segments(state: &ImageState) -> impl Iterator<Item = [P2; 2]> + '_ {
    state
        .as_flat()
        .windows(4)
        .step_by(2)
        .map(|w| [[w[0], w[1]], [w[2], w[3]]])
}

/// Checks image states and edges against a scene's obstacles, each grown by
/// its margin (a round offset). Touching counts as collision.
#[derive(Debug, Clone)]
pub struct PolygonChecker {
    obstacles: Vec<Inflated>,
    mode: CheckMode,
    kernel: Kernel,
    /// The arm's half-width around each segment of the chain, pixels
    /// (empty: a chain of zero width).
    body_radii_px: Vec<f64>,
}

impl PolygonChecker {
    /// A checker for a validated scene.
    ///
    /// # Errors
    /// [`CollisionError::InvalidScene`] when the scene does not validate.
    pub fn new(scene: &Scene, mode: CheckMode) -> Result<Self, CollisionError> {
        scene.validate()?;
        let obstacles = scene
            .obstacles
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let margin_px = scene.margin_of(i);
                let (geometry, bbox) = match &o.shape {
                    Shape::Circle { center, radius } => (
                        Geometry::Circle {
                            center: *center,
                            radius: *radius,
                        },
                        [
                            center[0] - radius,
                            center[1] - radius,
                            center[0] + radius,
                            center[1] + radius,
                        ],
                    ),
                    other => {
                        let poly = other
                            .outline()
                            .expect("every non-circle shape has an outline");
                        let bbox = bbox_of(&poly);
                        (Geometry::Polygon(poly), bbox)
                    }
                };
                let bbox = [
                    bbox[0] - margin_px,
                    bbox[1] - margin_px,
                    bbox[2] + margin_px,
                    bbox[3] + margin_px,
                ];
                Inflated {
                    geometry,
                    solid: Solid::of(&o.shape),
                    margin_px,
                    bbox,
                }
            })
            .collect();
        Ok(Self {
            obstacles,
            mode,
            kernel: Kernel::default(),
            body_radii_px: Vec::new(),
        })
    }

    /// The same checker answering with another geometry [`Kernel`] (for
    /// comparing them; both are exact on these shapes).
    pub fn with_kernel(mut self, kernel: Kernel) -> Self {
        self.kernel = kernel;
        self
    }

    /// The geometry kernel in use.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// The same checker for an arm that is not a thin chain: segment `i`
    /// (between keypoints `i` and `i + 1`) is a capsule of radius
    /// `radii_px[i]`, so every obstacle grows by its margin plus that
    /// radius for that segment. Measure the radii from pictures of the arm
    /// ([`crate::body_radii_from_mask`]).
    ///
    /// # Errors
    /// [`CollisionError::InvalidScene`] for a negative or non-finite radius.
    pub fn with_body_radii(mut self, radii_px: Vec<f64>) -> Result<Self, CollisionError> {
        if let Some(r) = radii_px.iter().find(|r| !(r.is_finite() && **r >= 0.0)) {
            return Err(CollisionError::InvalidScene(format!(
                "body radius {r} px: radii must be finite and at least 0"
            )));
        }
        self.body_radii_px = radii_px;
        Ok(self)
    }

    /// Checks the body radii against a chain of `n_keypoints` keypoints:
    /// none (a thin chain), or one radius for each of its `n_keypoints - 1`
    /// segments.
    ///
    /// # Errors
    /// [`CollisionError::InvalidScene`] naming both counts.
    pub fn check_chain(&self, n_keypoints: usize) -> Result<(), CollisionError> {
        let n = self.body_radii_px.len();
        if n != 0 && n + 1 != n_keypoints {
            return Err(CollisionError::InvalidScene(format!(
                "{n} body radii for a chain of {n_keypoints} keypoints: give one radius per segment ({}), or none",
                n_keypoints.saturating_sub(1)
            )));
        }
        Ok(())
    }

    /// The body radii (empty for a thin chain).
    pub fn body_radii_px(&self) -> &[f64] {
        &self.body_radii_px
    }

    /// Segment `i`'s radius (0 past the given radii).
    fn radius(&self, i: usize) -> f64 {
        self.body_radii_px.get(i).copied().unwrap_or(0.0)
    }

    /// The edge-test mode.
    pub fn mode(&self) -> CheckMode {
        self.mode
    }

    /// Number of obstacles.
    pub fn n_obstacles(&self) -> usize {
        self.obstacles.len()
    }

    /// Whether the body (the chain of segments) at `state` touches an
    /// obstacle grown by its margin plus `extra_margin_px` (use a negative
    /// `-margin` to test against the bare obstacles).
    pub fn state_hits(&self, state: &ImageState, extra_margin_px: f64) -> bool {
        // The segments straight from the flat coordinates: no allocation
        // (a query checks a thousand states).
        segments(state).enumerate().any(|(i, seg)| {
            let m = extra_margin_px + self.radius(i);
            self.obstacles.iter().any(|o| o.hits(&seg, m, self.kernel))
        })
    }

    /// Whether the body at `state` touches a bare (uninflated) obstacle.
    pub fn state_hits_bare(&self, state: &ImageState) -> bool {
        segments(state).any(|seg| {
            self.obstacles
                .iter()
                .any(|o| o.hits(&seg, -o.margin_px, self.kernel))
        })
    }

    /// The smallest distance from the body at `state` to any bare obstacle,
    /// pixels (infinite without obstacles).
    pub fn clearance_px(&self, state: &ImageState) -> f64 {
        let pts: Vec<P2> = state.points().collect();
        pts.windows(2)
            .flat_map(|seg| {
                self.obstacles
                    .iter()
                    .map(move |o| o.distance(seg, self.kernel))
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// The nearest bare obstacle to `point_px`: its distance (0 inside) and
    /// the unit direction from the obstacle to the point, for potential
    /// fields. `None` without obstacles.
    pub fn nearest_obstacle(&self, point_px: P2) -> Option<(f64, P2)> {
        let unit = |v: P2| {
            let n = v[0].hypot(v[1]);
            if n > 0.0 {
                [v[0] / n, v[1] / n]
            } else {
                [1.0, 0.0]
            }
        };
        self.obstacles
            .iter()
            .map(|o| match &o.geometry {
                Geometry::Circle { center, radius } => {
                    let v = geometry::sub(point_px, *center);
                    ((v[0].hypot(v[1]) - radius).max(0.0), unit(v))
                }
                Geometry::Polygon(poly) => {
                    if geometry::point_in_polygon(point_px, poly) {
                        let n = poly.len() as f64;
                        let c = poly
                            .iter()
                            .fold([0.0, 0.0], |a, p| [a[0] + p[0] / n, a[1] + p[1] / n]);
                        (0.0, unit(geometry::sub(point_px, c)))
                    } else {
                        let q = geometry::edges(poly)
                            .map(|(a, b)| geometry::closest_point_on_segment(point_px, a, b))
                            .min_by(|x, y| {
                                let dx = geometry::sub(point_px, *x);
                                let dy = geometry::sub(point_px, *y);
                                dx[0].hypot(dx[1]).total_cmp(&dy[0].hypot(dy[1]))
                            })
                            .expect("a polygon has edges");
                        let v = geometry::sub(point_px, q);
                        (v[0].hypot(v[1]), unit(v))
                    }
                }
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }

    /// Whether moving from `a` to `b` stays clear (see [`CheckMode`]).
    ///
    /// # Errors
    /// [`CollisionError::KeypointCountMismatch`] when the states differ in length.
    pub fn edge_clear(&self, a: &ImageState, b: &ImageState) -> Result<bool, CollisionError> {
        if a.n_keypoints() != b.n_keypoints() {
            return Err(CollisionError::KeypointCountMismatch {
                from: a.n_keypoints(),
                to: b.n_keypoints(),
            });
        }
        if self.obstacles.is_empty() {
            return Ok(true);
        }
        let n = a.n_keypoints();
        for i in 0..n - 1 {
            let (a0, a1, b0, b1) = (a.point(i), a.point(i + 1), b.point(i), b.point(i + 1));
            let hit = match self.mode {
                CheckMode::Swept => {
                    let hull = geometry::convex_hull(&[a0, a1, b1, b0]);
                    self.obstacles
                        .iter()
                        .any(|o| o.hits(&hull, self.radius(i), self.kernel))
                }
                CheckMode::Segments => {
                    let segs: [[P2; 2]; 3] = [[a0, a1], [b0, b1], [a0, b0]];
                    let last = i + 1 == n - 1;
                    segs.iter().chain(last.then_some([a1, b1]).iter()).any(|s| {
                        self.obstacles
                            .iter()
                            .any(|o| o.hits(s, self.radius(i), self.kernel))
                    })
                }
            };
            if hit {
                return Ok(false);
            }
        }
        Ok(true)
    }
}

impl<S: AsImageState> EdgeChecker<S> for PolygonChecker {
    type Error = CollisionError;

    fn state_free(&self, state: &S) -> Result<bool, CollisionError> {
        Ok(!self.state_hits(state.image_state(), 0.0))
    }

    fn edge_free(&self, from: &S, to: &S) -> Result<bool, CollisionError> {
        self.edge_clear(from.image_state(), to.image_state())
    }
}
