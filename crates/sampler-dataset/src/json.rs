//! The dataset's JSON form, for outside tools: the camera model, each
//! keypoint's link and offset (so every keypoint can be recomputed from the
//! recorded joint angles), and every frame.
//!
//! ```json
//! {"format": "kspace-dataset", "version": 1,
//!  "camera": {"width", "height", "fx", "fy", "cx", "cy", "camera_from_world": [[4 x 4, row-major, metres]]},
//!  "keypoints": [{"name", "link", "offset_m": [x, y, z]}],
//!  "n_keypoints", "frame_period_secs", "moving_joints", "node_frames",
//!  "frames": [{"run", "t_secs", "keypoints": [[x, y]], "velocities_rad_s": [..], "joints_rad": [7 values]}]}
//! ```
//! Pixels follow OpenCV (x right, y down); `link` indexes the arm's
//! kinematic chain (0 = base, one frame a joint, then the flange).

use std::path::Path;

use serde::{Deserialize, Serialize};

use kspace_types::CameraModel;
use kspace_types::KeypointSpec;

use crate::dataset::write_atomic;
use crate::{Dataset, DatasetError, DatasetMeta, DatasetSource, Frame};

const FORMAT: &str = "kspace-dataset";
const VERSION: u32 = 1;

#[derive(Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
struct DatasetJson {
    format: String,
    version: u32,
    camera: Option<CameraModel>,
    #[serde(default)]
    keypoints: Vec<KeypointSpec>,
    n_keypoints: usize,
    frame_period_secs: f64,
    moving_joints: Vec<usize>,
    #[serde(default)]
    node_frames: Vec<usize>,
    frames: Vec<Frame>,
}

/// The JSON Schema of the dataset JSON (`docs/schemas/dataset.schema.json`).
pub fn schema() -> schemars::Schema {
    schemars::schema_for!(DatasetJson)
}

/// Writes the JSON export of `ds` to `path`.
///
/// # Errors
/// [`DatasetError::Io`].
pub fn export(ds: &Dataset, path: &Path) -> Result<(), DatasetError> {
    let meta = ds.meta();
    let doc = DatasetJson {
        format: FORMAT.into(),
        version: VERSION,
        camera: meta.camera.clone(),
        keypoints: meta.keypoints.clone(),
        n_keypoints: meta.n_keypoints,
        frame_period_secs: meta.frame_period_secs,
        moving_joints: meta.moving_joints.clone(),
        node_frames: ds.node_frames().to_vec(),
        frames: ds.frames().to_vec(),
    };
    let text = serde_json::to_vec(&doc).expect("a dataset always serialises to JSON");
    write_atomic(path, &text)
}

/// Reads a JSON export back (ours, or one a user wrote in the same shape).
/// Without `node_frames`, every frame is a node.
///
/// # Errors
/// [`DatasetError::Io`], [`DatasetError::Json`] for malformed JSON or a
/// wrong format tag/version, [`DatasetError::Invalid`] for inconsistent data.
pub fn import(path: &Path) -> Result<Dataset, DatasetError> {
    let text =
        kspace_types::input::read_bounded(path, kspace_types::input::limits::DATASET_JSON_BYTES)
            .map_err(|source| DatasetError::Io {
                path: path.to_owned(),
                cause: source,
            })?;
    let json_err = |reason: String| DatasetError::Json {
        path: path.to_owned(),
        reason,
    };
    let doc: DatasetJson = serde_json::from_slice(&text).map_err(|e| json_err(e.to_string()))?;
    if doc.format != FORMAT || doc.version != VERSION {
        return Err(json_err(format!(
            "format {:?} version {} is not {FORMAT:?} version {VERSION}",
            doc.format, doc.version
        )));
    }
    let node_frames = if doc.node_frames.is_empty() {
        (0..doc.frames.len()).collect()
    } else {
        doc.node_frames
    };
    let meta = DatasetMeta {
        n_keypoints: doc.n_keypoints,
        frame_period_secs: doc.frame_period_secs,
        moving_joints: doc.moving_joints,
        camera: doc.camera,
        keypoints: doc.keypoints,
        source: DatasetSource::Imported {
            from: path.display().to_string(),
        },
    };
    Dataset::new(meta, doc.frames, node_frames).map_err(|e| match e {
        DatasetError::Invalid { reason, .. } => {
            DatasetError::invalid(path.display().to_string(), reason)
        }
        other => other,
    })
}
