//! The error type of `lazy-prm`.

use std::path::PathBuf;

use kspace_types::{BoxError, MetricError};

/// Why no path exists.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum NoPathReason {
    /// The start state itself collides.
    StartInCollision,
    /// The goal state itself collides.
    GoalInCollision,
    /// Start and goal lie in different components of the roadmap: no
    /// route exists even without obstacles.
    Disconnected,
    /// Routes exist, but every one crosses an obstacle.
    Blocked,
}

impl std::fmt::Display for NoPathReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::StartInCollision => "the start state is in collision",
            Self::GoalInCollision => "the goal state is in collision",
            Self::Disconnected => {
                "start and goal are not connected in the roadmap, even without obstacles"
            }
            Self::Blocked => "every route between start and goal is blocked by obstacles",
        })
    }
}

/// What can go wrong while building, querying or storing a roadmap.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PrmError {
    /// No collision-free path.
    #[error("no path: {reason} ({edges_checked} edges checked, {edges_invalidated} invalidated)")]
    NoPath {
        /// Why.
        reason: NoPathReason,
        /// Edge checks this query made.
        edges_checked: usize,
        /// Edges this query found in collision.
        edges_invalidated: usize,
    },
    /// The metric failed.
    #[error(transparent)]
    Metric(#[from] MetricError),
    /// The metric returned a negative or non-finite distance.
    #[error("{metric} metric returned distance {value} from node {from} to node {to}")]
    BadDistance {
        /// The metric's name.
        metric: String,
        /// The value.
        value: f64,
        /// From node.
        from: usize,
        /// To node.
        to: usize,
    },
    /// The collision checker failed.
    #[error("collision checker: {0}")]
    Checker(BoxError),
    /// A node id out of range.
    #[error("node {idx} does not exist (the roadmap has {n_nodes} nodes)")]
    NodeOutOfRange {
        /// The id given.
        idx: usize,
        /// Nodes in the roadmap.
        n_nodes: usize,
    },
    /// A state does not fit the roadmap.
    #[error("state has {found} keypoints, the roadmap's have {expected}")]
    KeypointCountMismatch {
        /// The roadmap's count.
        expected: usize,
        /// The state's count.
        found: usize,
    },
    /// Bad build parameters or an empty node set.
    #[error("cannot build roadmap: {0}")]
    Build(String),
    /// File I/O failed.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        cause: std::io::Error,
    },
    /// The file's header is wrong (truncated, another format or version, corrupt).
    #[error("{path}: {cause}")]
    Container {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        cause: kspace_types::container::ContainerError,
    },
    /// The file decodes to an inconsistent roadmap.
    #[error("{path}: corrupt roadmap: {reason}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is inconsistent.
        reason: String,
    },
}
