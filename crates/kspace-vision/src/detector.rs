//! [`TorchDetector`]: a keypoint detector that is a TorchScript heatmap
//! network, run with tch on the CPU.
//!
//! # The model contract
//! A model any tool can produce (PyTorch's `torch.jit.trace` or `script`,
//! or tch) works if it:
//! * takes one `float32` tensor `[1, 3, H, W]`: the camera's RGB frame at
//!   its own resolution (`H` x `W`, 480 x 640 for the RealSense default),
//!   channels in R, G, B order, values in 0..1, rows top to bottom;
//! * returns one `float32` tensor `[1, K, h, w]`: a heatmap per keypoint,
//!   in order along the arm, on a grid `h = H / s`, `w = W / s` for an
//!   integer stride `s >= 1`, values in 0..1;
//! * puts keypoint `k`'s peak at heatmap cell `(i, j)` when the keypoint
//!   lies in the block of image pixels that cell covers, its height being
//!   the detector's confidence.
//!
//! A keypoint's position is the peak cell refined to subpixel precision by
//! the weighted centroid of its 3 x 3 neighbourhood, mapped to image pixels
//! (cell centres at `(j + 0.5) s - 0.5`). With a [`KeypointChain`] beside
//! the model (`MODEL.chain.json`, written by training), each keypoint's
//! few highest local peaks are candidates and the chain chooses among
//! them ([`KeypointChain::choose`]). Heatmaps use only aten
//! operations, so any libtorch loads them; the authors' keypoint R-CNN
//! does not fit this contract (see `docs/detector.md`).

use std::path::{Path, PathBuf};

use kspace_types::{BoxError, Detection, Frame, KeypointDetector, fnv1a64};
use tch::{CModule, Kind, Tensor};

use crate::VisionError;
use crate::chain::{CANDIDATES, KeypointChain, local_peaks};

/// A TorchScript heatmap detector. See the [module docs](self).
pub struct TorchDetector {
    module: CModule,
    path: PathBuf,
    n_keypoints: usize,
    image_size_px: [u32; 2],
    stride: u32,
    checksum: u64,
    chain: Option<KeypointChain>,
}

impl std::fmt::Debug for TorchDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TorchDetector")
            .field("path", &self.path)
            .field("n_keypoints", &self.n_keypoints)
            .field("image_size_px", &self.image_size_px)
            .field("stride", &self.stride)
            .field("chain", &self.chain.is_some())
            .finish_non_exhaustive()
    }
}

impl TorchDetector {
    /// Loads a model and checks it against the contract on a blank
    /// `image_size_px` frame: `n_keypoints` heatmaps on an integer-stride
    /// grid, finite values. A chain file beside it
    /// ([`KeypointChain::path_for`]) that belongs to it is used; one that
    /// does not (another model's, malformed) is set aside with a warning,
    /// and the highest peaks are reported as without one.
    ///
    /// Loading and the blank frame's forward pass run on a thread of their
    /// own: a model that does not answer within
    /// [`metric_learned::PROBE_TIMEOUT`] is refused (as a learned model is).
    ///
    /// # Errors
    /// [`VisionError::Load`] for a missing or unreadable file,
    /// [`VisionError::Signature`] for a model that breaks the contract or
    /// does not answer in time.
    pub fn load(
        path: &Path,
        n_keypoints: usize,
        image_size_px: [u32; 2],
    ) -> Result<Self, VisionError> {
        Self::load_with_timeout(
            path,
            n_keypoints,
            image_size_px,
            metric_learned::PROBE_TIMEOUT,
        )
    }

    /// [`TorchDetector::load`], refusing a model that does not answer its
    /// blank-frame probe within `timeout`.
    ///
    /// # Errors
    /// As [`TorchDetector::load`].
    pub fn load_with_timeout(
        path: &Path,
        n_keypoints: usize,
        image_size_px: [u32; 2],
        timeout: std::time::Duration,
    ) -> Result<Self, VisionError> {
        let load_err = |reason: String| VisionError::Load {
            path: path.to_owned(),
            reason,
        };
        let sig = |reason: String| VisionError::Signature {
            path: path.to_owned(),
            reason,
        };
        let [w, h] = image_size_px;
        if w == 0 || h == 0 || w > 8192 || h > 8192 {
            return Err(sig(format!("unusable image size {w}x{h}")));
        }
        let bytes =
            kspace_types::input::read_bounded(path, kspace_types::input::limits::MODEL_BYTES)
                .map_err(|e| load_err(e.to_string()))?;
        let checksum = fnv1a64(&bytes);
        let answer = metric_learned::probe::on_probe_thread("detector-probe", timeout, move || {
            let mut module = CModule::load_data(&mut std::io::Cursor::new(&bytes))
                .map_err(|e| (true, first_line(&e.to_string())))?;
            module.set_eval();
            let probe = Tensor::zeros(
                [1, 3, i64::from(h), i64::from(w)],
                (Kind::Float, tch::Device::Cpu),
            );
            let out = tch::no_grad(|| module.forward_ts(&[probe]))
                .map_err(|e| (false, first_line(&e.to_string())))?;
            Ok::<_, (bool, String)>((module, out.size()))
        });
        let (module, size) = match answer {
            Ok(Ok(answer)) => answer,
            Ok(Err((true, reason))) => return Err(load_err(reason)),
            Ok(Err((false, reason))) => {
                return Err(sig(format!(
                    "the model does not take a [1, 3, {h}, {w}] frame: {reason}"
                )));
            }
            Err(metric_learned::probe::ProbeWait::TimedOut) => {
                return Err(sig(format!(
                    "the model did not answer a blank [1, 3, {h}, {w}] frame within {:.1} s",
                    timeout.as_secs_f64()
                )));
            }
            Err(metric_learned::probe::ProbeWait::Spawn(e)) => {
                return Err(load_err(format!("cannot start the probe thread: {e}")));
            }
            Err(metric_learned::probe::ProbeWait::Panicked) => {
                return Err(load_err("the model's probe thread panicked".into()));
            }
        };
        if size.len() != 4 || size[0] != 1 || size[1] != n_keypoints as i64 {
            return Err(sig(format!(
                "the model returned shape {size:?} for a [1, 3, {h}, {w}] frame, expected [1, {n_keypoints}, h, w] heatmaps"
            )));
        }
        let (hh, ww) = (size[2], size[3]);
        let stride = if hh > 0 && ww > 0 && i64::from(h) % hh == 0 && i64::from(w) % ww == 0 {
            let (sy, sx) = (i64::from(h) / hh, i64::from(w) / ww);
            (sy == sx).then_some(sx)
        } else {
            None
        };
        let Some(stride) = stride else {
            return Err(sig(format!(
                "heatmaps of {ww}x{hh} are not the {w}x{h} frame at one integer stride"
            )));
        };
        let chain_path = KeypointChain::path_for(path);
        let chain = if chain_path.exists() {
            KeypointChain::load(&chain_path, n_keypoints, checksum)
                .map_err(|reason| {
                    tracing::warn!(
                        "{} set aside ({reason}): the detector reports each heatmap's highest peak",
                        chain_path.display()
                    );
                })
                .ok()
        } else {
            None
        };
        Ok(Self {
            module,
            path: path.to_owned(),
            n_keypoints,
            image_size_px,
            stride: stride as u32,
            checksum,
            chain,
        })
    }

    /// The keypoint chain it chooses peaks by, if any.
    pub fn chain(&self) -> Option<&KeypointChain> {
        self.chain.as_ref()
    }

    /// Chooses peaks by `chain` (checked against this model), or by height
    /// alone with `None`.
    ///
    /// # Errors
    /// [`VisionError::Signature`] for a chain of another model or size.
    pub fn set_chain(&mut self, chain: Option<KeypointChain>) -> Result<(), VisionError> {
        if let Some(c) = &chain {
            c.check(self.n_keypoints, self.checksum)
                .map_err(|reason| VisionError::Signature {
                    path: self.path.clone(),
                    reason: format!("keypoint chain: {reason}"),
                })?;
        }
        self.chain = chain;
        Ok(())
    }

    /// The frame size it takes, pixels.
    pub fn image_size_px(&self) -> [u32; 2] {
        self.image_size_px
    }

    /// Image pixels per heatmap cell.
    pub fn stride(&self) -> u32 {
        self.stride
    }

    /// FNV-1a 64 of the model file.
    pub fn checksum(&self) -> u64 {
        self.checksum
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Heatmaps `[K, h, w]` for one frame.
    fn heatmaps(&self, frame: &Frame) -> Result<Vec<Vec<f32>>, VisionError> {
        let [w, h] = self.image_size_px;
        if [frame.width(), frame.height()] != self.image_size_px {
            return Err(VisionError::Inference(format!(
                "a {}x{} frame for a detector of {w}x{h} frames",
                frame.width(),
                frame.height()
            )));
        }
        let x = Tensor::from_slice(frame.rgb())
            .view([i64::from(h), i64::from(w), 3])
            .permute([2, 0, 1])
            .to_kind(Kind::Float)
            .divide_scalar(255.0)
            .unsqueeze(0);
        let y = tch::no_grad(|| self.module.forward_ts(&[x]))?;
        let size = y.size();
        let (hh, ww) = (h / self.stride, w / self.stride);
        if size != [1, self.n_keypoints as i64, i64::from(hh), i64::from(ww)] {
            return Err(VisionError::Inference(format!(
                "the model returned shape {size:?}, at load {:?}",
                [1, self.n_keypoints as i64, i64::from(hh), i64::from(ww)]
            )));
        }
        let flat: Vec<f32> = Vec::<f32>::try_from(y.to_kind(Kind::Float).contiguous().view([-1]))?;
        let cells = (hh * ww) as usize;
        Ok(flat.chunks(cells).map(<[f32]>::to_vec).collect())
    }
}

/// The peak of one heatmap, refined and mapped to image pixels.
fn peak(heat: &[f32], w: usize, h: usize, stride: f64) -> Option<Detection> {
    let (best, &value) = heat
        .iter()
        .enumerate()
        .filter(|(_, v)| v.is_finite())
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    Some(refine(heat, w, h, best / w, best % w, value, stride))
}

/// Cell `(row, col)` of value `value`, refined by its 3 x 3 centroid and
/// mapped to image pixels.
fn refine(
    heat: &[f32],
    w: usize,
    h: usize,
    row: usize,
    col: usize,
    value: f32,
    stride: f64,
) -> Detection {
    let (bi, bj) = (row as i64, col as i64);
    let (mut sx, mut sy, mut sw) = (0.0, 0.0, 0.0);
    for di in -1..=1 {
        for dj in -1..=1 {
            let (i, j) = (bi + di, bj + dj);
            if i < 0 || j < 0 || i >= h as i64 || j >= w as i64 {
                continue;
            }
            let v = f64::from(heat[(i as usize) * w + j as usize]);
            if v.is_finite() && v > 0.0 {
                sx += v * j as f64;
                sy += v * i as f64;
                sw += v;
            }
        }
    }
    let (cj, ci) = if sw > 0.0 {
        (sx / sw, sy / sw)
    } else {
        (bj as f64, bi as f64)
    };
    Detection {
        px: [(cj + 0.5) * stride - 0.5, (ci + 0.5) * stride - 0.5],
        confidence: f64::from(value).clamp(0.0, 1.0),
    }
}

impl KeypointDetector for TorchDetector {
    fn n_keypoints(&self) -> usize {
        self.n_keypoints
    }

    fn detect(&mut self, frame: &Frame) -> Result<Vec<Option<Detection>>, BoxError> {
        let maps = self.heatmaps(frame)?;
        let [w, h] = self.image_size_px;
        let (ww, hh) = ((w / self.stride) as usize, (h / self.stride) as usize);
        let stride = f64::from(self.stride);
        let Some(chain) = &self.chain else {
            return Ok(maps.iter().map(|m| peak(m, ww, hh, stride)).collect());
        };
        let mut candidates: Vec<Vec<Detection>> = maps
            .iter()
            .map(|m| {
                local_peaks(m, ww, hh, CANDIDATES)
                    .into_iter()
                    .map(|(i, j, v)| refine(m, ww, hh, i, j, v, stride))
                    .collect()
            })
            .collect();
        Ok(chain
            .choose(&candidates)
            .into_iter()
            .zip(&mut candidates)
            .map(|(c, cands)| c.map(|c| cands.swap_remove(c)))
            .collect())
    }
}

/// What a detector finds on labelled images ([`measure_detector`]).
#[derive(Debug, Clone, PartialEq)]
pub struct DetectorMeasure {
    /// Images measured.
    pub images: usize,
    /// Keypoints labelled visible.
    pub visible: usize,
    /// Keypoints labelled hidden.
    pub hidden: usize,
    /// Visible keypoints reported at or above the threshold.
    pub reported: usize,
    /// Of those, the ones within the radius of their label.
    pub found_within: usize,
    /// Hidden keypoints reported at or above the threshold.
    pub hidden_reported: usize,
    /// Median distance of the reported visible keypoints to their labels,
    /// pixels (NaN with none).
    pub median_px: f64,
    /// Its 95th percentile.
    pub p95_px: f64,
    /// Each keypoint's visible instances.
    pub visible_per_keypoint: Vec<usize>,
    /// Each keypoint's reported visible instances.
    pub reported_per_keypoint: Vec<usize>,
    /// Each keypoint's median error, pixels.
    pub median_px_per_keypoint: Vec<f64>,
    /// Detection time per image, milliseconds.
    pub ms_per_frame: f64,
}

fn pct(a: usize, b: usize) -> f64 {
    if b == 0 {
        0.0
    } else {
        100.0 * a as f64 / b as f64
    }
}

impl DetectorMeasure {
    /// Visible keypoints reported, %.
    pub fn found_pct(&self) -> f64 {
        pct(self.reported, self.visible)
    }

    /// Visible keypoints reported within the radius, %.
    pub fn found_within_pct(&self) -> f64 {
        pct(self.found_within, self.visible)
    }

    /// Hidden keypoints reported, % of the hidden ones.
    pub fn hidden_reported_pct(&self) -> f64 {
        pct(self.hidden_reported, self.hidden)
    }

    /// Each keypoint's visible instances reported, %.
    pub fn found_pct_per_keypoint(&self) -> Vec<f64> {
        self.reported_per_keypoint
            .iter()
            .zip(&self.visible_per_keypoint)
            .map(|(&r, &v)| pct(r, v))
            .collect()
    }
}

/// Runs `detector` on labelled images (each keypoint's label, `None` where
/// hidden) and counts what it reports at `min_confidence` or above: a
/// visible keypoint is found within `within_px` of its label (pass
/// infinity to count every report).
///
/// # Errors
/// A label list of another length than the detector's keypoints, or the
/// detector's own error.
pub fn measure_detector<'a>(
    detector: &mut dyn KeypointDetector,
    images: impl IntoIterator<Item = (&'a Frame, &'a [Option<[f64; 2]>])>,
    min_confidence: f64,
    within_px: f64,
) -> Result<DetectorMeasure, VisionError> {
    let k = detector.n_keypoints();
    let mut m = DetectorMeasure {
        images: 0,
        visible: 0,
        hidden: 0,
        reported: 0,
        found_within: 0,
        hidden_reported: 0,
        median_px: f64::NAN,
        p95_px: f64::NAN,
        visible_per_keypoint: vec![0; k],
        reported_per_keypoint: vec![0; k],
        median_px_per_keypoint: vec![f64::NAN; k],
        ms_per_frame: f64::NAN,
    };
    let mut errors = Vec::new();
    let mut per_errors = vec![Vec::new(); k];
    let mut secs = 0.0;
    for (frame, labels) in images {
        if labels.len() != k {
            return Err(VisionError::Inference(format!(
                "image {} has {} labels for a detector of {k} keypoints",
                m.images,
                labels.len()
            )));
        }
        let t = std::time::Instant::now();
        let found = detector
            .detect(frame)
            .map_err(|e| VisionError::Inference(e.to_string()))?;
        secs += t.elapsed().as_secs_f64();
        m.images += 1;
        for (i, (d, l)) in found.iter().zip(labels).enumerate() {
            let seen = d.filter(|d| d.confidence >= min_confidence);
            match (l, seen) {
                (Some(l), seen) => {
                    m.visible += 1;
                    m.visible_per_keypoint[i] += 1;
                    if let Some(d) = seen {
                        let e = (d.px[0] - l[0]).hypot(d.px[1] - l[1]);
                        m.reported += 1;
                        m.reported_per_keypoint[i] += 1;
                        m.found_within += usize::from(e <= within_px);
                        errors.push(e);
                        per_errors[i].push(e);
                    }
                }
                (None, seen) => {
                    m.hidden += 1;
                    m.hidden_reported += usize::from(seen.is_some());
                }
            }
        }
    }
    let quantile = |e: &mut Vec<f64>, q: f64| {
        e.sort_by(f64::total_cmp);
        if e.is_empty() {
            f64::NAN
        } else {
            e[((e.len() - 1) as f64 * q).round() as usize]
        }
    };
    m.median_px = quantile(&mut errors, 0.5);
    m.p95_px = quantile(&mut errors, 0.95);
    m.median_px_per_keypoint = per_errors
        .iter_mut()
        .map(|e| {
            e.sort_by(f64::total_cmp);
            e.get(e.len() / 2).copied().unwrap_or(f64::NAN)
        })
        .collect();
    if m.images > 0 {
        m.ms_per_frame = secs * 1e3 / m.images as f64;
    }
    Ok(m)
}

fn first_line(s: &str) -> String {
    s.lines().next().unwrap_or_default().to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_peak_is_refined_and_mapped_to_pixels() {
        // 4x3 grid, stride 4: a peak at cell (1, 2) with equal neighbours
        // left and right stays at the cell centre.
        let mut heat = vec![0.0f32; 12];
        heat[4 + 2] = 0.9;
        heat[4 + 1] = 0.3;
        heat[4 + 3] = 0.3;
        let d = peak(&heat, 4, 3, 4.0).unwrap();
        assert_eq!(d.px, [9.5, 5.5]);
        assert!((d.confidence - 0.9).abs() < 1e-6);
        // A heavier right neighbour pulls it right.
        heat[4 + 3] = 0.9;
        let d = peak(&heat, 4, 3, 4.0).unwrap();
        assert!(d.px[0] > 9.5 && d.px[0] < 13.5, "{:?}", d.px);
        // All NaN: nothing found.
        assert!(peak(&[f32::NAN; 4], 2, 2, 1.0).is_none());
    }

    /// Reports the same detections for every frame.
    struct Fixed(Vec<Option<Detection>>);

    impl KeypointDetector for Fixed {
        fn n_keypoints(&self) -> usize {
            self.0.len()
        }

        fn detect(&mut self, _: &Frame) -> Result<Vec<Option<Detection>>, BoxError> {
            Ok(self.0.clone())
        }
    }

    #[test]
    fn measuring_counts_found_misplaced_and_hidden_reports() {
        let at = |x: f64, c: f64| {
            Some(Detection {
                px: [x, 0.0],
                confidence: c,
            })
        };
        // Keypoint 0 on its label, 1 is 20 px off, 2 too low, 3 reported
        // though hidden.
        let mut d = Fixed(vec![
            at(0.0, 0.9),
            at(20.0, 0.9),
            at(0.0, 0.1),
            at(0.0, 0.9),
        ]);
        let frame = Frame::new(0, 0.0, 2, 2, vec![0; 12]).unwrap();
        let labels = vec![Some([0.0, 0.0]), Some([0.0, 0.0]), Some([0.0, 0.0]), None];
        let images = [(&frame, labels.as_slice()), (&frame, labels.as_slice())];
        let m = measure_detector(&mut d, images, 0.5, 10.0).unwrap();
        assert_eq!((m.images, m.visible, m.hidden), (2, 6, 2));
        assert_eq!((m.reported, m.found_within, m.hidden_reported), (4, 2, 2));
        assert_eq!(m.median_px, 20.0);
        assert_eq!(m.found_pct_per_keypoint(), vec![100.0, 100.0, 0.0, 0.0]);
        assert!((m.found_within_pct() - 100.0 / 3.0).abs() < 1e-9);
        assert_eq!(m.hidden_reported_pct(), 100.0);
        // Labels of another length are an error.
        let short = [(&frame, &labels[..2])];
        assert!(measure_detector(&mut d, short, 0.5, 10.0).is_err());
    }
}

/// One image's keypoints as `planner-app detector detect --json` writes
/// them (a JSON array of these): each keypoint's pixel position and
/// confidence, or `null` where it was not found.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DetectedImage {
    /// The image file.
    pub image: String,
    /// Base to tip.
    pub keypoints: Vec<Option<Detection>>,
}
