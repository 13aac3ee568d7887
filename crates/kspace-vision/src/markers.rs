//! Keypoints from coloured markers: a [`KeypointDetector`] for any arm
//! that wears them, with no model of the arm and no training.
//!
//! Each keypoint is a marker of a colour (a hue range and the least
//! saturation and brightness that count as that colour). A frame goes to
//! HSV, each colour is thresholded (OpenCV's `in_range`, two ranges where
//! the hue wraps past red), speckle is opened away, and the blobs are
//! OpenCV's connected components with their areas and centroids. Then:
//!
//! * a keypoint whose colour no other keypoint wears takes that colour's
//!   largest blob;
//! * keypoints that share a colour (a soft arm in bands of one colour) are
//!   ordered along the chain: each takes, of its colour's blobs not yet
//!   taken, the one nearest the keypoint before it (the first, the one
//!   nearest [`MarkerConfig::base_px`]), within
//!   [`MarkerConfig::max_step_px`] of it.
//!
//! A keypoint with no blob that fits is `None` (occluded, or out of view);
//! the tracker fills it. Positions are blob centroids in OpenCV's pixel
//! convention (a pixel's centre at its integer coordinates); a detection's
//! confidence is how much of its bounding box's inscribed ellipse the blob
//! fills, 1 for a round marker seen whole, less for one cut by an edge or
//! an obstacle.

use std::path::Path;

use kspace_types::{BoxError, Detection, Frame, KeypointDetector};
use opencv::core::{self, Mat, Scalar};
use opencv::imgproc;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use crate::VisionError;

/// A marker colour: hues from `hue_deg[0]` to `hue_deg[1]` (degrees,
/// 0-360; a range whose start is above its end wraps through red), and the
/// least saturation and value (0-1) a pixel needs to count.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MarkerColour {
    /// First and last hue of the range, degrees.
    pub hue_deg: [f64; 2],
    /// Least saturation, 0-1.
    pub min_saturation: f64,
    /// Least value (brightness), 0-1.
    pub min_value: f64,
}

impl MarkerColour {
    /// A hue range with saturation and value at least 0.4.
    pub fn hue(from_deg: f64, to_deg: f64) -> Self {
        Self {
            hue_deg: [from_deg, to_deg],
            min_saturation: 0.4,
            min_value: 0.4,
        }
    }
}

/// What the markers look like and how they are strung along the arm (the
/// JSON a user writes for their arm: [`MarkerConfig::load`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MarkerConfig {
    /// Each keypoint's marker colour, in order from the base along the arm.
    pub keypoints: Vec<MarkerColour>,
    /// Where the chain starts in the image (pixels), for ordering markers
    /// of one colour; without it the first of them is the largest blob.
    #[serde(default)]
    pub base_px: Option<[f64; 2]>,
    /// The farthest a marker of a shared colour may be from the one before
    /// it, pixels.
    #[serde(default = "default_max_step")]
    pub max_step_px: f64,
    /// The fewest pixels a marker covers (smaller blobs are noise).
    #[serde(default = "default_min_area")]
    pub min_area_px: f64,
    /// The most pixels a marker covers (larger blobs are something else).
    #[serde(default = "default_max_area")]
    pub max_area_px: f64,
}

fn default_max_step() -> f64 {
    120.0
}
fn default_min_area() -> f64 {
    12.0
}
fn default_max_area() -> f64 {
    20_000.0
}

/// The most keypoints a marker configuration may name.
pub const MAX_MARKERS: usize = 64;

impl MarkerConfig {
    /// Markers of the given colours along the arm, the other settings at
    /// their defaults.
    pub fn new(keypoints: Vec<MarkerColour>) -> Self {
        Self {
            keypoints,
            base_px: None,
            max_step_px: default_max_step(),
            min_area_px: default_min_area(),
            max_area_px: default_max_area(),
        }
    }

    /// Reads and checks a configuration written as JSON.
    ///
    /// # Errors
    /// [`VisionError::Load`] for a file that cannot be read or parsed,
    /// [`VisionError::Markers`] for settings out of range.
    pub fn load(path: &Path) -> Result<Self, VisionError> {
        let load = |reason: String| VisionError::Load {
            path: path.to_owned(),
            reason,
        };
        let text = std::fs::read_to_string(path).map_err(|e| load(e.to_string()))?;
        let cfg: Self = serde_json::from_str(&text).map_err(|e| load(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every setting.
    ///
    /// # Errors
    /// [`VisionError::Markers`] naming the first setting out of range.
    pub fn validate(&self) -> Result<(), VisionError> {
        let bad = |what: String| Err(VisionError::Markers(what));
        if self.keypoints.is_empty() || self.keypoints.len() > MAX_MARKERS {
            return bad(format!(
                "{} keypoints; a marker detector takes 1 to {MAX_MARKERS}",
                self.keypoints.len()
            ));
        }
        for (i, c) in self.keypoints.iter().enumerate() {
            if !c.hue_deg.iter().all(|h| (0.0..=360.0).contains(h)) {
                return bad(format!(
                    "keypoint {i}: hue range {:?} is not within 0-360 degrees",
                    c.hue_deg
                ));
            }
            for (name, v) in [
                ("min_saturation", c.min_saturation),
                ("min_value", c.min_value),
            ] {
                if !(0.0..=1.0).contains(&v) {
                    return bad(format!("keypoint {i}: {name} {v} is not within 0-1"));
                }
            }
        }
        if let Some(b) = self.base_px
            && !b.iter().all(|v| v.is_finite())
        {
            return bad(format!("base_px {b:?} is not finite"));
        }
        if self.max_step_px.is_nan() || self.max_step_px <= 0.0 {
            return bad(format!(
                "max_step_px {} must be above 0 (and not NaN)",
                self.max_step_px
            ));
        }
        if !(self.min_area_px >= 1.0
            && self.max_area_px >= self.min_area_px
            && self.max_area_px.is_finite())
        {
            return bad(format!(
                "marker areas {} to {} px: need 1 <= min_area_px <= max_area_px, finite",
                self.min_area_px, self.max_area_px
            ));
        }
        Ok(())
    }
}

/// A blob of one colour: centroid, pixel count, and how much of its
/// bounding box's inscribed ellipse it fills.
#[derive(Debug, Clone, Copy)]
struct Blob {
    px: [f64; 2],
    area: f64,
    fill: f64,
}

/// The marker detector ([module docs](self)).
#[derive(Debug)]
pub struct MarkerDetector {
    cfg: MarkerConfig,
    /// The distinct colours, and each keypoint's index among them.
    colours: Vec<MarkerColour>,
    colour_of: Vec<usize>,
}

fn cv(e: &opencv::Error) -> VisionError {
    VisionError::Inference(format!("OpenCV: {e}"))
}

impl MarkerDetector {
    /// A detector for `cfg`, checked.
    ///
    /// # Errors
    /// [`VisionError::Markers`] for settings out of range.
    pub fn new(cfg: MarkerConfig) -> Result<Self, VisionError> {
        cfg.validate()?;
        let mut colours: Vec<MarkerColour> = Vec::new();
        let colour_of = cfg
            .keypoints
            .iter()
            .map(|c| {
                colours.iter().position(|d| d == c).unwrap_or_else(|| {
                    colours.push(*c);
                    colours.len() - 1
                })
            })
            .collect();
        Ok(Self {
            cfg,
            colours,
            colour_of,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MarkerConfig {
        &self.cfg
    }

    /// The frame as OpenCV HSV (hue over 0-255, `COLOR_RGB2HSV_FULL`).
    fn hsv(frame: &Frame) -> Result<Mat, VisionError> {
        let flat = Mat::from_slice(frame.rgb()).map_err(|e| cv(&e))?;
        let rgb = flat
            .reshape(3, i32::try_from(frame.height()).unwrap_or(i32::MAX))
            .map_err(|e| cv(&e))?;
        let mut hsv = Mat::default();
        imgproc::cvt_color_def(&rgb, &mut hsv, imgproc::COLOR_RGB2HSV_FULL).map_err(|e| cv(&e))?;
        Ok(hsv)
    }

    /// The pixels of `colour`, speckle opened away.
    fn mask(hsv: &Mat, colour: &MarkerColour) -> Result<Mat, VisionError> {
        let to_byte = |deg: f64| (deg / 360.0 * 255.0).round();
        let (lo, hi) = (to_byte(colour.hue_deg[0]), to_byte(colour.hue_deg[1]));
        let (s, v) = (
            (colour.min_saturation * 255.0).round(),
            (colour.min_value * 255.0).round(),
        );
        let range = |from: f64, to: f64| -> Result<Mat, VisionError> {
            let mut m = Mat::default();
            core::in_range(
                hsv,
                &Scalar::new(from, s, v, 0.0),
                &Scalar::new(to, 255.0, 255.0, 0.0),
                &mut m,
            )
            .map_err(|e| cv(&e))?;
            Ok(m)
        };
        let raw = if colour.hue_deg[0] <= colour.hue_deg[1] {
            range(lo, hi)?
        } else {
            let (a, b) = (range(lo, 255.0)?, range(0.0, hi)?);
            let mut m = Mat::default();
            core::bitwise_or_def(&a, &b, &mut m).map_err(|e| cv(&e))?;
            m
        };
        let kernel =
            imgproc::get_structuring_element_def(imgproc::MORPH_ELLIPSE, core::Size::new(3, 3))
                .map_err(|e| cv(&e))?;
        let mut opened = Mat::default();
        imgproc::morphology_ex_def(&raw, &mut opened, imgproc::MORPH_OPEN, &kernel)
            .map_err(|e| cv(&e))?;
        Ok(opened)
    }

    /// The blobs of a mask whose areas are within the configured range.
    fn blobs(&self, mask: &Mat) -> Result<Vec<Blob>, VisionError> {
        let (mut labels, mut stats, mut centroids) =
            (Mat::default(), Mat::default(), Mat::default());
        let n = imgproc::connected_components_with_stats(
            mask,
            &mut labels,
            &mut stats,
            &mut centroids,
            8,
            core::CV_32S,
        )
        .map_err(|e| cv(&e))?;
        let mut out = Vec::new();
        // Label 0 is the background.
        for i in 1..n {
            let stat = |c: i32| stats.at_2d::<i32>(i, c).map(|v| f64::from(*v));
            let at = |c: i32| centroids.at_2d::<f64>(i, c).copied();
            let area = stat(imgproc::CC_STAT_AREA).map_err(|e| cv(&e))?;
            if area < self.cfg.min_area_px || area > self.cfg.max_area_px {
                continue;
            }
            let (w, h) = (
                stat(imgproc::CC_STAT_WIDTH).map_err(|e| cv(&e))?,
                stat(imgproc::CC_STAT_HEIGHT).map_err(|e| cv(&e))?,
            );
            let px = [at(0).map_err(|e| cv(&e))?, at(1).map_err(|e| cv(&e))?];
            if !px.iter().all(|v| v.is_finite()) {
                continue;
            }
            let ellipse = std::f64::consts::PI * w * h / 4.0;
            out.push(Blob {
                px,
                area,
                fill: (area / ellipse).min(1.0),
            });
        }
        Ok(out)
    }

    /// Each keypoint's detection in `frame`, or `None` where no blob fits.
    ///
    /// # Errors
    /// [`VisionError::Inference`] when OpenCV fails.
    pub fn detect_frame(&self, frame: &Frame) -> Result<Vec<Option<Detection>>, VisionError> {
        let _span = tracing::debug_span!("markers", keypoints = self.colour_of.len()).entered();
        let hsv = Self::hsv(frame)?;
        let mut blobs = self
            .colours
            .iter()
            .map(|c| self.blobs(&Self::mask(&hsv, c)?))
            .collect::<Result<Vec<_>, _>>()?;
        let shared = |c: usize| self.colour_of.iter().filter(|&&d| d == c).count() > 1;
        let mut out = Vec::with_capacity(self.colour_of.len());
        let mut previous: Option<[f64; 2]> = self.cfg.base_px;
        for &c in &self.colour_of {
            let pool = &mut blobs[c];
            let pick = if shared(c) {
                match previous {
                    Some(p) => nearest(pool, p, self.cfg.max_step_px),
                    None => largest(pool),
                }
            } else {
                largest(pool)
            };
            let det = pick.map(|i| {
                let b = pool.remove(i);
                Detection {
                    px: b.px,
                    confidence: b.fill,
                }
            });
            if let Some(d) = &det {
                previous = Some(d.px);
            }
            out.push(det);
        }
        Ok(out)
    }
}

/// The largest blob (the first of equals).
fn largest(pool: &[Blob]) -> Option<usize> {
    pool.iter()
        .enumerate()
        .max_by(|a, b| a.1.area.total_cmp(&b.1.area).then(b.0.cmp(&a.0)))
        .map(|(i, _)| i)
}

/// The blob nearest `p` within `max` pixels (the first of equals).
fn nearest(pool: &[Blob], p: [f64; 2], max: f64) -> Option<usize> {
    pool.iter()
        .enumerate()
        .map(|(i, b)| (i, (b.px[0] - p[0]).hypot(b.px[1] - p[1])))
        .filter(|&(_, d)| d <= max)
        .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
        .map(|(i, _)| i)
}

impl KeypointDetector for MarkerDetector {
    fn n_keypoints(&self) -> usize {
        self.colour_of.len()
    }

    fn detect(&mut self, frame: &Frame) -> Result<Vec<Option<Detection>>, BoxError> {
        Ok(self.detect_frame(frame)?)
    }
}
