//! Labelled keypoint images on disk (feature `recorded`): the layout the
//! detector trains from.
//!
//! ```text
//! DIR/labels.json        {"format": "kspace-keypoint-labels", "version": 1,
//!                         "image_size": [640, 480], "keypoints": ["base", ...],
//!                         "images": [{"file": "images/000000.png",
//!                                     "keypoints": [[x, y] or null, ...]}]}
//! DIR/images/000000.png  ...
//! ```
//!
//! `null` marks a keypoint out of view or hidden. Every image has the
//! stated size; every label list has one entry per keypoint name.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::render::Labelled;

/// The index file's name.
pub const LABELS_FILE: &str = "labels.json";
const FORMAT: &str = "kspace-keypoint-labels";

/// What went wrong reading or writing a labelled set.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {reason}")]
pub struct LabelError {
    path: PathBuf,
    reason: String,
}

fn err(path: &Path, reason: impl std::fmt::Display) -> LabelError {
    LabelError {
        path: path.to_owned(),
        reason: reason.to_string(),
    }
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Index {
    format: String,
    version: u32,
    image_size: [u32; 2],
    keypoints: Vec<String>,
    images: Vec<Entry>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    file: String,
    keypoints: Vec<Option<[f64; 2]>>,
}

/// Writes `items` under `dir` (created), with keypoint `names`.
///
/// # Errors
/// An item whose size or keypoint count differs from the first, or a write
/// that fails.
pub fn write_labelled(
    dir: &Path,
    items: &[Labelled],
    names: &[String],
) -> Result<PathBuf, LabelError> {
    let first = items
        .first()
        .ok_or_else(|| err(dir, "no images to write"))?;
    let size = [first.frame.width(), first.frame.height()];
    std::fs::create_dir_all(dir.join("images")).map_err(|e| err(dir, e))?;
    let mut images = Vec::with_capacity(items.len());
    for (i, it) in items.iter().enumerate() {
        if [it.frame.width(), it.frame.height()] != size || it.keypoints.len() != names.len() {
            return Err(err(
                dir,
                format!("image {i} differs in size or keypoint count"),
            ));
        }
        let file = format!("images/{i:06}.png");
        let path = dir.join(&file);
        let mat = crate::frame_to_bgr(&it.frame).map_err(|e| err(&path, e))?;
        let ok = opencv::imgcodecs::imwrite_def(
            path.to_str().ok_or_else(|| err(&path, "not UTF-8"))?,
            &mat,
        )
        .map_err(|e| err(&path, e))?;
        if !ok {
            return Err(err(&path, "OpenCV could not write it"));
        }
        images.push(Entry {
            file,
            keypoints: it.keypoints.clone(),
        });
    }
    let index = Index {
        format: FORMAT.into(),
        version: 1,
        image_size: size,
        keypoints: names.to_vec(),
        images,
    };
    let path = dir.join(LABELS_FILE);
    let text = serde_json::to_vec_pretty(&index).map_err(|e| err(&path, e))?;
    kspace_types::container::write_atomic(&path, &text).map_err(|e| err(&path, e))?;
    Ok(path)
}

/// Reads a labelled set: the frames (decoded) and their labels, and the
/// keypoint names.
///
/// # Errors
/// A missing or malformed index, an image that is missing, unreadable or
/// of another size, a label list of the wrong length, a non-finite label.
pub fn read_labelled(dir: &Path) -> Result<(Vec<Labelled>, Vec<String>), LabelError> {
    let path = dir.join(LABELS_FILE);
    let text = std::fs::read(&path).map_err(|e| err(&path, e))?;
    let index: Index = serde_json::from_slice(&text).map_err(|e| err(&path, e))?;
    if index.format != FORMAT || index.version != 1 {
        return Err(err(
            &path,
            format!(
                "format {:?} version {}, expected {FORMAT:?} version 1",
                index.format, index.version
            ),
        ));
    }
    let [w, h] = index.image_size;
    if w == 0
        || h == 0
        || w > 8192
        || h > 8192
        || index.keypoints.is_empty()
        || index.keypoints.len() > 256
    {
        return Err(err(&path, "unusable image size or keypoint list"));
    }
    let mut out = Vec::with_capacity(index.images.len());
    for (i, e) in index.images.iter().enumerate() {
        if e.keypoints.len() != index.keypoints.len() {
            return Err(err(
                &path,
                format!(
                    "image {i} has {} labels for {} keypoints",
                    e.keypoints.len(),
                    index.keypoints.len()
                ),
            ));
        }
        if e.keypoints
            .iter()
            .flatten()
            .any(|p| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(err(&path, format!("image {i} has a non-finite label")));
        }
        if e.file.contains("..") || Path::new(&e.file).is_absolute() {
            return Err(err(
                &path,
                format!("image {i}: {:?} leaves the folder", e.file),
            ));
        }
        let file = dir.join(&e.file);
        let name = file.to_str().ok_or_else(|| err(&file, "not UTF-8"))?;
        let mat = opencv::imgcodecs::imread(name, opencv::imgcodecs::IMREAD_COLOR)
            .map_err(|e| err(&file, e))?;
        let frame =
            crate::recorded::mat_to_frame(&mat, i as u64, i as f64).map_err(|e| err(&file, e))?;
        if [frame.width(), frame.height()] != [w, h] {
            return Err(err(
                &file,
                format!(
                    "{}x{}, the index says {w}x{h}",
                    frame.width(),
                    frame.height()
                ),
            ));
        }
        out.push(Labelled {
            frame,
            keypoints: e.keypoints.clone(),
        });
    }
    Ok((out, index.keypoints))
}
