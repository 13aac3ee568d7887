//! Import of KPDataGenerator's per-image keypoint JSON, so users of the
//! authors' pipeline can bring their data.
//!
//! A folder holds one `<stem>.json` per image:
//! `{"id": 12, "image_rgb": "000012.rgb.jpg", "bboxes": [...], "keypoints": [[x, y, visibility], ...]}`
//! (each keypoint may also be wrapped once, `[[x, y, v]]`). Optional side
//! files `<stem>_vel.json` (joint velocities) and `<stem>_joint_angles.json`
//! (joint angles), each a JSON array of numbers or an object whose first
//! array of numbers is used. Frames are ordered by `id`; a gap in the ids
//! starts a new run. A frame with an invisible keypoint (visibility 0) is
//! skipped and counted.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde_json::Value;

use kspace_types::{ImageState, JointVector};

use crate::{Dataset, DatasetError, DatasetMeta, DatasetSource, Frame};

/// What an import found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImportReport {
    /// Keypoint files read.
    pub files: usize,
    /// Frames skipped for an invisible keypoint.
    pub skipped_invisible: usize,
    /// Frames with a velocity side file.
    pub with_velocities: usize,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum KeypointEntry {
    Flat(Vec<f64>),
    Wrapped(Vec<Vec<f64>>),
}

#[derive(Deserialize)]
struct KpFile {
    id: u64,
    #[serde(default)]
    image_rgb: Option<String>,
    keypoints: Vec<KeypointEntry>,
}

fn numbers_in(value: &Value) -> Option<Vec<f64>> {
    match value {
        Value::Array(items) => items.iter().map(Value::as_f64).collect(),
        Value::Object(map) => map.values().find_map(numbers_in),
        _ => None,
    }
}

fn read_json(path: &Path) -> Result<Value, DatasetError> {
    let text =
        kspace_types::input::read_bounded(path, kspace_types::input::limits::SMALL_JSON_BYTES)
            .map_err(|source| DatasetError::Io {
                path: path.to_owned(),
                cause: source,
            })?;
    serde_json::from_slice(&text).map_err(|e| DatasetError::Json {
        path: path.to_owned(),
        reason: e.to_string(),
    })
}

fn side_file(path: &Path, suffix: &str) -> Result<Option<Vec<f64>>, DatasetError> {
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or_default();
    let side = path.with_file_name(format!("{stem}_{suffix}.json"));
    if !side.exists() {
        return Ok(None);
    }
    let value = read_json(&side)?;
    numbers_in(&value)
        .map(Some)
        .ok_or_else(|| DatasetError::Json {
            path: side,
            reason: "expected an array of numbers (or an object holding one)".into(),
        })
}

/// The keypoint files of a KPDataGenerator folder (not the side files),
/// in name order.
fn keypoint_files(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let io = |source| DatasetError::Io {
        path: dir.to_owned(),
        cause: source,
    };
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(io)?
        .map(|e| e.map(|e| e.path()).map_err(io))
        .collect::<Result<_, _>>()?;
    files.retain(|p| {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        name.ends_with(".json")
            && !name.ends_with("_vel.json")
            && !name.ends_with("_joint_angles.json")
    });
    files.sort();
    Ok(files)
}

/// One keypoint file: its content, the points, whether all are visible.
/// `n_keypoints` holds the count of the files read before (set by the
/// first).
fn parse_keypoint_file(
    path: &Path,
    n_keypoints: &mut Option<usize>,
) -> Result<(KpFile, Vec<[f64; 2]>, bool), DatasetError> {
    let (kp, points) = parse_with_visibility(path, n_keypoints)?;
    let visible = points.iter().all(|p| p.1);
    Ok((kp, points.into_iter().map(|p| p.0).collect(), visible))
}

/// A keypoint's position and whether it is marked visible.
type SeenPoint = ([f64; 2], bool);

fn parse_with_visibility(
    path: &Path,
    n_keypoints: &mut Option<usize>,
) -> Result<(KpFile, Vec<SeenPoint>), DatasetError> {
    let value = read_json(path)?;
    let kp: KpFile = serde_json::from_value(value).map_err(|e| DatasetError::Json {
        path: path.to_owned(),
        reason: format!("not a KPDataGenerator keypoint file: {e}"),
    })?;
    let mut points = Vec::with_capacity(kp.keypoints.len());
    for (k, entry) in kp.keypoints.iter().enumerate() {
        let triple = match entry {
            KeypointEntry::Flat(v) => v.as_slice(),
            KeypointEntry::Wrapped(v) if v.len() == 1 => v[0].as_slice(),
            KeypointEntry::Wrapped(v) => {
                return Err(DatasetError::invalid(
                    path.display().to_string(),
                    format!("keypoint {k} wraps {} entries, expected 1", v.len()),
                ));
            }
        };
        if triple.len() < 2 {
            return Err(DatasetError::invalid(
                path.display().to_string(),
                format!(
                    "keypoint {k} has {} values, expected [x, y, visibility]",
                    triple.len()
                ),
            ));
        }
        if !(triple[0].is_finite() && triple[1].is_finite()) {
            return Err(DatasetError::invalid(
                path.display().to_string(),
                format!("keypoint {k} is not finite"),
            ));
        }
        let visible = triple.get(2).is_none_or(|v| *v != 0.0);
        points.push(([triple[0], triple[1]], visible));
    }
    match *n_keypoints {
        None => *n_keypoints = Some(points.len()),
        Some(n) if n != points.len() => {
            return Err(DatasetError::invalid(
                path.display().to_string(),
                format!("{} keypoints, but earlier files have {n}", points.len()),
            ));
        }
        Some(_) => {}
    }
    Ok((kp, points))
}

/// One labelled image of a KPDataGenerator folder.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelledImageFile {
    /// The frame id.
    pub id: u64,
    /// The image file: `image_rgb` resolved against the folder, or the
    /// first of `<stem>.rgb.jpg`, `<stem>.jpg`, `<stem>.png` that exists.
    pub image: PathBuf,
    /// Each keypoint's pixel position, `None` where its visibility is 0.
    pub keypoints: Vec<Option<[f64; 2]>>,
}

/// Reads the labels of a KPDataGenerator folder for detector training,
/// ordered by id. Keypoints of visibility 0 are `None` (the frame is kept).
///
/// # Errors
/// As [`import`]; also a file whose image cannot be found, and a folder
/// with no keypoint files.
pub fn read_labelled_images(dir: &Path) -> Result<Vec<LabelledImageFile>, DatasetError> {
    let files = keypoint_files(dir)?;
    let mut n_keypoints = None;
    let mut out = Vec::with_capacity(files.len());
    for path in &files {
        let (kp, points) = parse_with_visibility(path, &mut n_keypoints)?;
        let stem = path
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or_default();
        let mut candidates = Vec::new();
        if let Some(name) = &kp.image_rgb {
            let p = Path::new(name);
            if p.is_absolute() || name.contains("..") {
                return Err(DatasetError::invalid(
                    path.display().to_string(),
                    format!("image_rgb {name:?} leaves the folder"),
                ));
            }
            candidates.push(dir.join(p));
            if let Some(file) = p.file_name() {
                candidates.push(dir.join(file));
            }
        }
        for ext in ["rgb.jpg", "jpg", "png"] {
            candidates.push(dir.join(format!("{stem}.{ext}")));
        }
        let Some(image) = candidates.iter().find(|c| c.is_file()).cloned() else {
            return Err(DatasetError::invalid(
                path.display().to_string(),
                format!(
                    "its image is missing (looked for {})",
                    candidates
                        .iter()
                        .map(|c| c.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        };
        out.push(LabelledImageFile {
            id: kp.id,
            image,
            keypoints: points.into_iter().map(|(p, v)| v.then_some(p)).collect(),
        });
    }
    if out.is_empty() {
        return Err(DatasetError::invalid(
            dir.display().to_string(),
            "no KPDataGenerator keypoint files",
        ));
    }
    out.sort_by_key(|f| f.id);
    Ok(out)
}

/// Imports a KPDataGenerator folder. `frame_period_secs` is the time
/// between consecutive ids (the authors' data: 1/15 s); `moving_joints`
/// names the joints the velocity files list (the authors': `[1, 3, 5]`).
///
/// # Errors
/// [`DatasetError::Io`], [`DatasetError::Json`] naming the bad file, and
/// [`DatasetError::Invalid`] for keypoint-count mismatches or an empty result.
pub fn import(
    dir: &Path,
    frame_period_secs: f64,
    moving_joints: &[usize],
) -> Result<(Dataset, ImportReport), DatasetError> {
    let files = keypoint_files(dir)?;
    let mut entries = Vec::new();
    let mut report = ImportReport {
        files: files.len(),
        skipped_invisible: 0,
        with_velocities: 0,
    };
    let mut n_keypoints = None;
    for path in &files {
        let (kp, points, visible) = parse_keypoint_file(path, &mut n_keypoints)?;
        if !visible {
            report.skipped_invisible += 1;
            continue;
        }
        let state = ImageState::new(&points)
            .map_err(|e| DatasetError::invalid(path.display().to_string(), e.to_string()))?;
        let vel = side_file(path, "vel")?
            .map(|v| {
                if v.len() != moving_joints.len() {
                    return Err(DatasetError::invalid(
                        path.display().to_string(),
                        format!(
                            "velocity file has {} values for {} moving joints",
                            v.len(),
                            moving_joints.len()
                        ),
                    ));
                }
                JointVector::new(v)
                    .map_err(|e| DatasetError::invalid(path.display().to_string(), e.to_string()))
            })
            .transpose()?;
        report.with_velocities += usize::from(vel.is_some());
        let joints = side_file(path, "joint_angles")?
            .map(|q| {
                JointVector::new(q)
                    .map_err(|e| DatasetError::invalid(path.display().to_string(), e.to_string()))
            })
            .transpose()?;
        entries.push((kp.id, state, vel, joints));
    }
    entries.sort_by_key(|e| e.0);
    if entries.is_empty() {
        return Err(DatasetError::invalid(
            dir.display().to_string(),
            format!(
                "no usable keypoint files ({} read, {} skipped)",
                report.files, report.skipped_invisible
            ),
        ));
    }
    let mut frames = Vec::with_capacity(entries.len());
    let mut run = 0u32;
    let first_id = entries[0].0;
    let mut prev_id = None;
    for (id, state, vel, joints) in entries {
        if prev_id.is_some_and(|p: u64| id != p + 1) {
            run += 1;
        }
        prev_id = Some(id);
        frames.push(Frame {
            run,
            t_secs: (id - first_id) as f64 * frame_period_secs,
            keypoints: state,
            velocities_rad_s: vel,
            joints_rad: joints,
            step: id - first_id,
            commanded_rad: None,
        });
    }
    let n = n_keypoints.unwrap_or_default();
    let meta = DatasetMeta {
        n_keypoints: n,
        frame_period_secs,
        moving_joints: moving_joints.to_vec(),
        camera: None,
        keypoints: Vec::new(),
        source: DatasetSource::Imported {
            from: dir.display().to_string(),
        },
    };
    let nodes = (0..frames.len()).collect();
    let ds = Dataset::new(meta, frames, nodes)
        .map_err(|e| DatasetError::invalid(dir.display().to_string(), e.to_string()))?;
    Ok((ds, report))
}
