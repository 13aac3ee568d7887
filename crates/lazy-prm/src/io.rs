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
/// Version 2 added the landmark distances; version 1 files still load
/// (their landmarks are computed on load).
const VERSION: u32 = 2;
/// The JSON export's own version (it has no landmarks).
const JSON_VERSION: u32 = 1;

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
    landmarks: Option<LandmarksFile>,
}

/// Version 1: no landmarks.
#[derive(Serialize, Deserialize)]
struct RoadmapFileV1<S> {
    metric: String,
    directed: bool,
    k: usize,
    info: RoadmapInfo,
    nodes: Vec<S>,
    edges: Vec<(u32, u32, f64)>,
}

#[derive(Serialize, Deserialize)]
struct LandmarksFile {
    nodes: Vec<u32>,
    from: Vec<f64>,
    to: Option<Vec<f64>>,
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
            landmarks: self.landmarks.as_ref().map(|l| LandmarksFile {
                nodes: l.nodes.clone(),
                from: l.from.clone(),
                to: l.to.clone(),
            }),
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
        let bytes =
            kspace_types::input::read_bounded(path, kspace_types::input::limits::BINARY_BYTES)
                .map_err(|source| PrmError::Io {
                    path: path.to_owned(),
                    cause: source,
                })?;
        let corrupt = |reason: String| PrmError::Corrupt {
            path: path.to_owned(),
            reason,
        };
        let decode_err = |source| PrmError::Container {
            path: path.to_owned(),
            cause: source,
        };
        // The checksum of a large file takes a quarter of a second: it runs
        // beside the decoding and validation, and its verdict comes first.
        // (Decoding is bounded whatever the bytes: `decode_bincode`.)
        match container::decode_unverified(&bytes, MAGIC, VERSION) {
            Ok((payload, sum)) => std::thread::scope(|s| {
                let verify = || container::verify(payload, sum);
                let beside = std::thread::Builder::new().spawn_scoped(s, verify).ok();
                // Without a thread to spare, the checksum runs first.
                if beside.is_none() {
                    verify().map_err(decode_err)?;
                }
                let built = container::decode_bincode(payload)
                    .map_err(corrupt)
                    .and_then(|file| Self::from_file(path, file, false));
                if let Some(h) = beside {
                    h.join()
                        .map_err(|_| corrupt("the checksum's thread failed".into()))?
                        .map_err(decode_err)?;
                }
                built
            }),
            // A version 1 file has no landmarks: they are computed.
            Err(container::ContainerError::UnsupportedVersion { found: 1, .. }) => {
                let payload = container::decode(&bytes, MAGIC, 1).map_err(decode_err)?;
                let v1: RoadmapFileV1<S> = container::decode_bincode(payload).map_err(corrupt)?;
                let file = RoadmapFile {
                    metric: v1.metric,
                    directed: v1.directed,
                    k: v1.k,
                    info: v1.info,
                    nodes: v1.nodes,
                    edges: v1.edges,
                    landmarks: None,
                };
                Self::from_file(path, file, true)
            }
            Err(source) => Err(decode_err(source)),
        }
    }

    /// Validates a decoded file and makes the roadmap (its landmarks
    /// computed when it is `from_v1`, which had none).
    fn from_file(path: &Path, file: RoadmapFile<S>, from_v1: bool) -> Result<Self, PrmError> {
        let corrupt = |reason: String| PrmError::Corrupt {
            path: path.to_owned(),
            reason,
        };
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
        let landmarks = file.landmarks.map(|l| crate::landmarks::Landmarks {
            nodes: l.nodes,
            from: l.from,
            to: l.to,
        });
        if let Some(l) = &landmarks {
            l.validate(&graph, file.directed)
                .map_err(|reason| corrupt(format!("landmarks: {reason}")))?;
        }
        let mut rm = Self {
            nodes: file.nodes,
            adjacency: std::sync::OnceLock::new(),
            search: std::sync::OnceLock::new(),
            image_index: std::sync::OnceLock::new(),
            components: std::sync::OnceLock::new(),
            graph,
            metric: file.metric,
            directed: file.directed,
            k: file.k,
            n_keypoints,
            info: file.info,
            insertion_candidates: None,
            repair_factor: crate::query::DEFAULT_REPAIR_FACTOR,
            landmarks,
        };
        if from_v1 {
            rm.set_landmarks(crate::DEFAULT_LANDMARKS);
        }
        Ok(rm)
    }
}

#[derive(Serialize, schemars::JsonSchema)]
struct NodeJson<'a> {
    id: usize,
    keypoints: Vec<[f64; 2]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    joints_rad: Option<&'a [f64]>,
}

#[derive(Serialize, schemars::JsonSchema)]
struct EdgeJson {
    from: usize,
    to: usize,
    weight: f64,
}

#[derive(Serialize, schemars::JsonSchema)]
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

/// The JSON Schema of a roadmap's JSON export
/// (`docs/schemas/roadmap.schema.json`).
pub fn roadmap_json_schema() -> schemars::Schema {
    schemars::schema_for!(RoadmapJson<'static>)
}

impl<S: AsImageState + HasJoints> Roadmap<S> {
    /// Writes the JSON export of nodes and weighted edges.
    ///
    /// # Errors
    /// [`PrmError::Io`].
    pub fn export_json(&self, path: &Path) -> Result<(), PrmError> {
        let doc = RoadmapJson {
            format: "kspace-roadmap",
            version: JSON_VERSION,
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
        cause: source,
    })
}

#[cfg(test)]
mod tests {
    use kspace_types::{ImageState, Sample};

    use super::*;
    use crate::BuildConfig;

    fn roadmap() -> Roadmap<Sample> {
        let nodes = (0..30)
            .map(|i| {
                let x = f64::from(i % 6) * 20.0;
                let y = f64::from(i / 6) * 20.0;
                Sample {
                    image: ImageState::new(&[[x, y], [x + 5.0, y + 1.0]]).expect("finite"),
                    joints_rad: None,
                }
            })
            .collect();
        Roadmap::build(
            nodes,
            &metric_image::ImageMetric,
            &metric_image::ImageExactKnn,
            BuildConfig {
                k: 4,
                bidirectional: true,
                landmarks: 4,
                image_neighbours: 0,
            },
        )
        .expect("builds")
    }

    fn rewrite(path: &Path, edit: impl FnOnce(&mut RoadmapFile<Sample>)) {
        let bytes = std::fs::read(path).expect("read");
        let payload = container::decode(&bytes, MAGIC, VERSION).expect("decodes");
        let mut file: RoadmapFile<Sample> = container::decode_bincode(payload).expect("payload");
        edit(&mut file);
        let payload =
            bincode::serde::encode_to_vec(&file, bincode::config::standard()).expect("encodes");
        std::fs::write(path, container::encode(MAGIC, VERSION, &payload)).expect("write");
    }

    #[test]
    fn landmarks_round_trip_and_bad_ones_are_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("rm.kspr");
        let rm = roadmap();
        assert_eq!(rm.n_landmarks(), 4);
        rm.save(&path).expect("saves");
        let back = Roadmap::<Sample>::load(&path).expect("loads");
        assert_eq!(back.landmarks, rm.landmarks);

        // A distance too large for an edge would make a bound inadmissible.
        rewrite(&path, |f| {
            let l = f.landmarks.as_mut().expect("landmarks");
            let i = l.from.iter().position(|d| *d > 0.0).expect("a distance");
            l.from[i] += 1000.0;
        });
        let err = Roadmap::<Sample>::load(&path)
            .expect_err("refused")
            .to_string();
        assert!(
            err.contains("landmarks") && err.contains("do not fit edge"),
            "{err}"
        );

        for (edit, what) in [
            (
                Box::new(|f: &mut RoadmapFile<Sample>| {
                    f.landmarks.as_mut().expect("landmarks").from.pop();
                }) as Box<dyn Fn(&mut RoadmapFile<Sample>)>,
                "landmark distances",
            ),
            (
                Box::new(|f: &mut RoadmapFile<Sample>| {
                    f.landmarks.as_mut().expect("landmarks").from[0] = f64::NAN;
                }),
                "NaN",
            ),
            (
                Box::new(|f: &mut RoadmapFile<Sample>| {
                    f.landmarks.as_mut().expect("landmarks").nodes[0] = 99;
                }),
                "node 99",
            ),
            (
                Box::new(|f: &mut RoadmapFile<Sample>| {
                    f.landmarks.as_mut().expect("landmarks").to = Some(vec![0.0; 120]);
                }),
                "both directions",
            ),
        ] {
            rm.save(&path).expect("saves");
            rewrite(&path, edit);
            let err = Roadmap::<Sample>::load(&path)
                .expect_err("refused")
                .to_string();
            assert!(
                err.contains("corrupt roadmap") && err.contains(what),
                "{what}: {err}"
            );
        }
    }

    #[test]
    fn a_huge_length_field_is_an_error_not_an_abort() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("huge.kspr");
        // The metric name's length: 2^40 bytes, in a 20-byte payload with
        // a valid checksum.
        let mut payload = vec![0xfd];
        payload.extend((1u64 << 40).to_le_bytes());
        payload.extend(b"image......");
        std::fs::write(&path, container::encode(MAGIC, VERSION, &payload)).expect("write");
        let err = Roadmap::<Sample>::load(&path)
            .expect_err("refused")
            .to_string();
        assert!(
            err.contains("huge.kspr") && err.contains("length field"),
            "{err}"
        );
    }

    #[test]
    fn version_1_files_load_with_landmarks_computed() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("v1.kspr");
        let rm = roadmap();
        let v1 = RoadmapFileV1 {
            metric: rm.metric.clone(),
            directed: rm.directed,
            k: rm.k,
            info: rm.info.clone(),
            nodes: rm.nodes.clone(),
            edges: rm
                .edges()
                .map(|(a, b, w)| (a as u32, b as u32, w))
                .collect(),
        };
        let payload =
            bincode::serde::encode_to_vec(&v1, bincode::config::standard()).expect("encodes");
        std::fs::write(&path, container::encode(MAGIC, 1, &payload)).expect("write");
        let back = Roadmap::<Sample>::load(&path).expect("loads");
        assert_eq!(back.n_landmarks(), crate::DEFAULT_LANDMARKS);
        assert_eq!(back.edges().count(), rm.edges().count());
    }
}
