//! [`Dataset`]: recorded frames, the roadmap nodes chosen among them, and
//! what is known about how they were recorded.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use kspace_types::{
    CameraModel, Fnv1a64, ImageState, JointVector, KeypointSpec, Sample, container,
};

use crate::{CollectConfig, DatasetError, Turnarounds};

/// File name of the binary dataset inside a dataset folder.
pub const DATASET_FILE_NAME: &str = "dataset.kspd";

const MAGIC: &[u8; 8] = b"KSPDSET\0";
/// Version 2: provenance no longer embeds the simulator's configuration
/// (version 1 files, written before, are refused with their version named;
/// collect again or re-import a JSON export).
const VERSION: u32 = 2;
/// Version 3: a camera with lens distortion; the payload is the
/// coefficients, then the version 2 payload with the camera undistorted.
/// Datasets of undistorted cameras are still written as version 2, byte
/// for byte as before (their checksums, which roadmaps and model cards
/// keep, unchanged).
const VERSION_LENS: u32 = 3;

/// Where a dataset came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum DatasetSource {
    /// Collected from a robot and camera with this sweep.
    Collected {
        /// What the rig was (free text; the simulator's configuration as
        /// JSON for simulated data).
        rig: String,
        /// The sweep and filters.
        config: CollectConfig,
        /// How the joints were turned around.
        turnarounds: Turnarounds,
    },
    /// Imported from files (KPDataGenerator or our JSON export).
    Imported {
        /// The folder or file it came from.
        from: String,
    },
}

/// What is known about the recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetMeta {
    /// Keypoints per image state.
    pub n_keypoints: usize,
    /// Time between consecutive frames, seconds.
    pub frame_period_secs: f64,
    /// Indices (0-based) of the joints that moved, in velocity order.
    pub moving_joints: Vec<usize>,
    /// The camera, when known.
    pub camera: Option<CameraModel>,
    /// The tracked points, when known (simulated data).
    pub keypoints: Vec<KeypointSpec>,
    /// How the data was recorded.
    pub source: DatasetSource,
}

/// One recorded camera frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Frame {
    /// Contiguous run this frame belongs to; consecutive frames of one run
    /// are one frame period apart.
    pub run: u32,
    /// Time stamp, seconds since collection started.
    pub t_secs: f64,
    /// The keypoints.
    pub keypoints: ImageState,
    /// The joint velocities commanded from this frame to the next, rad/s
    /// (moving joints), when recorded.
    pub velocities_rad_s: Option<JointVector>,
    /// All arm joint angles at this frame, rad (benchmark only), when known.
    pub joints_rad: Option<JointVector>,
    /// Index of this frame in the recording's sequence of frame periods
    /// (dropped frames keep their numbers, so gaps show).
    #[serde(default)]
    pub step: u64,
    /// The commanded joint displacement since the recording began
    /// (moving joints, rad): the integral of the commanded velocities,
    /// dead reckoning from commands, not encoders. Lets pairs span any two
    /// frames of a recording, dropped frames between them included.
    #[serde(default)]
    pub commanded_rad: Option<JointVector>,
}

/// The most joints (or actuators) a dataset may name.
pub const MAX_JOINTS: usize = 64;

/// The largest joint angle a frame may record, radians: sixteen turns
/// either way (a continuous joint may wind up; a million radians is a
/// unit mistake, not an angle).
pub const MAX_ABS_JOINT: f64 = 100.0;

/// The fastest joint velocity a frame may record, rad/s (an industrial
/// arm's joints reach about 3).
pub const MAX_ABS_VELOCITY: f64 = 100.0;

/// The largest commanded displacement since a recording began, radians
/// (a sweep of a million frames back and forth stays far below it).
pub const MAX_ABS_COMMANDED: f64 = 1e7;

/// A validated image-state dataset.
///
/// **Invariant:** every frame has `meta.n_keypoints` keypoints, velocities
/// (when present) of `moving_joints.len()` values, and every node index
/// names a frame. Checked by [`Dataset::new`] and on every load.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Dataset {
    meta: DatasetMeta,
    frames: Vec<Frame>,
    node_frames: Vec<usize>,
}

impl Dataset {
    /// Validates and builds a dataset.
    ///
    /// # Errors
    /// [`DatasetError::Invalid`] naming the first inconsistency.
    pub fn new(
        meta: DatasetMeta,
        frames: Vec<Frame>,
        node_frames: Vec<usize>,
    ) -> Result<Self, DatasetError> {
        let ds = Self {
            meta,
            frames,
            node_frames,
        };
        ds.validate("dataset")?;
        Ok(ds)
    }

    fn validate(&self, context: &str) -> Result<(), DatasetError> {
        self.validate_meta(context)?;
        self.validate_frames(context)?;
        let bad = |reason: String| Err(DatasetError::invalid(context, reason));
        if let Some(&i) = self.node_frames.iter().find(|&&i| i >= self.frames.len()) {
            return bad(format!(
                "node frame index {i} is out of range ({} frames)",
                self.frames.len()
            ));
        }
        Ok(())
    }

    /// The metadata: frames at all, keypoint and joint counts, the frame
    /// period.
    fn validate_meta(&self, context: &str) -> Result<(), DatasetError> {
        let bad = |reason: String| Err(DatasetError::invalid(context, reason));
        let m = &self.meta;
        if self.frames.is_empty() {
            return bad("the dataset has no frames".into());
        }
        if !(2..=kspace_types::MAX_KEYPOINTS).contains(&m.n_keypoints) {
            return bad(format!(
                "n_keypoints is {}, 2 to {} allowed",
                m.n_keypoints,
                kspace_types::MAX_KEYPOINTS
            ));
        }
        if !(m.frame_period_secs.is_finite() && m.frame_period_secs > 0.0) {
            return bad(format!(
                "frame period {} s must be positive",
                m.frame_period_secs
            ));
        }
        if !m.keypoints.is_empty() && m.keypoints.len() != m.n_keypoints {
            return bad(format!(
                "{} keypoint specs for {} keypoints",
                m.keypoints.len(),
                m.n_keypoints
            ));
        }
        let n_moving = m.moving_joints.len();
        if n_moving == 0 || n_moving > MAX_JOINTS {
            return bad(format!(
                "{n_moving} moving joints, 1 to {MAX_JOINTS} allowed"
            ));
        }
        if let Some(&j) = m.moving_joints.iter().find(|&&j| j >= MAX_JOINTS) {
            return bad(format!(
                "moving joint {j} is not a joint index (0 to {})",
                MAX_JOINTS - 1
            ));
        }
        if let Some(i) = (1..n_moving).find(|&i| m.moving_joints[..i].contains(&m.moving_joints[i]))
        {
            return bad(format!(
                "moving joints {:?} name joint {} twice",
                m.moving_joints, m.moving_joints[i]
            ));
        }
        Ok(())
    }

    /// Every frame: its counts, plausible values, increasing steps and runs.
    fn validate_frames(&self, context: &str) -> Result<(), DatasetError> {
        let bad = |reason: String| Err(DatasetError::invalid(context, reason));
        let m = &self.meta;
        let n_moving = m.moving_joints.len();
        let mut last_run = 0u32;
        for (idx, f) in self.frames.iter().enumerate() {
            if f.keypoints.n_keypoints() != m.n_keypoints {
                return bad(format!(
                    "frame {idx} has {} keypoints, expected {}",
                    f.keypoints.n_keypoints(),
                    m.n_keypoints
                ));
            }
            if let Some(v) = &f.velocities_rad_s
                && v.len() != n_moving
            {
                return bad(format!(
                    "frame {idx} has {} velocities, expected {n_moving} (one per moving joint)",
                    v.len()
                ));
            }
            if let Some(q) = &f.joints_rad
                && m.moving_joints.iter().any(|&j| j >= q.len())
            {
                return bad(format!(
                    "frame {idx} has {} joint angles but moving joints {:?}",
                    q.len(),
                    m.moving_joints
                ));
            }
            if let Some(q) = &f.joints_rad
                && let Some(v) = q.as_slice().iter().find(|v| v.abs() > MAX_ABS_JOINT)
            {
                return bad(format!(
                    "frame {idx} has joint angle {v} rad, beyond the {MAX_ABS_JOINT} a joint may turn"
                ));
            }
            if let Some(v) = &f.velocities_rad_s
                && let Some(x) = v.as_slice().iter().find(|x| x.abs() > MAX_ABS_VELOCITY)
            {
                return bad(format!(
                    "frame {idx} has joint velocity {x} rad/s, beyond the {MAX_ABS_VELOCITY} any arm reaches"
                ));
            }
            if let Some(c) = &f.commanded_rad
                && let Some(x) = c.as_slice().iter().find(|x| x.abs() > MAX_ABS_COMMANDED)
            {
                return bad(format!(
                    "frame {idx} has a commanded displacement of {x} rad since the start, beyond {MAX_ABS_COMMANDED}"
                ));
            }
            if let Some(c) = &f.commanded_rad
                && c.len() != n_moving
            {
                return bad(format!(
                    "frame {idx} has {} commanded displacements, expected {n_moving}",
                    c.len()
                ));
            }
            if idx > 0
                && f.step <= self.frames[idx - 1].step
                && (f.step != 0 || f.commanded_rad.is_some())
            {
                return bad(format!(
                    "frame {idx} has step {} after step {}: steps must increase",
                    f.step,
                    self.frames[idx - 1].step
                ));
            }
            if !f.t_secs.is_finite() {
                return bad(format!("frame {idx} has time stamp {}", f.t_secs));
            }
            if f.run < last_run {
                return bad(format!(
                    "frame {idx} has run {} after run {last_run}",
                    f.run
                ));
            }
            last_run = f.run;
        }
        Ok(())
    }

    /// The metadata.
    pub fn meta(&self) -> &DatasetMeta {
        &self.meta
    }

    /// Every frame.
    pub fn frames(&self) -> &[Frame] {
        &self.frames
    }

    /// Indices of the frames used as roadmap nodes.
    pub fn node_frames(&self) -> &[usize] {
        &self.node_frames
    }

    /// The roadmap nodes: each node's image state and (when recorded) its
    /// moving joints' angles.
    pub fn node_samples(&self) -> Vec<Sample> {
        self.node_frames.iter().map(|&i| self.sample(i)).collect()
    }

    /// Frame `frame_idx` as a [`Sample`] (image state plus moving-joint angles).
    ///
    /// # Panics
    /// When `frame_idx` is out of range.
    pub fn sample(&self, frame_idx: usize) -> Sample {
        let f = &self.frames[frame_idx];
        Sample {
            image: f.keypoints.clone(),
            joints_rad: f.joints_rad.as_ref().map(|q| {
                JointVector::new(
                    self.meta
                        .moving_joints
                        .iter()
                        .map(|&j| q.as_slice()[j])
                        .collect(),
                )
                .expect("joint angles were validated finite")
            }),
        }
    }

    /// A content checksum (FNV-1a 64 of the encoded dataset), stored in
    /// roadmaps and model cards to tie them to their data.
    pub fn checksum(&self) -> u64 {
        let mut h = Fnv1a64::new();
        h.update(&self.encode_payload());
        h.finish()
    }

    fn encode_payload(&self) -> Vec<u8> {
        self.encode_versioned().1
    }

    /// The file version and payload.
    fn encode_versioned(&self) -> (u32, Vec<u8>) {
        let cfg = bincode::config::standard();
        const PLAIN: &str = "a dataset always encodes: it holds only plain data";
        match &self.meta.camera {
            Some(cam) if !cam.distortion().is_none() => {
                // The version 2 layout with the camera undistorted, without
                // copying the frames.
                #[derive(Serialize)]
                struct Plain<'a> {
                    meta: &'a DatasetMeta,
                    frames: &'a [Frame],
                    node_frames: &'a [usize],
                }
                let mut meta = self.meta.clone();
                meta.camera = Some(cam.without_distortion());
                let plain = Plain {
                    meta: &meta,
                    frames: &self.frames,
                    node_frames: &self.node_frames,
                };
                let payload =
                    bincode::serde::encode_to_vec((cam.distortion(), &plain), cfg).expect(PLAIN);
                (VERSION_LENS, payload)
            }
            _ => (
                VERSION,
                bincode::serde::encode_to_vec(self, cfg).expect(PLAIN),
            ),
        }
    }

    /// The path of the binary file for `path`: `path` itself when it is a
    /// file, `path/dataset.kspd` when it is a folder.
    pub fn resolve(path: &Path) -> PathBuf {
        if path.is_dir() {
            path.join(DATASET_FILE_NAME)
        } else {
            path.to_owned()
        }
    }

    /// Writes the binary format to `path` (a file, or a folder that gets
    /// `dataset.kspd`), atomically (temp file, then rename).
    ///
    /// # Errors
    /// [`DatasetError::Io`].
    pub fn save(&self, path: &Path) -> Result<PathBuf, DatasetError> {
        let file = Self::resolve(path);
        let (version, payload) = self.encode_versioned();
        let bytes = container::encode(MAGIC, version, &payload);
        write_atomic(&file, &bytes)?;
        Ok(file)
    }

    /// Reads and validates a dataset file (or folder holding `dataset.kspd`).
    ///
    /// # Errors
    /// [`DatasetError::Io`], [`DatasetError::Container`] (truncated, wrong
    /// format or version, corrupt), [`DatasetError::Decode`],
    /// [`DatasetError::Invalid`].
    pub fn load(path: &Path) -> Result<Self, DatasetError> {
        let file = Self::resolve(path);
        let bytes =
            kspace_types::input::read_bounded(&file, kspace_types::input::limits::BINARY_BYTES)
                .map_err(|source| DatasetError::Io {
                    path: file.clone(),
                    cause: source,
                })?;
        let container_err = |source| DatasetError::Container {
            path: file.clone(),
            cause: source,
        };
        let decode_err = |reason: String| DatasetError::Decode {
            path: file.clone(),
            reason,
        };
        let ds: Dataset = match container::decode(&bytes, MAGIC, VERSION) {
            Ok(payload) => container::decode_bincode(payload).map_err(decode_err)?,
            Err(container::ContainerError::UnsupportedVersion {
                found: VERSION_LENS,
                ..
            }) => {
                let payload =
                    container::decode(&bytes, MAGIC, VERSION_LENS).map_err(container_err)?;
                let (lens, mut ds): (kspace_types::LensDistortion, Dataset) =
                    container::decode_bincode(payload).map_err(decode_err)?;
                let cam = ds.meta.camera.take().ok_or_else(|| {
                    decode_err("a version 3 file (a lens) without a camera".into())
                })?;
                ds.meta.camera = Some(
                    cam.with_distortion(lens)
                        .map_err(|e| decode_err(format!("its lens: {e}")))?,
                );
                ds
            }
            Err(container::ContainerError::UnsupportedVersion { format, found, .. })
                if found > VERSION_LENS =>
            {
                return Err(container_err(
                    container::ContainerError::UnsupportedVersion {
                        format,
                        found,
                        supported: VERSION_LENS,
                    },
                ));
            }
            Err(e) => return Err(container_err(e)),
        };
        ds.validate(&file.display().to_string())?;
        Ok(ds)
    }
}

/// [`container::write_atomic`] with the error naming the file.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DatasetError> {
    container::write_atomic(path, bytes).map_err(|source| DatasetError::Io {
        path: path.to_owned(),
        cause: source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_huge_length_field_is_an_error_not_an_abort() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("huge.kspd");
        // 9 keypoints, a frame period, no moving joints, no camera, one
        // keypoint whose name claims 2^40 bytes: a 33-byte payload with a
        // valid checksum.
        let mut payload = vec![9];
        payload.extend(0.066f64.to_le_bytes());
        payload.extend([0, 0, 1, 0xfd]);
        payload.extend((1u64 << 40).to_le_bytes());
        payload.extend(b"elbow......");
        std::fs::write(&path, container::encode(MAGIC, VERSION, &payload)).expect("write");
        let err = Dataset::load(&path).expect_err("refused").to_string();
        assert!(
            err.contains("huge.kspd") && err.contains("length field"),
            "{err}"
        );
    }
}
