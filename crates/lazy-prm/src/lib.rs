//! A lazy probabilistic roadmap, generic over the state, the metric and the
//! collision checker, so other projects can reuse it.
//!
//! * [`Roadmap::build`]: nodes joined to their k nearest neighbours (any
//!   [`kspace_types::KNearest`]), weighted by the metric; directed when the
//!   metric is not symmetric (the learned one).
//! * [`Roadmap::query`]: the paper's Lazy-PRM. Start and goal are dataset
//!   nodes or arbitrary states joined to their k nearest nodes; A* (with
//!   landmark lower bounds as heuristic, for any metric, and the metric
//!   itself when it is a true metric) finds a path; only its nodes and
//!   edges are checked; a node in collision is dropped with all its
//!   edges, an invalid edge alone, and the search repeats. Validity is cached per scene in an [`EdgeCache`],
//!   so one roadmap serves many queries and scenes without rebuilding.
//! * Persistence: a versioned, checksummed binary file and a JSON export of
//!   nodes and weighted edges.
//!
//! # Behaviour
//! The path returned is the shortest collision-free path in the roadmap:
//! the same cost as checking every edge first and running Dijkstra (tested
//! on random cases). Ties are broken by node index, so queries are
//! deterministic.

mod error;
mod io;
mod landmarks;
mod path_file;
mod query;
mod roadmap;

pub use error::{NoPathReason, PrmError};
pub use io::{RoadmapInfo, roadmap_json_schema};
pub use path_file::{MAX_WAYPOINTS, PathFile, Waypoint};
pub use query::{EdgeCache, Endpoint, JoinSide, PathResult, PathStep};
pub use roadmap::{
    BuildConfig, DEFAULT_LANDMARKS, MAX_LANDMARKS, Roadmap, RoadmapStats, estimated_build_bytes,
};

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
