//! [`PathFile`]: a planned path as JSON (`planner-app plan --out`), read
//! back by `planner-app run --path` and by outside tools.

use std::path::Path;

use serde::{Deserialize, Serialize};

use kspace_types::{AsImageState, ImageState};

use crate::{PathResult, PathStep, PrmError};

/// One waypoint of a path file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// Roadmap node id (`null` for an arbitrary start or goal).
    #[serde(default)]
    pub node: Option<usize>,
    /// The image state.
    pub keypoints: ImageState,
}

/// A planned path: its waypoints and what the query cost. Every field but
/// `waypoints` may be left out of a hand-written file; unknown fields are
/// errors naming the field.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PathFile {
    /// The roadmap's metric.
    #[serde(default)]
    pub metric: String,
    /// Start to goal.
    pub waypoints: Vec<Waypoint>,
    /// Path cost in the metric's unit.
    #[serde(default)]
    pub cost: f64,
    /// Edge checks the query made.
    #[serde(default)]
    pub edges_checked: usize,
    /// Edges found in collision.
    #[serde(default)]
    pub edges_invalidated: usize,
    /// Graph searches.
    #[serde(default)]
    pub searches: usize,
    /// Wall time of the query, seconds.
    #[serde(default)]
    pub planning_secs: f64,
}

/// The most waypoints a path file may hold (a path through every node of a
/// million-node roadmap would fit; a bigger count is a damaged file).
pub const MAX_WAYPOINTS: usize = 1_000_000;

impl PathFile {
    /// The path file of a query result.
    pub fn new<S: AsImageState>(metric: &str, path: &PathResult<S>, planning_secs: f64) -> Self {
        Self {
            metric: metric.to_owned(),
            waypoints: path
                .steps
                .iter()
                .zip(&path.states)
                .map(|(step, s)| Waypoint {
                    node: match step {
                        PathStep::Node(i) => Some(*i),
                        _ => None,
                    },
                    keypoints: s.image_state().clone(),
                })
                .collect(),
            cost: path.cost,
            edges_checked: path.edges_checked,
            edges_invalidated: path.edges_invalidated,
            searches: path.searches,
            planning_secs,
        }
    }

    /// Parses and validates a path file's text; `path` names it in errors.
    ///
    /// # Errors
    /// [`PrmError::Corrupt`] for malformed JSON, an unknown field, an
    /// invalid image state, no waypoints, waypoints of different keypoint
    /// counts, or a non-finite or negative cost.
    pub fn from_json(text: &[u8], path: &Path) -> Result<Self, PrmError> {
        let bad = |reason: String| PrmError::Corrupt {
            path: path.to_owned(),
            reason,
        };
        let file: Self = serde_json::from_slice(text).map_err(|e| bad(e.to_string()))?;
        let Some(first) = file.waypoints.first() else {
            return Err(bad("the path has no waypoints".into()));
        };
        if file.waypoints.len() > MAX_WAYPOINTS {
            return Err(bad(format!(
                "{} waypoints, at most {MAX_WAYPOINTS}",
                file.waypoints.len()
            )));
        }
        let n = first.keypoints.n_keypoints();
        if let Some((i, w)) = file
            .waypoints
            .iter()
            .enumerate()
            .find(|(_, w)| w.keypoints.n_keypoints() != n)
        {
            return Err(bad(format!(
                "waypoint {i} has {} keypoints, waypoint 0 has {n}",
                w.keypoints.n_keypoints()
            )));
        }
        if !(file.cost.is_finite() && file.cost >= 0.0) {
            return Err(bad(format!("cost {} must be finite and >= 0", file.cost)));
        }
        Ok(file)
    }

    /// Reads and validates a path file.
    ///
    /// # Errors
    /// [`PrmError::Io`], and as [`PathFile::from_json`].
    pub fn read(path: &Path) -> Result<Self, PrmError> {
        let text = kspace_types::input::read_bounded(path, kspace_types::input::limits::PATH_BYTES)
            .map_err(|source| PrmError::Io {
                path: path.to_owned(),
                cause: source,
            })?;
        Self::from_json(&text, path)
    }

    /// Writes it as pretty JSON, atomically.
    ///
    /// # Errors
    /// [`PrmError::Io`].
    pub fn write(&self, path: &Path) -> Result<(), PrmError> {
        let text = serde_json::to_string_pretty(self).map_err(|e| PrmError::Io {
            path: path.to_owned(),
            cause: std::io::Error::other(e),
        })?;
        kspace_types::container::write_atomic(path, text.as_bytes()).map_err(|source| {
            PrmError::Io {
                path: path.to_owned(),
                cause: source,
            }
        })
    }

    /// The waypoints' image states, start to goal.
    pub fn states(&self) -> Vec<ImageState> {
        self.waypoints.iter().map(|w| w.keypoints.clone()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<PathFile, String> {
        PathFile::from_json(text.as_bytes(), Path::new("p.json")).map_err(|e| e.to_string())
    }

    #[test]
    fn hand_written_and_hostile_path_files() {
        let p = parse(r#"{"waypoints": [{"keypoints": [[1, 2], [3, 4]]}, {"node": 7, "keypoints": [[1, 2], [3, 5]]}]}"#)
            .expect("only waypoints");
        assert_eq!(p.waypoints[1].node, Some(7));
        assert_eq!(p.states().len(), 2);
        let e = parse(r#"{"waypoints": []}"#).expect_err("empty");
        assert!(e.contains("p.json") && e.contains("no waypoints"), "{e}");
        let e = parse(r#"{"waypoints": [{"keypoints": [[1, 2], [3, 4]]}, {"keypoints": [[1, 2], [3, 4], [5, 6]]}]}"#)
            .expect_err("counts");
        assert!(e.contains("waypoint 1 has 3 keypoints"), "{e}");
        let e = parse(r#"{"waypoints": [{"keypionts": [[1, 2], [3, 4]]}]}"#).expect_err("typo");
        assert!(e.contains("keypionts"), "{e}");
        let e = parse(r#"{"waypoints": [{"keypoints": [[1, 2], [3, 4]]}], "cost": -1}"#)
            .expect_err("cost");
        assert!(e.contains("cost -1"), "{e}");
        let e = parse(r#"{"waypoints": [{"keypoints": [[1e300, 2], [3, 4]]}]}"#).expect_err("far");
        assert!(e.contains("beyond"), "{e}");
    }
}
