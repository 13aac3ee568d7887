//! Roadmap files: a checksummed binary format and a JSON export.
//!
//! The JSON export, for networkx and the like:
//! ```json
//! {"format": "kspace-roadmap", "version": 1, "metric": "image", "directed": false, "k": 25,
//!  "dataset_checksum": "e558...", "nodes": [{"id": 0, "keypoints": [[x, y], ...], "joints_rad": [...]}],
//!  "edges": [{"from": 0, "to": 7, "weight": 12.5}]}
//! ```
//! An undirected roadmap lists each edge once (`from < to`).

use std::path::Path;

use petgraph::graph::{DiGraph, NodeIndex};
use serde::{Deserialize, Serialize, de::DeserializeOwned};

use kspace_types::{AsImageState, HasJoints, container};

use crate::{PrmError, Roadmap};

const MAGIC: &[u8; 8] = b"KSPRMAP\0";
const VERSION: u32 = 1;

/// Where a roadmap came from, so a mismatched dataset or model is caught.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct RoadmapInfo {
    /// Checksum of the dataset its nodes came from.
    pub dataset_checksum: Option<u64>,
    /// Checksum of the learned model its weights came from.
    pub model_checksum: Option<u64>,
}

#[derive(Serialize, Deserialize)]
struct RoadmapFile<S> {
    metric: String,
    directed: bool,
    k: usize,
    info: RoadmapInfo,
    nodes: Vec<S>,
    edges: Vec<(u32, u32, f64)>,
}

impl<S: AsImageState + Clone + Serialize + DeserializeOwned> Roadmap<S> {
    /// Writes the binary roadmap file atomically.
    ///
    /// # Errors
    /// [`PrmError::Io`].
    pub fn save(&self, path: &Path) -> Result<(), PrmError> {
        let file = RoadmapFile {
            metric: self.metric.clone(),
            directed: self.directed,
            k: self.k,
            info: self.info.clone(),
            nodes: self.nodes.clone(),
            edges: self
                .edges()
                .map(|(a, b, w)| (a as u32, b as u32, w))
                .collect(),
        };
        let payload = bincode::serde::encode_to_vec(&file, bincode::config::standard())
            .expect("a roadmap always encodes: it holds only plain data");
        write_atomic(path, &container::encode(MAGIC, VERSION, &payload))
    }

    /// Reads and validates a roadmap file.
    ///
    /// # Errors
    /// [`PrmError::Io`], [`PrmError::Container`] (truncated, another format
    /// or version, corrupt), [`PrmError::Corrupt`] (bad indices, weights or
    /// keypoint counts).
    pub fn load(path: &Path) -> Result<Self, PrmError> {
        let bytes = std::fs::read(path).map_err(|source| PrmError::Io {
            path: path.to_owned(),
            source,
        })?;
        let payload =
            container::decode(&bytes, MAGIC, VERSION).map_err(|source| PrmError::Container {
                path: path.to_owned(),
                source,
            })?;
        let corrupt = |reason: String| PrmError::Corrupt {
            path: path.to_owned(),
            reason,
        };
        let (file, used): (RoadmapFile<S>, usize) =
            bincode::serde::decode_from_slice(payload, bincode::config::standard())
                .map_err(|e| corrupt(e.to_string()))?;
        if used != payload.len() {
            return Err(corrupt(format!("{} trailing bytes", payload.len() - used)));
        }
        let n = file.nodes.len();
        if n == 0 {
            return Err(corrupt("no nodes".into()));
        }
        let n_keypoints = file.nodes[0].image_state().n_keypoints();
        if let Some(i) = file
            .nodes
            .iter()
            .position(|s| s.image_state().n_keypoints() != n_keypoints)
        {
            return Err(corrupt(format!(
                "node {i} has a different keypoint count from node 0"
            )));
        }
        let mut graph = DiGraph::<(), f64, u32>::with_capacity(n, file.edges.len());
        for _ in 0..n {
            graph.add_node(());
        }
        for (i, &(a, b, w)) in file.edges.iter().enumerate() {
            if a as usize >= n || b as usize >= n || a == b {
                return Err(corrupt(format!(
                    "edge {i} joins nodes {a} and {b} ({n} nodes)"
                )));
            }
            if !(w.is_finite() && w >= 0.0) {
                return Err(corrupt(format!("edge {i} has weight {w}")));
            }
            graph.add_edge(NodeIndex::new(a as usize), NodeIndex::new(b as usize), w);
        }
        Ok(Self {
            nodes: file.nodes,
            graph,
            metric: file.metric,
            directed: file.directed,
            k: file.k,
            n_keypoints,
            info: file.info,
            insertion_candidates: None,
        })
    }
}

#[derive(Serialize)]
struct NodeJson<'a> {
    id: usize,
    keypoints: Vec<[f64; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    joints_rad: Option<&'a [f64]>,
}

#[derive(Serialize)]
struct EdgeJson {
    from: usize,
    to: usize,
    weight: f64,
}

#[derive(Serialize)]
struct RoadmapJson<'a> {
    format: &'static str,
    version: u32,
    metric: &'a str,
    directed: bool,
    k: usize,
    dataset_checksum: Option<String>,
    model_checksum: Option<String>,
    nodes: Vec<NodeJson<'a>>,
    edges: Vec<EdgeJson>,
}

impl<S: AsImageState + HasJoints> Roadmap<S> {
    /// Writes the JSON export of nodes and weighted edges.
    ///
    /// # Errors
    /// [`PrmError::Io`].
    pub fn export_json(&self, path: &Path) -> Result<(), PrmError> {
        let doc = RoadmapJson {
            format: "kspace-roadmap",
            version: VERSION,
            metric: &self.metric,
            directed: self.directed,
            k: self.k,
            dataset_checksum: self.info.dataset_checksum.map(|c| format!("{c:016x}")),
            model_checksum: self.info.model_checksum.map(|c| format!("{c:016x}")),
            nodes: self
                .nodes
                .iter()
                .enumerate()
                .map(|(id, s)| NodeJson {
                    id,
                    keypoints: s.image_state().points().collect(),
                    joints_rad: s.joints_rad().map(|q| q.as_slice()),
                })
                .collect(),
            edges: self
                .edges()
                .filter(|&(a, b, _)| self.directed || a < b)
                .map(|(from, to, weight)| EdgeJson { from, to, weight })
                .collect(),
        };
        write_atomic(
            path,
            &serde_json::to_vec(&doc).expect("a roadmap always serialises"),
        )
    }
}
/// [`container::write_atomic`] with the error naming the file.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PrmError> {
    container::write_atomic(path, bytes).map_err(|source| PrmError::Io {
        path: path.to_owned(),
        source,
    })
}
