//! Collision checking in image space, with no robot model: obstacles are
//! shapes drawn in the image and grown by a safety margin, and the robot is
//! the chain of segments between its keypoints.
//!
//! * [`Scene`]: rectangles (rotated too), circles, triangles and any simple
//!   polygon, each inflated by a round offset of `margin_px`; JSON in and out.
//! * [`PolygonChecker`]: implements [`kspace_types::EdgeChecker`]. An edge
//!   between image states A and B collides when, for some body segment
//!   `i`, the region swept by `A_i A_i+1` moving to `B_i B_i+1` comes within
//!   the margin of an obstacle ([`CheckMode::Swept`], conservative), or, in
//!   the authors' cheaper [`CheckMode::Segments`], when one of the state or
//!   correspondence segments does.
//!
//! # Behaviour
//! Distances come from parry2d ([`Kernel::Parry`], the default): GJK on
//! `f64` between the tested region (a point, a chain segment, or the convex
//! hull a segment sweeps) and each convex piece of the obstacle (a disc
//! exactly; a concave polygon's triangles, so it is solid), so "within the
//! margin" means the Minkowski sum of the obstacle and a disc of that
//! radius, to GJK's tolerance. [`Kernel::Direct`] gives the same answers
//! from the crate's own segment-segment and point-in-polygon predicates;
//! the property tests hold both against an independent oracle (dense
//! sampling with a winding-number test) and against each other. Touching
//! counts as collision.
//!
//! # Performance
//! One edge costs `(N - 1) x obstacles` hull-versus-obstacle tests behind a
//! bounding-box reject; see `docs/benchmarks.md`.

mod body;
mod checker;
pub mod detect;
pub mod geometry;
mod scene;

pub use body::body_radii_from_mask;
pub use checker::{CheckMode, Kernel, PolygonChecker};
pub use detect::{DetectConfig, DetectError, obstacles_from_difference};
pub use scene::{MAX_IMAGE_SIDE, MAX_OBSTACLES, MAX_POLYGON_POINTS, Obstacle, Scene, Shape};

/// What can go wrong with scenes and checks.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CollisionError {
    /// The scene file could not be read.
    #[error("cannot read scene: {0}")]
    Io(String),
    /// The JSON is malformed or names an unknown obstacle type.
    #[error("cannot parse scene: {0}")]
    Parse(String),
    /// A value in the scene is unusable.
    #[error("invalid scene: {0}")]
    InvalidScene(String),
    /// Two states of an edge have different keypoint counts.
    #[error("edge between states of {from} and {to} keypoints")]
    KeypointCountMismatch {
        /// Keypoints of the first state.
        from: usize,
        /// Keypoints of the second state.
        to: usize,
    },
}

impl CollisionError {
    fn in_file(self, path: &std::path::Path) -> Self {
        match self {
            Self::Parse(m) => Self::Parse(format!("{}: {m}", path.display())),
            Self::InvalidScene(m) => Self::InvalidScene(format!("{}: {m}", path.display())),
            other => other,
        }
    }
}

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
