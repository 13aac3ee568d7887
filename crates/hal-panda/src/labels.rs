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

use kspace_types::Labelled;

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

#[derive(Debug, Serialize, Deserialize)]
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
    if items.is_empty() {
        return Err(err(dir, "no images to write"));
    }
    let mut w = LabelWriter::new(dir, names)?;
    for it in items {
        w.push(it)?;
    }
    w.finish()
}

/// Writes a labelled set one image at a time (nothing is held in memory
/// but the index); the index is written by [`LabelWriter::finish`].
#[derive(Debug)]
pub struct LabelWriter {
    dir: PathBuf,
    names: Vec<String>,
    size: Option<[u32; 2]>,
    images: Vec<Entry>,
}

impl LabelWriter {
    /// Starts a set under `dir` (created) with keypoint `names`.
    ///
    /// # Errors
    /// No names, or a folder that cannot be created.
    pub fn new(dir: &Path, names: &[String]) -> Result<Self, LabelError> {
        if names.is_empty() {
            return Err(err(dir, "no keypoint names"));
        }
        std::fs::create_dir_all(dir.join("images")).map_err(|e| err(dir, e))?;
        Ok(Self {
            dir: dir.to_owned(),
            names: names.to_vec(),
            size: None,
            images: Vec::new(),
        })
    }

    /// Writes one image and keeps its labels for the index.
    ///
    /// # Errors
    /// A size or keypoint count unlike the first image's, a failed write.
    pub fn push(&mut self, it: &Labelled) -> Result<(), LabelError> {
        let i = self.images.len();
        let size = *self
            .size
            .get_or_insert([it.frame.width(), it.frame.height()]);
        if [it.frame.width(), it.frame.height()] != size || it.keypoints.len() != self.names.len() {
            return Err(err(
                &self.dir,
                format!("image {i} differs in size or keypoint count"),
            ));
        }
        let file = format!("images/{i:06}.png");
        let path = self.dir.join(&file);
        let mat = crate::frame_to_bgr(&it.frame).map_err(|e| err(&path, e))?;
        crate::write_image(&path, &mat).map_err(|e| err(&path, e))?;
        self.images.push(Entry {
            file,
            keypoints: it.keypoints.clone(),
        });
        Ok(())
    }

    /// Writes the index; returns its path.
    ///
    /// # Errors
    /// No image was pushed, or the write fails.
    pub fn finish(self) -> Result<PathBuf, LabelError> {
        let Some(size) = self.size else {
            return Err(err(&self.dir, "no images to write"));
        };
        let index = Index {
            format: FORMAT.into(),
            version: 1,
            image_size: size,
            keypoints: self.names,
            images: self.images,
        };
        let path = self.dir.join(LABELS_FILE);
        let text = serde_json::to_vec_pretty(&index).map_err(|e| err(&path, e))?;
        kspace_types::container::write_atomic(&path, &text).map_err(|e| err(&path, e))?;
        Ok(path)
    }
}

/// Reads a labelled set: the frames (decoded) and their labels, and the
/// keypoint names.
///
/// # Errors
/// A missing or malformed index, an image that is missing, unreadable or
/// of another size, a label list of the wrong length, a non-finite label.
pub fn read_labelled(dir: &Path) -> Result<(Vec<Labelled>, Vec<String>), LabelError> {
    let path = dir.join(LABELS_FILE);
    let text =
        kspace_types::input::read_bounded(&path, kspace_types::input::limits::DATASET_JSON_BYTES)
            .map_err(|e| err(&path, e))?;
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
        let mat = crate::recorded::decode_image_file(&file).map_err(|e| err(&file, e))?;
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

/// What [`import_kpdg`] wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KpdgImport {
    /// The index file written.
    pub index: PathBuf,
    /// Images imported.
    pub images: usize,
    /// Keypoints per image.
    pub keypoints: usize,
    /// Keypoint labels of visibility 0 (written as `null`).
    pub hidden: usize,
}

/// Converts a KPDataGenerator folder (per-image keypoint JSON beside its
/// images, `sampler_dataset::kpdg`) into the labelled layout under `out`,
/// so `detector train` can learn from the authors' data. Keypoints are
/// named `kp0`, `kp1`, ... in the files' order.
///
/// # Errors
/// Malformed or inconsistent keypoint files, a missing or undecodable
/// image, images of different sizes, a label outside its image.
pub fn import_kpdg(src: &Path, out: &Path) -> Result<KpdgImport, LabelError> {
    let files = sampler_dataset::kpdg::read_labelled_images(src).map_err(|e| err(src, e))?;
    let keypoints = files[0].keypoints.len();
    let names: Vec<String> = (0..keypoints).map(|k| format!("kp{k}")).collect();
    let mut writer = LabelWriter::new(out, &names)?;
    for f in &files {
        let frame = crate::recorded::decode_image_file(&f.image)
            .and_then(|m| crate::recorded::mat_to_frame(&m, 0, 0.0))
            .map_err(|e| err(&f.image, e))?;
        let (w, h) = (f64::from(frame.width()), f64::from(frame.height()));
        if let Some(p) = f
            .keypoints
            .iter()
            .flatten()
            .find(|p| !(0.0..w).contains(&p[0]) || !(0.0..h).contains(&p[1]))
        {
            return Err(err(
                &f.image,
                format!(
                    "a keypoint label ({:.1}, {:.1}) lies outside the {w}x{h} image",
                    p[0], p[1]
                ),
            ));
        }
        writer.push(&Labelled {
            frame,
            keypoints: f.keypoints.clone(),
        })?;
    }
    let hidden = files
        .iter()
        .map(|f| f.keypoints.iter().filter(|k| k.is_none()).count())
        .sum();
    Ok(KpdgImport {
        index: writer.finish()?,
        images: files.len(),
        keypoints,
        hidden,
    })
}
